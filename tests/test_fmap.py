"""Tests of fmhamil.fmap: face gradient, reduced operators, the energy, the three solvers and the estimator."""
import warnings

import numpy as np
import pytest

from fmhamil.basis import Basis, lbo_basis
from fmhamil.data import load_pair, permute_vertices
from fmhamil.descriptor import descriptors
from fmhamil.errors import FmhamilError, NonFiniteError, NonManifoldError, OptionError, ShapeError
from fmhamil.fmap import (FMapProblem, FunctionalMap, energy_terms, face_gradient, fmap_energy, fmap_hessian, fmap_rhs,
                          multiplicative_operators, orientation_operators, solve_exact, solve_fmap, solve_gd, solve_lbfgs,
                          solve_rowwise)
from fmhamil.mesh import TriMesh, face_areas, face_normals, icosphere, torus
from fmhamil.operators import stiffness

K = 30
W8 = dict(alpha=0.1, w_dcomm=0.1, w_orient=0.01)


def _pullback(T, Bs, Bt):
    "Private p2p -> fmap: C = Pᵀ, P = Φ_sᵀ A_s Φ_t[T] (the package convention)."
    return (Bs.vectors.T @ (Bs.mass[:, None] * Bt.vectors[T])).T


def _rel(X, Y):
    return np.linalg.norm(X - Y) / np.linalg.norm(Y)


def _mirror(mesh):
    "The reflection x -> -x with reversed faces (outward normals kept): intrinsically identical, orientation flipped."
    return TriMesh(mesh.vertices * [-1.0, 1.0, 1.0], mesh.faces[:, ::-1])


@pytest.fixture(scope="module")
def wolf(data_dir):
    pair = load_pair("wolf", data_dir)
    Bs, Bt = lbo_basis(pair.source, K, cache=False), lbo_basis(pair.target, K, cache=False)
    Fs, Ft = descriptors(Bs, n=100, n_keep=30), descriptors(Bt, n=100, n_keep=30)
    return pair, Bs, Bt, Fs, Ft, FMapProblem(pair.source, pair.target, Bs, Bt, Fs, Ft)


def _random_problem(seed=0, ks=7, kt=6, d=28, p=3, ops=True):
    rng = np.random.default_rng(seed)
    kw = {}
    if ops:
        kw = dict(D=(rng.normal(size=(p, ks, ks)), rng.normal(size=(p, kt, kt))),
                  O=(rng.normal(size=(p, ks, ks)), rng.normal(size=(p, kt, kt))))
    return FMapProblem.from_arrays(rng.normal(size=(ks, d)), rng.normal(size=(kt, d)), np.sort(rng.uniform(-5, 20, ks)),
                                   np.sort(rng.uniform(-5, 20, kt)), **kw)


# ---------------------------------------------------------------- face gradient and operators
def test_face_gradient_is_exact_on_linear_functions_and_matches_dirichlet_energy():
    M = torus(30, 14)
    G = face_gradient(M)
    g = np.array([0.4, -1.0, 2.0])
    N = face_normals(M)
    assert np.allclose((G @ (M.vertices @ g)).reshape(-1, 3), g - (N @ g)[:, None] * N, atol=1e-12)
    # Σ_F |F| |∇f|² = fᵀ W f: the cotangent stiffness is the Dirichlet energy of the piecewise-linear f
    f = np.random.default_rng(0).normal(size=M.n_vertices)
    grad = (G @ f).reshape(-1, 3)
    assert np.isclose(face_areas(M) @ (grad ** 2).sum(1), f @ (stiffness(M) @ f), rtol=1e-10)


def test_multiplicative_operators(wolf):
    pair, Bs, _, Fs, _, _ = wolf
    D = multiplicative_operators(Bs, np.hstack([np.ones((Bs.n, 1)), Fs[:, :3]]), k=12)
    assert D.shape == (4, 12, 12) and np.allclose(D[0], np.eye(12), atol=1e-10)
    assert np.allclose(D, D.transpose(0, 2, 1))
    assert np.allclose(D[1], Bs.vectors[:, :12].T @ (Bs.mass[:, None] * Fs[:, :1] * Bs.vectors[:, :12]))


def test_orientation_operator_sphere_and_reflection(wolf):
    S = icosphere(3)
    B = lbo_basis(S, 16, cache=False)
    O = orientation_operators(S, B, S.vertices[:, 2:])[0]            # ∂/∂φ about z: antisymmetric on whole eigenspaces
    assert np.linalg.norm(O + O.T) < 1e-8 * np.linalg.norm(O) and np.linalg.norm(O) > 1
    pair, Bs, _, Fs, _, _ = wolf
    mir = _mirror(pair.source)
    Bm = lbo_basis(mir, K, cache=False)
    assert np.allclose(np.abs(Bm.vectors), np.abs(Bs.vectors), atol=1e-6)
    Os = orientation_operators(pair.source, Bs, Fs[:, :4])
    Om = orientation_operators(mir, Bm, Fs[:, :4])
    s = np.sign(np.einsum("ij,ij->j", Bs.vectors, Bm.vectors))        # sign convention of each function
    assert _rel(Om, -(s[:, None] * Os * s[None, :])) < 1e-6           # a reflection flips the operator


def test_orientation_needs_consistent_normals(wolf):
    pair, Bs, _, Fs, _, _ = wolf
    F = pair.source.faces.copy(); F[0] = F[0, ::-1]
    bad = TriMesh(pair.source.vertices, F)
    with pytest.raises(NonManifoldError, match="prepare_mesh"):
        orientation_operators(bad, Basis(Bs.vectors, Bs.values, Bs.mass), Fs[:, :2])


# ---------------------------------------------------------------- energy
def test_gradient_matches_finite_differences():
    prob = _random_problem()
    C = np.random.default_rng(1).normal(size=(prob.k_t, prob.k_s))
    e, g = fmap_energy(C, prob, 0.7, 0.3, 0.2, grad=True)
    h = 1e-6
    E = np.eye(C.size).reshape(-1, *C.shape)
    fd = np.array([(fmap_energy(C + h * d, prob, 0.7, 0.3, 0.2) - fmap_energy(C - h * d, prob, 0.7, 0.3, 0.2)) / (2 * h)
                   for d in E]).reshape(C.shape)
    assert np.abs(fd - g).max() < 1e-7 * np.abs(g).max()
    t = energy_terms(C, prob)
    assert np.isclose(e, t["data"] + 0.7 * t["lap"] + 0.3 * t["descr"] + 0.2 * t["orient"])


def test_gradient_on_a_real_problem_with_all_terms(wolf):
    *_, prob = wolf
    small = prob.truncate(8, 9)
    C = np.random.default_rng(2).normal(size=(9, 8))
    e, g = fmap_energy(C, small, **W8, grad=True)
    h = 1e-5
    rng = np.random.default_rng(3)
    for _ in range(5):                                                  # random directional derivatives
        d = rng.normal(size=C.shape)
        fd = (fmap_energy(C + h * d, small, **W8) - fmap_energy(C - h * d, small, **W8)) / (2 * h)
        assert abs(fd - (g * d).sum()) < 1e-6 * abs(e)


def test_lap_term_is_the_diagonal_commutator(wolf):
    *_, prob = wolf
    C = np.random.default_rng(4).normal(size=(K, K))
    R = np.diag(prob.theta_t) @ C - C @ np.diag(prob.theta_s)
    assert np.isclose(energy_terms(C, prob, descr=False, orient=False)["lap"], (R ** 2).sum())
    assert np.isclose(prob.eig_scale, max(abs(prob.values_s).max(), abs(prob.values_t).max()))


# ---------------------------------------------------------------- solvers
def test_three_solvers_agree_on_a_well_conditioned_problem():
    prob = _random_problem(5, ks=8, kt=8, d=32, ops=False)
    C_row, i_row = solve_rowwise(prob, 0.5)
    for C, info in (solve_gd(prob, 0.5, gtol=1e-10), solve_gd(prob, 0.5, gtol=1e-10, step="fixed", maxiter=20000),
                    solve_lbfgs(prob, 0.5, gtol=1e-8), solve_lbfgs(prob, 0.5, gtol=1e-8, precondition=False)):
        assert info["converged"] and _rel(C, C_row) < 1e-6
        assert abs(info["energy"] - i_row["energy"]) < 1e-9 * i_row["energy"]


def test_full_energy_solvers_agree():
    prob = _random_problem(6, ks=6, kt=6, d=24, p=2)
    C_lb, i_lb = solve_lbfgs(prob, 0.5, 0.2, 0.1, gtol=1e-8)
    C_pl, _ = solve_lbfgs(prob, 0.5, 0.2, 0.1, gtol=1e-8, precondition=False)
    C_gd, _ = solve_gd(prob, 0.5, 0.2, 0.1, gtol=1e-9, maxiter=50000)
    assert _rel(C_pl, C_lb) < 1e-6 and _rel(C_gd, C_lb) < 1e-6
    g0 = fmap_energy(np.eye(6), prob, 0.5, 0.2, 0.1, grad=True)[1]
    assert np.abs(fmap_energy(C_lb, prob, 0.5, 0.2, 0.1, grad=True)[1]).max() < 1e-7 * np.abs(g0).max()


def test_exact_solver_is_the_minimiser_of_the_quadratic_form():
    "E(C) = cᵀHc − 2 vec(BAᵀ)ᵀc + ‖B‖² for any C, the exact solution zeroes the gradient and L-BFGS reaches its energy."
    prob = _random_problem(7, ks=6, kt=7, d=24, p=3)
    X = np.random.default_rng(0).normal(size=(7, 6))
    H, b = fmap_hessian(prob, 0.5, 0.2, 0.1), fmap_rhs(prob)
    assert np.allclose(H, H.T) and np.linalg.eigvalsh(H).min() > 0
    assert X.ravel() @ H @ X.ravel() - 2 * b @ X.ravel() + np.sum(prob.B ** 2) == pytest.approx(fmap_energy(X, prob, 0.5, 0.2, 0.1), rel=1e-12)
    C_ex, i_ex = solve_exact(prob, 0.5, 0.2, 0.1)
    C_lb, i_lb = solve_lbfgs(prob, 0.5, 0.2, 0.1, gtol=1e-8)
    g0 = np.abs(fmap_energy(np.zeros((7, 6)), prob, 0.5, 0.2, 0.1, grad=True)[1]).max()
    assert np.abs(fmap_energy(C_ex, prob, 0.5, 0.2, 0.1, grad=True)[1]).max() < 1e-9 * g0
    assert _rel(C_lb, C_ex) < 1e-5 and i_ex["energy"] == pytest.approx(i_lb["energy"], rel=1e-9)
    C_row, _ = solve_rowwise(prob, 0.5)                       # without operator terms: the row-wise solution
    assert _rel(solve_fmap(prob, "exact", 0.5)[0], C_row) < 1e-9


def test_exact_solver_refuses_a_large_problem():
    prob = _random_problem(8, ks=70, kt=70, d=10, ops=False)
    with pytest.raises(OptionError, match="at most 4096 unknowns.*lbfgs"):
        solve_exact(prob, 0.1)


def test_wolf_rowwise_and_lbfgs_agree_gd_approaches_from_above(wolf):
    *_, prob = wolf
    C_row, i_row = solve_rowwise(prob, 0.1)
    C_lb, i_lb = solve_lbfgs(prob, 0.1, gtol=1e-8)
    assert _rel(C_lb, C_row) < 1e-6 and abs(i_lb["energy"] / i_row["energy"] - 1) < 1e-9
    with pytest.warns(RuntimeWarning, match="gradient descent stopped"):
        C_gd, i_gd = solve_gd(prob, 0.1, maxiter=300)
    assert not i_gd["converged"] and i_gd["energy"] >= i_row["energy"] * (1 - 1e-12)
    assert i_gd["energy"] < fmap_energy(np.eye(K), prob, 0.1)        # but it descended


# ---------------------------------------------------------------- maps with known answers
def test_shape_to_itself_recovers_signed_identity(wolf):
    pair, Bs, _, Fs, _, _ = wolf
    perm = np.random.default_rng(7).permutation(pair.source.n_vertices)
    same = permute_vertices(pair.source, perm)
    signs = np.where(np.random.default_rng(8).random(K) < 0.5, -1.0, 1.0)
    Bp = lbo_basis(same, K, cache=False)
    Bp = Basis(Bp.vectors * signs, Bp.values, Bp.mass, mesh_key=Bp.mesh_key)
    prob = FMapProblem(pair.source, same, Bs, Bp, Fs, Fs[perm])
    for fm in (FunctionalMap(alpha=0.1, solver="rowwise"), FunctionalMap(**W8, gtol=1e-8)):
        C = fm.fit(prob).C_
        assert np.abs(C - np.diag(signs)).max() < 1e-4
        assert fm.energy_ < 1e-10


def test_near_isometric_pair_gives_a_near_diagonal_map(wolf):
    pair, Bs, Bt, _, _, prob = wolf
    fm = FunctionalMap(k_s=20, k_t=20, **W8).fit(prob)
    C, C_gt = fm.C_, _pullback(pair.gt, Bs, Bt)[:20, :20]
    assert fm.info_["converged"] and C.shape == (20, 20)
    # the ground-truth map of wolf0 -> wolf2 is itself diagonal up to sign in the low block
    assert np.abs(np.diag(C_gt)[:10]).min() > 0.85
    # fitted before refinement: the right signs on the diagonal, little mass off it (magnitudes shrink)
    assert np.array_equal(np.sign(np.diag(C)), np.sign(np.diag(C_gt)))
    blk = C[:10, :10]
    assert ((blk - np.diag(np.diag(blk))) ** 2).sum() < 0.1 * (blk ** 2).sum()
    assert np.abs(np.diag(blk)).min() > 0.3 and abs(C[0, 0] - 1) < 0.05


def test_orientation_term_tells_a_shape_from_its_mirror_image(wolf):
    pair, Bs, _, Fs, _, _ = wolf
    mir = _mirror(pair.source)
    Bm = lbo_basis(mir, K, cache=False)
    s = np.sign(np.einsum("ij,ij->j", Bs.vectors, Bm.vectors))
    C = np.diag(s)                                       # the vertex identity i -> i, in each basis's signs
    self_terms = energy_terms(np.eye(K), FMapProblem(pair.source, pair.source, Bs, Bs, Fs, Fs))
    mirror_terms = energy_terms(C, FMapProblem(pair.source, mir, Bs, Bm, Fs, Fs))
    for key in ("data", "lap", "descr"):                 # intrinsically identical: these terms vanish for both
        assert self_terms[key] < 1e-12 and mirror_terms[key] < 1e-8
    assert self_terms["orient"] < 1e-12 and mirror_terms["orient"] > 1.0


def test_energy_invariant_under_target_renumbering(wolf):
    pair, Bs, Bt, Fs, Ft, prob = wolf
    perm = np.random.default_rng(9).permutation(pair.target.n_vertices)
    tgt = permute_vertices(pair.target, perm)
    Btp = lbo_basis(tgt, K, cache=False)
    prob_p = FMapProblem(pair.source, tgt, Bs, Btp, Fs, descriptors(Btp, n=100, n_keep=30))
    C = np.random.default_rng(10).normal(size=(K, K))
    assert np.isclose(fmap_energy(C, prob, **W8), fmap_energy(C, prob_p, **W8), rtol=1e-8)
    assert _rel(FunctionalMap(**W8).fit(prob_p).C_, FunctionalMap(**W8).fit(prob).C_) < 1e-5


# ---------------------------------------------------------------- problem and estimator API
def test_truncate_equals_direct_construction(wolf):
    pair, Bs, Bt, Fs, Ft, _ = wolf
    big = FMapProblem(pair.source, pair.target, Bs, Bt, Fs, Ft, normalize_ops=False)
    big.operators("descr"), big.operators("orient")
    small = big.truncate(10, 12)
    direct = FMapProblem(pair.source, pair.target, Bs, Bt, Fs, Ft, k_s=10, k_t=12, normalize_ops=False)
    C = np.random.default_rng(11).normal(size=(12, 10))
    assert np.isclose(fmap_energy(C, small, 0.3, 0.2, 0.1), fmap_energy(C, direct, 0.3, 0.2, 0.1), rtol=1e-10)


def test_estimator(wolf):
    pair, Bs, Bt, Fs, Ft, prob = wolf
    fm = FunctionalMap(k_s=12, k_t=15, alpha=0.1, solver="rowwise")
    with pytest.raises(OptionError, match="not fitted"): fm.transport(np.ones(12))
    fm.fit(pair.source, pair.target, Bs, Bt, Fs, Ft)
    assert fm.C_.shape == (15, 12) and fm.info_["solver"] == "rowwise"
    assert np.isclose(fm.energy_, fmap_energy(fm.C_, fm.problem_, 0.1))
    assert np.allclose(fm.C_, FunctionalMap(k_s=12, k_t=15, alpha=0.1, solver="rowwise").fit(prob).C_)
    assert np.allclose(fm.transport(np.eye(12)), fm.C_)
    assert set(fm.terms_) == {"data", "lap"} and "fitted" in repr(fm)


def test_bad_inputs_raise_fmhamil_errors(wolf):
    pair, Bs, Bt, Fs, Ft, prob = wolf
    nan = Fs.copy(); nan[5, 2] = np.nan
    cases = [
        (ShapeError, "descriptors", lambda: FMapProblem(None, None, Bs, Bt, Fs, Ft[:, :5])),
        (ShapeError, "vertices", lambda: FMapProblem(None, None, Bs, Bt, Fs[:50], Ft)),
        (NonFiniteError, "NaN", lambda: FMapProblem(None, None, Bs, Bt, nan, Ft)),
        (ShapeError, "got 31", lambda: FMapProblem(None, None, Bs, Bt, Fs, Ft, k_t=31)),
        (ShapeError, "not the mesh", lambda: FMapProblem(pair.target, pair.target, Bs, Bt, Fs, Ft)),
        (ShapeError, "Basis", lambda: FMapProblem(None, None, Bs.vectors, Bt, Fs, Ft)),
        (OptionError, "meshes", lambda: fmap_energy(np.eye(K), FMapProblem(None, None, Bs, Bt, Fs, Ft), w_orient=1.0)),
        (ShapeError, "k_t, k_s", lambda: fmap_energy(np.eye(4), prob)),
        (NonFiniteError, "NaN", lambda: fmap_energy(np.full((K, K), np.nan), prob)),
        (OptionError, "alpha", lambda: fmap_energy(np.eye(K), prob, alpha=-1.0)),
        (OptionError, "solver", lambda: FunctionalMap(solver="adam")),
        (OptionError, "rowwise", lambda: FunctionalMap(solver="rowwise", w_orient=1.0)),
        (OptionError, "step", lambda: solve_gd(prob, step="newton")),
        (ShapeError, "k_s", lambda: prob.truncate(K + 1)),
        (ShapeError, "columns", lambda: FMapProblem.from_arrays(np.ones((3, 4)), np.ones((3, 5)), [0, 1, 2], [0, 1, 2])),
        (ShapeError, "operators", lambda: FMapProblem.from_arrays(np.ones((3, 4)), np.ones((3, 4)), [0, 1, 2], [0, 1, 2],
                                                                 D=(np.ones((2, 3, 3)), np.ones((2, 4, 4))))),
        (OptionError, "from_arrays", lambda: fmap_energy(np.eye(3), FMapProblem.from_arrays(
            np.ones((3, 4)), np.ones((3, 4)), [0, 1, 2], [0, 1, 2]), w_dcomm=1.0)),
    ]
    for err, match, call in cases:
        with pytest.raises(err, match=match) as info: call()
        assert isinstance(info.value, FmhamilError)
