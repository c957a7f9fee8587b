"""Tests of fmhamil.operators: cotangent stiffness W, lumped mass A, L = A^-1 W."""
import numpy as np
import scipy.linalg
import pytest
import scipy.sparse as sp
from scipy.sparse.linalg import eigsh

from fmhamil.errors import FmhamilError, OptionError, UnreferencedVertexError
from fmhamil.mesh import TriMesh, icosphere, load_mesh, torus
from fmhamil.operators import MASS_KINDS, cotangents, laplacian, mass, mass_matrix, stiffness


def _total_area(M):
    X = M.vertices[M.faces]
    return 0.5 * np.linalg.norm(np.cross(X[:, 1] - X[:, 0], X[:, 2] - X[:, 0]), axis=1).sum()


def _open_sphere():
    "Icosphere(3) with a polar cap removed (a disc, chi = 1), unreferenced vertices dropped."
    S = icosphere(3)
    F = S.faces[S.vertices[S.faces].mean(1)[:, 2] < 0.7]
    used = np.unique(F)
    return TriMesh(S.vertices[used], np.searchsorted(used, F))


def _grid(n=12, jitter=0.0, seed=0):
    "A flat n x n grid in the plane z = 0 (boundary), interior vertices optionally jittered in-plane."
    x, y = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij")
    V = np.stack([x.ravel(), y.ravel(), np.zeros(n * n)], 1)
    inner = ((V[:, 0] > 0) & (V[:, 0] < 1) & (V[:, 1] > 0) & (V[:, 1] < 1))
    V[inner, :2] += jitter / n * np.random.default_rng(seed).uniform(-1, 1, (inner.sum(), 2))
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    a = (i * n + j).ravel(); b = a + n; c = a + n + 1; d = a + 1
    return TriMesh(V, np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])), inner


def _random_rotation(seed=0):
    Q, R = np.linalg.qr(np.random.default_rng(seed).standard_normal((3, 3)))
    Q = Q * np.sign(np.diag(R))
    return Q if np.linalg.det(Q) > 0 else -Q


@pytest.fixture(scope="module")
def wolf(data_dir):
    return load_mesh(data_dir / "tosca" / "wolf0.off")


@pytest.fixture(scope="module")
def faust(data_dir):
    return load_mesh(data_dir / "faust" / "tr_reg_000.off")


def _check_laplacian_structure(W, n):
    assert sp.issparse(W) and W.shape == (n, n)
    scale = abs(W).max()
    assert abs(W - W.T).max() <= 1e-14 * scale
    assert np.abs(W @ np.ones(n)).max() <= 1e-12 * scale
    assert np.isfinite(W.data).all()


@pytest.mark.parametrize("make", [lambda: icosphere(3), lambda: torus(), _open_sphere, lambda: _grid(10, 0.4)[0]])
def test_structure_on_primitives(make):
    M = make()
    _check_laplacian_structure(stiffness(M), M.n_vertices)


def test_structure_on_reference_meshes(wolf, faust):
    for M in (wolf, faust):
        W = stiffness(M)
        _check_laplacian_structure(W, M.n_vertices)
        # x^T W x >= 0 for random x (and exactly 0 for constants)
        X = np.random.default_rng(1).standard_normal((M.n_vertices, 20))
        assert (np.einsum("ij,ij->j", X, W @ X) > 0).all()


def test_psd_with_obtuse_triangles():
    # a strongly jittered grid has many obtuse triangles, hence positive off-diagonal entries
    M, _ = _grid(10, jitter=0.4, seed=3)
    W = stiffness(M)
    off = W - sp.diags(W.diagonal())
    assert off.max() > 0                                    # some negative cotangent sums
    ev = np.linalg.eigvalsh(W.toarray())
    assert ev.min() >= -1e-10 * ev.max()
    assert abs(ev[0]) < 1e-10 * ev.max() and ev[1] > 1e-6  # one component: one zero eigenvalue


def test_dirichlet_energy_identity_and_known_values():
    # E(f) = 1/2 f^T W f = 1/4 sum over face corners of cot(theta_c) (f_i - f_j)^2, ij the edge opposite c
    M = torus(24, 12)
    f = np.random.default_rng(2).standard_normal(M.n_vertices)
    C, F = cotangents(M), M.faces
    E = 0.25 * (C * (f[F[:, [1, 2, 0]]] - f[F[:, [2, 0, 1]]]) ** 2).sum()
    assert np.isclose(0.5 * f @ stiffness(M) @ f, E)
    # equilateral triangle: all cotangents 1/sqrt(3)
    eq = TriMesh([[0, 0, 0], [1, 0, 0], [0.5, np.sqrt(3) / 2, 0]], [[0, 1, 2]])
    assert np.allclose(cotangents(eq), 1 / np.sqrt(3))
    # the Dirichlet energy of the linear function x on a flat region equals half its area (|grad x| = 1)
    G, _ = _grid(9, 0.4)
    x = G.vertices[:, 0]
    assert np.isclose(0.5 * x @ stiffness(G) @ x, 0.5 * _total_area(G))


def test_linear_precision_on_flat_grid():
    # the cotangent Laplacian of a linear function vanishes at interior vertices of a flat mesh
    M, inner = _grid(12, jitter=0.4)
    r = stiffness(M) @ (2 * M.vertices[:, 0] - 3 * M.vertices[:, 1] + 1)
    assert np.abs(r[inner]).max() < 1e-12 and np.abs(r[~inner]).max() > 1e-3


@pytest.mark.parametrize("M", [icosphere(2), torus(), _open_sphere()], ids=["sphere", "torus", "open"])
def test_mass_sums_to_total_area(M):
    total = _total_area(M)
    for kind in MASS_KINDS:
        a = mass(M, kind)
        assert a.shape == (M.n_vertices,) and (a > 0).all()
        assert np.isclose(a.sum(), total, rtol=1e-12)
        A = mass_matrix(M, kind)
        assert sp.issparse(A) and np.allclose(A.diagonal(), a) and A.nnz == M.n_vertices


def test_mass_on_reference_meshes(wolf, faust):
    for M in (wolf, faust):
        total = _total_area(M)
        for kind in MASS_KINDS:
            a = mass(M, kind)
            assert (a > 0).all() and np.isclose(a.sum(), total, rtol=1e-12)
        # wolf and faust have obtuse triangles: the two lumpings differ
        assert not np.allclose(mass(M, "mixed"), mass(M, "barycentric"))


def test_mixed_mass_known_triangles():
    # right triangle: circumcentre = hypotenuse midpoint, Voronoi shares 1/2, 1/4, 1/4
    tri = TriMesh([[0, 0, 0], [2, 0, 0], [0, 2, 0]], [[0, 1, 2]])
    assert np.allclose(mass(tri, "mixed"), [1.0, 0.5, 0.5])
    # equilateral: 1/3 each, as barycentric
    eq = TriMesh([[0, 0, 0], [1, 0, 0], [0.5, np.sqrt(3) / 2, 0]], [[0, 1, 2]])
    assert np.allclose(mass(eq, "mixed"), mass(eq, "barycentric"))
    # obtuse at vertex 2: 1/2 there, 1/4 elsewhere
    obt = TriMesh([[0, 0, 0], [4, 0, 0], [2, 0.5, 0]], [[0, 1, 2]])
    assert np.allclose(mass(obt, "mixed"), [0.25, 0.25, 0.5])


def test_sphere_spectrum():
    r = 2.0
    S = icosphere(4, radius=r)
    for kind in MASS_KINDS:
        # dense: exact; ARPACK (eigsh, random start, ncv = 19) sometimes misses a member of the 5-fold l = 2 cluster
        lam = scipy.linalg.eigh(stiffness(S).toarray(), mass_matrix(S, kind).toarray(), eigvals_only=True,
                                subset_by_index=[0, 8])
        assert abs(lam[0]) < 1e-8
        assert np.allclose(lam[1:4], 2 / r ** 2, rtol=0.01)     # l = 1, multiplicity 3
        assert np.allclose(lam[4:9], 6 / r ** 2, rtol=0.01)     # l = 2, multiplicity 5
    # L maps the coordinate functions (l = 1 eigenfunctions) to 2/r^2 times themselves
    L = laplacian(S, "mixed")
    assert np.allclose(L @ S.vertices, 2 / r ** 2 * S.vertices, atol=0.01 * r * 2 / r ** 2)


def test_vertex_permutation(wolf):
    perm = np.random.default_rng(4).permutation(wolf.n_vertices)
    inv = np.argsort(perm)                       # new vertex k is old vertex perm[k]
    P = TriMesh(wolf.vertices[perm], inv[wolf.faces])
    W, Wp = stiffness(wolf), stiffness(P)
    assert abs(Wp - W[perm][:, perm]).max() < 1e-12 * abs(W).max()
    for kind in MASS_KINDS:
        assert np.allclose(mass(P, kind), mass(wolf, kind)[perm], rtol=1e-13)
    # face order and the starting corner of each face do not matter either
    rng = np.random.default_rng(5)
    F = np.roll(wolf.faces[rng.permutation(wolf.n_faces)], 1, axis=1)
    assert abs(stiffness(wolf.copy(faces=F)) - W).max() < 1e-12 * abs(W).max()


def test_rigid_motion_and_scale(faust):
    Q, t = _random_rotation(6), np.array([3.0, -1.0, 10.0])
    W, a = stiffness(faust), {k: mass(faust, k) for k in MASS_KINDS}
    moved = faust.copy(vertices=faust.vertices @ Q.T + t)
    assert abs(stiffness(moved) - W).max() < 1e-8 * abs(W).max()
    for s in (1e-3, 7.5):
        scaled = faust.copy(vertices=s * faust.vertices)
        assert abs(stiffness(scaled) - W).max() < 1e-9 * abs(W).max()     # cotangents: scale invariant
        for k in MASS_KINDS:
            assert np.allclose(mass(scaled, k), s ** 2 * a[k], rtol=1e-10)
            assert np.allclose(mass(moved, k), a[k], rtol=1e-8)


def test_sliver_and_degenerate_triangles():
    # a sliver inside a flat grid: an interior vertex pushed to within 1e-12 h of the opposite edge of
    # one of its triangles (the edge of its hexagonal star), so that triangle's two acute angles are ~1e-12
    n = 6
    M, inner = _grid(n)
    V = M.vertices.copy()
    k = 2 * n + 2
    V[k, :2] += np.array([1 - 1e-12, 0.5]) / (n - 1)                 # towards the midpoint of that edge
    S = M.copy(vertices=V)
    assert np.abs(cotangents(S, eps=0)).max() > 1e10                  # unmollified: huge weights
    C = cotangents(S)
    assert np.isfinite(C).all() and np.abs(C).max() <= 0.5 / 1e-5 + 1e-9
    W = stiffness(S)
    _check_laplacian_structure(W, S.n_vertices)
    assert np.linalg.eigvalsh(W.toarray()).min() > -1e-10 * abs(W).max()
    # the mollification leaves good triangles untouched
    changed = (C != cotangents(S, eps=0)).any(1)
    assert changed.sum() == 1                                           # only the sliver itself
    # exactly collinear, and fully collapsed, triangles: finite weights, still PSD (and 0 for a point)
    col = TriMesh([[0, 0, 0], [1, 0, 0], [2, 0, 0], [1, 1, 0]], [[0, 1, 2], [0, 3, 1], [1, 3, 2]])
    Wc = stiffness(col).toarray()
    assert np.isfinite(Wc).all() and np.linalg.eigvalsh(Wc).min() > -1e-10 * abs(Wc).max()
    pt = TriMesh([[1, 1, 1]] * 3 + [[0, 0, 0]], [[0, 1, 2], [0, 1, 3]])
    assert np.isfinite(cotangents(pt)).all() and (cotangents(pt)[0] == 0).all()


def test_clamp_negative_option():
    M, _ = _grid(10, jitter=0.4, seed=3)
    W, Wc = stiffness(M), stiffness(M, clamp_negative=True)
    _check_laplacian_structure(Wc, M.n_vertices)
    offc = Wc - sp.diags(Wc.diagonal())
    assert offc.max() <= 0 and abs(W - Wc).max() > 0
    # on a mesh with no negative cotangent sums the option changes nothing
    S = icosphere(3)
    assert abs(stiffness(S, clamp_negative=True) - stiffness(S)).max() < 1e-15


def test_two_components_and_boundary():
    A, B = icosphere(2), _open_sphere()
    n = A.n_vertices
    M = TriMesh(np.vstack([A.vertices, B.vertices + 5]), np.vstack([A.faces, B.faces + n]))
    W = stiffness(M)
    _check_laplacian_structure(W, M.n_vertices)
    ind = np.r_[np.ones(n), np.zeros(B.n_vertices)]
    assert np.abs(W @ ind).max() < 1e-12 * abs(W).max()               # per-component constants: zero energy
    assert abs(W[:n, n:]).max() == 0                                    # no coupling between components
    assert abs(W[:n, :n] - stiffness(A)).max() < 1e-14 and abs(W[n:, n:] - stiffness(B)).max() < 1e-14
    ev = eigsh(W, k=3, M=mass_matrix(M), sigma=-1e-3, which="LM")[0]
    assert np.sum(np.abs(ev) < 1e-8) == 2                                # kernel dimension = #components


def test_laplacian_operator(wolf):
    for kind in MASS_KINDS:
        L, W, a = laplacian(wolf, kind), stiffness(wolf), mass(wolf, kind)
        f = np.random.default_rng(7).standard_normal((wolf.n_vertices, 3))
        assert L.shape == (wolf.n_vertices,) * 2
        assert np.allclose(L @ f[:, 0], (W @ f[:, 0]) / a)
        assert np.allclose(L @ f, (W @ f) / a[:, None])
        assert np.allclose(L.T @ f[:, 0], W @ (f[:, 0] / a))
        assert np.abs(L @ np.ones(wolf.n_vertices)).max() < 1e-8 * np.abs(L @ f[:, 0]).max()


def test_errors():
    S = icosphere(1)
    with pytest.raises(OptionError, match="barycentric"):
        mass(S, "voronoi")
    # an unreferenced vertex has zero mass: L cannot be formed, and the message says what to do
    U = TriMesh(np.vstack([S.vertices, [[5, 5, 5]]]), S.faces)
    assert mass(U)[-1] == 0 and np.abs(stiffness(U)[-1]).max() == 0
    with pytest.raises(UnreferencedVertexError, match="prepare_mesh") as e:
        laplacian(U)
    assert isinstance(e.value, FmhamilError) and "[42]" in str(e.value)
