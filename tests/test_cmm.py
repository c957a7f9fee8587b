"""Compressed manifold modes (fmhamil.cmm): orthonormality, sparsity, the mu -> 0 limit, convergence,
determinism, vertex-permutation invariance and input errors."""
import numpy as np
import pytest

from fmhamil.cmm import MU_DEFAULT, _lbo_init, cmm_basis, cmm_objective
from fmhamil.errors import ConvergenceError, ShapeError, UnreferencedVertexError
from fmhamil.mesh import TriMesh, icosphere, load_mesh, normalize_unit_area
from fmhamil.operators import mass, stiffness

K = 20          # at the default mu: about 1300 ADMM iterations, a few seconds


@pytest.fixture(scope="module")
def wolf(data_dir):
    return load_mesh(data_dir / "tosca" / "wolf0.off")


@pytest.fixture(scope="module")
def wolf_cmm(wolf):
    return cmm_basis(wolf, K)


@pytest.fixture(scope="module")
def sphere():
    return icosphere(3)                              # 642 vertices


def test_orthonormal_and_sorted(wolf_cmm):
    B = wolf_cmm
    assert B.kind == "cmm" and B.mu == MU_DEFAULT and B.vectors.shape == (4344, K)
    assert B.orthonormality_error() <= 1e-8
    assert np.all(np.diff(B.values) >= 0)            # ascending Dirichlet energy
    assert np.isclose(B.mass.sum(), 1.0)             # unit-area mass


def test_converged_below_tolerance(wolf_cmm):
    i = wolf_cmm.info
    assert i["converged"] and i["r_primal"] <= i["eps_primal"] and i["r_dual"] <= i["eps_dual"]
    h = i["history"]
    assert h.shape[1] == 6 and h[-1, 1] < h[0, 1]    # primal residual went down


def test_objective_below_manifold_harmonics(wolf, wolf_cmm):
    # the LBO start is feasible; ADMM must end at a lower value of the CMM objective
    m, _, _ = normalize_unit_area(wolf)
    W, a = stiffness(m), mass(m)
    a = a / a.sum()
    lam = wolf_cmm.info["lbo_values"]
    _, Phi = _lbo_init(W, a, m.vertices, K)
    f_lbo = cmm_objective(Phi, W, a, MU_DEFAULT)
    f_cmm = cmm_objective(wolf_cmm.vectors, W, a, MU_DEFAULT)
    assert np.isclose(np.einsum("ij,ij->", Phi, W @ Phi), lam.sum())
    assert f_cmm < 0.9 * f_lbo
    assert np.isclose(f_cmm, wolf_cmm.info["objective"])


def test_sparse_at_default_mu(wolf_cmm):
    i = wolf_cmm.info
    # each mode lives on a patch: most entries are at the tolerance level (< 1e-4 max) or exactly zero
    assert i["sparsity"] > 0.6 and i["sparsity_E"] > 0.6
    Phi = wolf_cmm.vectors
    support = (np.abs(Phi) > 1e-4 * np.abs(Phi).max(0)).mean(0)
    assert support.max() < 0.6                       # every single mode is local, not just the average


def test_sparsity_grows_with_mu(sphere):
    sp_ = [cmm_basis(sphere, 9, mu).info["sparsity_E"] for mu in (30.0, 300.0, 3000.0)]
    assert sp_[0] < sp_[1] < sp_[2]
    assert sp_[2] > 0.5


def test_tiny_mu_gives_manifold_harmonics(sphere):
    B = cmm_basis(sphere, 9, 1e-3)
    lam = B.info["lbo_values"]                       # 0, then 2, 2, 2, then 6 x5 (times the unit-area scale)
    assert np.isclose(B.values.sum(), lam.sum(), rtol=0.02)
    assert np.allclose(B.values, lam, rtol=0.05, atol=0.05)
    # and the span is the same: the modes are a rotation of the first 9 eigenfunctions
    a = B.mass
    assert np.allclose(np.linalg.svd(B.vectors.T @ (a[:, None] * B.vectors))[1], 1, atol=1e-8)


def test_deterministic(sphere):
    B1, B2 = cmm_basis(sphere, 6, 300.0), cmm_basis(sphere, 6, 300.0)
    assert np.array_equal(B1.vectors, B2.vectors) and np.array_equal(B1.values, B2.values)


def test_vertex_permutation_invariance(wolf, wolf_cmm):
    rng = np.random.default_rng(3)
    p = rng.permutation(wolf.n_vertices)             # new vertex i is old vertex p[i]
    inv = np.argsort(p)
    Wp = TriMesh(wolf.vertices[p], inv[wolf.faces])
    Bp = cmm_basis(Wp, K)
    assert np.allclose(Bp.values, wolf_cmm.values, rtol=1e-8)
    X, Xp = wolf_cmm.vectors[p], Bp.vectors          # same sign convention: no flips needed
    assert np.abs(Xp - X).max() < 1e-8 * np.abs(X).max()   # measured: 2e-12


def test_nonconvergence_raises_or_warns(sphere):
    with pytest.raises(ConvergenceError, match="max_iter"):
        cmm_basis(sphere, 6, 300.0, max_iter=2)
    with pytest.warns(RuntimeWarning, match="did not converge"):
        B = cmm_basis(sphere, 6, 300.0, max_iter=2, on_nonconvergence="warn")
    assert B.orthonormality_error() <= 1e-8 and not B.info["converged"]


@pytest.mark.parametrize("k", [0, -3, 642, 700, 2.5, True])
def test_bad_k(sphere, k):
    with pytest.raises(ShapeError, match="k must be an integer"):
        cmm_basis(sphere, k)


def test_bad_arguments(sphere):
    with pytest.raises(ValueError, match="mu"): cmm_basis(sphere, 4, -1.0)
    with pytest.raises(ValueError, match="on_nonconvergence"): cmm_basis(sphere, 4, on_nonconvergence="ignore")
    with pytest.raises(ValueError, match="init"): cmm_basis(sphere, 4, init="svd")
    with pytest.raises(ShapeError, match="init"): cmm_basis(sphere, 4, init=np.ones((10, 4)))
    with pytest.raises(ValueError, match="mu"): cmm_basis(sphere, 4, "big")
    lonely = TriMesh(np.vstack([sphere.vertices, [[5.0, 5, 5]]]), sphere.faces)   # one vertex in no face
    with pytest.raises(UnreferencedVertexError, match="prepare_mesh"): cmm_basis(lonely, 4)
