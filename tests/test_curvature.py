"""Tests of fmhamil.curvature: angle defect, Gaussian and mean curvature, heat smoothing."""
import numpy as np
import pytest

from fmhamil.errors import NonFiniteError, OptionError, ShapeError, UnreferencedVertexError
from fmhamil.mesh import TriMesh, icosphere, load_mesh, torus
from fmhamil.curvature import (angle_defect, boundary_vertex_mask, corner_angles, gaussian_curvature,
                               heat_smooth, mean_curvature)
from fmhamil.operators import mass, stiffness


def _euler_characteristic(M):
    "V - E + F, counting edges independently of the code under test."
    E = np.unique(np.sort(np.concatenate([M.faces[:, [0, 1]], M.faces[:, [1, 2]], M.faces[:, [2, 0]]]), 1), axis=0)
    return M.n_vertices - len(E) + M.n_faces


def _open_sphere(z=0.7, sub=3, radius=1.0):
    "Icosphere with the cap above z*radius removed (a disc, chi = 1), unreferenced vertices dropped."
    S = icosphere(sub, radius)
    F = S.faces[S.vertices[S.faces].mean(1)[:, 2] < z * radius]
    used = np.unique(F)
    return TriMesh(S.vertices[used], np.searchsorted(used, F))


def _random_rotation(seed=0):
    Q, R = np.linalg.qr(np.random.default_rng(seed).standard_normal((3, 3)))
    Q = Q * np.sign(np.diag(R))
    return Q if np.linalg.det(Q) > 0 else -Q


@pytest.fixture(scope="module")
def shared(data_dir):
    return {name: load_mesh(data_dir / sub / f"{name}.off")
            for sub, name in (("tosca", "wolf0"), ("faust", "tr_reg_000"), ("tosca", "david0"))}


@pytest.fixture(scope="module")
def wolf(shared):
    return shared["wolf0"]


# ---------------------------------------------------------------- Gauss-Bonnet
@pytest.mark.parametrize("make, chi", [(lambda: icosphere(3), 2), (lambda: torus(), 0), (_open_sphere, 1),
                                       (lambda: _open_sphere(-0.2, 2, 3.0), 1)],
                         ids=["sphere", "torus", "open-cap", "open-hemisphere"])
def test_gauss_bonnet_primitives(make, chi):
    M = make()
    assert _euler_characteristic(M) == chi
    total = (gaussian_curvature(M) * mass(M, "mixed")).sum()
    assert abs(total - 2 * np.pi * chi) <= 1e-9 * 2 * np.pi * max(chi, 1)
    assert abs(angle_defect(M).sum() - 2 * np.pi * chi) <= 1e-9 * 2 * np.pi * max(chi, 1)


def test_gauss_bonnet_shared(shared):
    for name, M in shared.items():
        chi = _euler_characteristic(M)
        total = (gaussian_curvature(M) * mass(M, "mixed")).sum()
        assert abs(total - 2 * np.pi * chi) <= 1e-9 * 2 * np.pi * max(abs(chi), 1), (name, chi, total)
    assert _euler_characteristic(shared["wolf0"]) == 2
    assert boundary_vertex_mask(shared["david0"]).any()      # david is open: the boundary rule is exercised


def test_flat_square_defects():
    # flat n x n grid: interior defect 0, edge vertices 0, the four corners pi/2 (sum 2 pi, chi = 1)
    n = 7
    x, y = np.meshgrid(np.linspace(0, 2, n), np.linspace(0, 1, n), indexing="ij")
    V = np.stack([x.ravel(), y.ravel(), np.zeros(n * n)], 1)
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    a = (i * n + j).ravel()
    M = TriMesh(V, np.concatenate([np.stack([a, a + n, a + n + 1], 1), np.stack([a, a + n + 1, a + 1], 1)]))
    d = angle_defect(M)
    corners = [0, n - 1, n * (n - 1), n * n - 1]
    assert np.allclose(d[corners], np.pi / 2) and np.abs(np.delete(d, corners)).max() < 1e-12
    b = boundary_vertex_mask(M)
    assert b.sum() == 4 * (n - 1) and not b[n + 1]
    assert np.allclose(corner_angles(M).sum(1), np.pi)


# ---------------------------------------------------------------- known answers
def test_sphere_curvatures():
    r = 3.0
    S = icosphere(5, radius=r)
    K, H = gaussian_curvature(S), mean_curvature(S)
    assert np.abs(K * r ** 2 - 1).max() < 0.01             # per vertex, 1 %
    assert np.abs(H * r - 1).max() < 0.01                  # positive with outward normals
    assert np.allclose(mean_curvature(S.copy(faces=S.faces[:, ::-1])), -H)   # inside out: sign flips


def test_torus_curvatures():
    # K = cos v / (r (R + r cos v)), H = (R + 2 r cos v) / (2 r (R + r cos v)), v the tube angle
    R, r = 1.0, 0.35
    T = torus(96, 48, R, r)
    cv = (np.hypot(T.vertices[:, 0], T.vertices[:, 1]) - R) / r
    K_true = cv / (r * (R + r * cv))
    H_true = (R + 2 * r * cv) / (2 * r * (R + r * cv))
    assert np.abs(gaussian_curvature(T) - K_true).max() < 0.01 * np.abs(K_true).max()
    assert np.abs(mean_curvature(T) - H_true).max() < 0.01 * np.abs(H_true).max()


# ---------------------------------------------------------------- invariances
def test_vertex_permutation(wolf):
    perm = np.random.default_rng(1).permutation(wolf.n_vertices)
    P = TriMesh(wolf.vertices[perm], np.argsort(perm)[wolf.faces])
    for fn in (angle_defect, gaussian_curvature, mean_curvature):
        assert np.allclose(fn(P), fn(wolf)[perm], rtol=1e-10, atol=1e-12), fn.__name__
    f = np.random.default_rng(2).standard_normal(wolf.n_vertices)
    assert np.allclose(heat_smooth(P, f[perm], 1e-4), heat_smooth(wolf, f, 1e-4)[perm])


def test_rigid_motion_and_scale(wolf):
    K, H = gaussian_curvature(wolf), mean_curvature(wolf)
    moved = wolf.copy(vertices=wolf.vertices @ _random_rotation(3).T + [10.0, -4.0, 2.5])
    tolK, tolH = 1e-7 * np.abs(K).max(), 1e-7 * np.abs(H).max()
    assert np.abs(gaussian_curvature(moved) - K).max() < tolK
    assert np.abs(mean_curvature(moved) - H).max() < tolH
    for s in (0.01, 20.0):
        scaled = wolf.copy(vertices=s * wolf.vertices)
        assert np.abs(gaussian_curvature(scaled) * s ** 2 - K).max() < tolK    # K ~ 1/length^2
        assert np.abs(mean_curvature(scaled) * s - H).max() < tolH             # H ~ 1/length


# ---------------------------------------------------------------- heat smoothing
def test_heat_smooth_properties(wolf):
    rng = np.random.default_rng(4)
    f = gaussian_curvature(wolf)
    for kind in ("barycentric", "mixed"):
        a, W = mass(wolf, kind), stiffness(wolf)
        u = heat_smooth(wolf, f, 1e-4, kind)
        assert np.isclose(a @ u, a @ f, rtol=1e-9)                    # integral preserved
        assert u @ W @ u < f @ W @ f                                    # Dirichlet energy decreases
        assert np.ptp(u) < np.ptp(f)                                    # maximum principle-like shrinkage
    # longer time, smoother; several columns at once equal column by column
    a, W = mass(wolf), stiffness(wolf)
    u1, u2 = heat_smooth(wolf, f, 1e-5), heat_smooth(wolf, f, 1e-3)
    assert u2 @ W @ u2 < u1 @ W @ u1
    G = rng.standard_normal((wolf.n_vertices, 3))
    UG = heat_smooth(wolf, G, 1e-4)
    assert UG.shape == G.shape and np.allclose(UG[:, 1], heat_smooth(wolf, G[:, 1], 1e-4))
    # constants are fixed points; t = 0 is the identity
    assert np.allclose(heat_smooth(wolf, np.full(wolf.n_vertices, 3.0), 1e-2), 3.0)
    assert np.array_equal(heat_smooth(wolf, f, 0), f)


def test_heat_smooth_scale_invariant_time(wolf):
    f = np.random.default_rng(5).standard_normal(wolf.n_vertices)
    u = heat_smooth(wolf, f, 1e-4)
    for s in (1e-2, 30.0):
        assert np.allclose(heat_smooth(wolf.copy(vertices=s * wolf.vertices), f, 1e-4), u, rtol=1e-8, atol=1e-10)


def test_heat_smooth_components_and_boundary():
    A, B = icosphere(2), _open_sphere()
    n = A.n_vertices
    M = TriMesh(np.vstack([A.vertices, B.vertices + 5]), np.vstack([A.faces, B.faces + n]))
    f = np.random.default_rng(6).standard_normal(M.n_vertices)
    a = mass(M)
    u = heat_smooth(M, f, 1e-2)
    assert np.isclose(a[:n] @ u[:n], a[:n] @ f[:n]) and np.isclose(a[n:] @ u[n:], a[n:] @ f[n:])   # per component
    # infinite time -> the per-component mean
    u = heat_smooth(M, f, 1e8)
    assert np.allclose(u[:n], a[:n] @ f[:n] / a[:n].sum(), atol=1e-6)
    assert np.allclose(u[n:], a[n:] @ f[n:] / a[n:].sum(), atol=1e-6)


def test_heat_smooth_errors():
    S = icosphere(1)
    with pytest.raises(ShapeError, match="42 vertices"):
        heat_smooth(S, np.zeros(41), 1e-3)
    with pytest.raises(NonFiniteError):
        heat_smooth(S, np.r_[np.nan, np.zeros(41)], 1e-3)
    for bad in (-1.0, np.nan, np.inf, "soon"):
        with pytest.raises(OptionError, match="t must be"):
            heat_smooth(S, np.zeros(42), bad)
    U = TriMesh(np.vstack([S.vertices, [[5, 5, 5]]]), S.faces)
    for call in (lambda: gaussian_curvature(U), lambda: mean_curvature(U), lambda: heat_smooth(U, np.zeros(43), 1e-3)):
        with pytest.raises(UnreferencedVertexError, match=r"\[42\]"):
            call()


# ---------------------------------------------------------------- cross-check with MeshLab
def test_matches_pymeshlab_gaussian_curvature(data_dir):
    pymeshlab = pytest.importorskip("pymeshlab")
    for sub, name in (("tosca", "wolf0"), ("faust", "tr_reg_000"), ("tosca", "david0")):
        ms = pymeshlab.MeshSet()
        ms.load_new_mesh(str(data_dir / sub / f"{name}.off"))
        m = ms.current_mesh()
        M = TriMesh(m.vertex_matrix(), m.face_matrix())
        ms.compute_scalar_by_discrete_curvature_per_vertex(curvaturetype="Gaussian Curvature")
        ref = ms.current_mesh().vertex_scalar_array()
        assert ref.shape == (M.n_vertices,)
        inner = ~boundary_vertex_mask(M)
        K = gaussian_curvature(M)                        # MeshLab's is also angle defect / mixed Voronoi area
        assert np.corrcoef(K[inner], ref[inner])[0, 1] >= 0.999, name
        assert np.allclose(K[inner], ref[inner], rtol=1e-4, atol=1e-5 * np.abs(K[inner]).max()), name
        # ... and not defect / barycentric area, which differs visibly on these meshes
        Kb = gaussian_curvature(M, "barycentric")
        assert not np.allclose(Kb[inner], ref[inner], rtol=1e-2, atol=1e-3 * np.abs(K[inner]).max()), name
