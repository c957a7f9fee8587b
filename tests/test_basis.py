"""Spectral bases and what they stand on (fmhamil.cholmod, fmhamil.eigen, fmhamil.cache): exactness (residuals,
orthonormality, known spectra), bounds, invariances, cache, the CHOLMOD binding and its fallback."""
import numpy as np
import pytest

from fmhamil.basis import (Basis, ReducedHamiltonian, hamiltonian_basis, hamiltonian_potential, lbo_basis,
                           participation, principal_angles)
from fmhamil.eigen import eigensolve
from fmhamil.errors import ConvergenceError, FmhamilError, OptionError, ShapeError
from fmhamil.mesh import TriMesh, icosphere, load_mesh, normalize_unit_area, torus
from fmhamil.operators import mass, stiffness
from fmhamil.data import permute_vertices, synthetic_shape


@pytest.fixture(scope="module")
def wolf(data_dir):
    return load_mesh(data_dir / "tosca" / "wolf0.off")


@pytest.fixture(scope="module")
def creature():
    return synthetic_shape(2000)


def _generalized_residual(mesh, B):
    "max_i ||(W + mu A diag(v)) x_i - theta_i A x_i||_A^-1 / max(|theta|, 1), computed independently."
    unit, _, _ = normalize_unit_area(mesh)
    W, a = stiffness(unit), mass(unit)
    X = B.vectors
    HX = W @ X
    if B.potential is not None and B.mu != 0:
        HX = HX + B.mu * (a * B.potential)[:, None] * X
    R = (HX - a[:, None] * X * B.values) / np.sqrt(a)[:, None]
    return np.linalg.norm(R, axis=0).max() / max(np.abs(B.values).max(), 1.0)


def test_sphere_spectrum_and_multiplicities():
    r = 1.7
    S = icosphere(4, radius=r)
    B = lbo_basis(S, 25, cache=False)
    # unit-area sphere: r^2 = 1/(4 pi) -> eigenvalues 4 pi l(l+1), multiplicity 2l+1
    l = np.repeat(np.arange(5), 2 * np.arange(5) + 1)
    assert np.allclose(B.values, 4 * np.pi * l * (l + 1), rtol=0.02, atol=1e-8)
    # the scale maps eigenvalues back to the original sphere: l(l+1)/r^2
    assert np.allclose(B.values[1:4] * B.scale ** 2, 2 / r ** 2, rtol=0.01)


@pytest.mark.parametrize("k", [20, 40, 150])
def test_block_lanczos_finds_every_cluster_member(k):
    # the k-th eigenvalue of the icosphere falls inside split 2l+1 clusters: every member below it must be found
    # (measured: ARPACK with ncv = 2k+1 misses one of the four 249.35 states at k = 20 and returns a 249.48 instead)
    import scipy.linalg
    unit, _, _ = normalize_unit_area(icosphere(4))
    W, a = stiffness(unit), mass(unit)
    d = 1 / np.sqrt(a)
    dense = scipy.linalg.eigh((W.multiply(d[:, None]).multiply(d[None, :])).toarray(), eigvals_only=True,
                              subset_by_index=[0, k - 1])
    theta, X, info = eigensolve(W, a, k)
    assert info["method"] == "lanczos" and info["steps"] > 0
    assert np.abs(theta - dense).max() <= 1e-8 * dense.max()
    assert np.abs(X.T @ (a[:, None] * X) - np.eye(k)).max() < 1e-9 and info["max_residual"] <= 1e-8


def test_eigensolve_methods_agree(creature):
    unit, _, _ = normalize_unit_area(creature)
    W, a = stiffness(unit), mass(unit)
    v = hamiltonian_potential(unit, "gaussian")
    for pot, mu in ((None, 0.0), (v, 2.0), (-np.abs(v), 1.0)):
        lz, Xl, il = eigensolve(W, a, 30, pot, mu)
        ar, Xa, ia = eigensolve(W, a, 30, pot, mu, method="arpack")
        assert il["method"] == "lanczos" and ia["method"] == "arpack"
        assert np.allclose(lz, ar, rtol=1e-9, atol=1e-9 * np.abs(ar).max())
        # a potential that lifts the spectrum moves the shift up, never past θ_1 (the factor proves it)
        assert il["sigma"] >= ia["sigma"] and il["sigma"] < lz[0]
    with pytest.raises(OptionError):
        eigensolve(W, a, 5, method="lobpcg")
    with pytest.raises(OptionError):
        eigensolve(W, a, 5, block=0)


def test_lbo_exact(creature):
    B = lbo_basis(creature, 60, cache=False)
    assert B.orthonormality_error() < 1e-9
    assert _generalized_residual(creature, B) < 1e-8
    assert np.all(np.diff(B.values) >= -1e-9) and abs(B.values[0]) < 1e-8
    assert np.allclose(B.mass.sum(), 1.0)


def test_mu_zero_is_lbo(creature):
    L = lbo_basis(creature, 30, cache=False)
    H = hamiltonian_basis(creature, 30, mu=0.0, cache=False)
    assert np.allclose(L.values, H.values, atol=1e-8)
    assert principal_angles(L, H, 25).max() < 1e-6


@pytest.mark.parametrize("normalize,mu", [("none", 1.0), ("rms", 100.0), ("minmax", 2000.0)])
def test_hamiltonian_exact_and_weyl_bounds(creature, normalize, mu):
    L = lbo_basis(creature, 40, cache=False)
    H = hamiltonian_basis(creature, 40, mu=mu, potential="gaussian", normalize=normalize, cache=False)
    assert H.orthonormality_error() < 1e-9 and _generalized_residual(creature, H) < 1e-8
    v = H.potential
    tol = 1e-7 * max(1.0, np.abs(H.values).max())
    assert np.all(L.values + mu * v.min() - tol <= H.values)
    assert np.all(H.values <= L.values + mu * v.max() + tol)
    if normalize == "none":
        assert v.min() < 0                      # signed Gaussian curvature: a negative potential works


def test_negative_potential_gives_smallest_pairs():
    # a potential that is very negative on a patch: the lowest states localise there, and eigsh must find them
    S = icosphere(3)
    v = -np.exp(-20 * np.sum((S.vertices - S.vertices[0]) ** 2, 1))
    H = hamiltonian_basis(S, 10, mu=500.0, potential=v, normalize="none", cache=False)
    unit, _, _ = normalize_unit_area(S)
    W, a = stiffness(unit).toarray(), mass(unit)
    D = 1 / np.sqrt(a)
    dense = np.linalg.eigvalsh(D[:, None] * W * D[None, :] + 500.0 * np.diag(v))
    assert np.allclose(H.values, dense[:10], rtol=1e-8, atol=1e-6)


def test_invariance_permutation_and_rigid_motion(creature):
    B = hamiltonian_basis(creature, 20, mu=2000.0, normalize="minmax", cache=False)
    perm = np.random.default_rng(1).permutation(creature.n_vertices)
    P = hamiltonian_basis(permute_vertices(creature, perm), 20, mu=2000.0, normalize="minmax", cache=False)
    assert np.allclose(P.values, B.values, rtol=1e-8, atol=1e-8)
    # same subspace, function by function (the sign rule is permutation invariant)
    simple = [i for i in range(20) if (i == 0 or B.values[i] - B.values[i - 1] > 1e-4 * abs(B.values).max())
              and (i == 19 or B.values[i + 1] - B.values[i] > 1e-4 * abs(B.values).max())]
    assert len(simple) > 5
    assert np.allclose(P.vectors[:, simple], B.vectors[perm][:, simple], atol=1e-6)
    c, s = np.cos(0.7), np.sin(0.7)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    M2 = creature.copy(vertices=creature.vertices @ R.T * 3.0 + [5, -2, 1])
    Q = hamiltonian_basis(M2, 20, mu=2000.0, normalize="minmax", cache=False)
    assert np.allclose(Q.values, B.values, rtol=1e-7, atol=1e-7)
    assert np.allclose(Q.vectors[:, simple], B.vectors[:, simple], atol=1e-6)


def test_deterministic(creature):
    a = lbo_basis(creature, 20, cache=False)
    b = lbo_basis(creature, 20, cache=False)
    assert np.array_equal(a.vectors, b.vectors)


def test_reconstruction_error_falls_with_k(creature):
    B = lbo_basis(creature, 120, cache=False)
    X = creature.vertices
    errs = []
    for k in (10, 30, 60, 120):
        rec = B.reconstruct(B.project(X, k))
        errs.append(np.sqrt((B.mass[:, None] * (rec - X) ** 2).sum()))
    assert all(e2 < e1 for e1, e2 in zip(errs, errs[1:]))


def test_raw_curvature_collapses_smoothed_does_not(creature):
    "The documented failure mode: large mu on raw K localises the first functions onto single vertices."
    L = lbo_basis(creature, 10, cache=False)
    raw = hamiltonian_basis(creature, 10, mu=100.0, normalize="none", cache=False)
    mm = hamiltonian_basis(creature, 10, mu=5000.0, normalize="minmax", cache=False)
    n = creature.n_vertices
    # IPR ~ 1/(area of support): raw K at mu = 100 puts each function on a few vertices (IPR ~ n/2),
    # the min-max potential at the paper's mu = 5000 localises (more than LBO) but stays spread out
    assert np.median(participation(raw)) > 0.25 * n
    assert np.median(participation(L)) < np.median(participation(mm)) < 0.05 * n


def test_reduced_hamiltonian_close_to_exact(creature):
    R = ReducedHamiltonian(creature, m=300, normalize="minmax", cache=False)
    for mu in (100.0, 1000.0):
        approx = R.basis(mu, 30)
        exact = hamiltonian_basis(creature, 30, mu=mu, normalize="minmax", cache=False)
        assert approx.orthonormality_error() < 1e-9
        # Rayleigh-Ritz: upper bounds, and close (measured: <= 0.6% at mu = 1000)
        assert np.all(approx.values >= exact.values - 1e-6 * np.abs(exact.values).max())
        assert np.max(np.abs(approx.values - exact.values) / np.maximum(np.abs(exact.values), 1.0)) < 0.01
        # the first 10 approximate functions lie in the span of the first 15 exact ones (a cluster may straddle 10)
        assert np.sin(principal_angles(approx, exact, 10, 15)).max() < 0.1


def test_cache_roundtrip_and_corruption(creature, tmp_path):
    a = hamiltonian_basis(creature, 15, mu=10.0, normalize="rms", cache=tmp_path)
    files = list(tmp_path.glob("*.npz"))
    assert len(files) == 1
    b = hamiltonian_basis(creature, 15, mu=10.0, normalize="rms", cache=tmp_path)
    assert "cached" in b.info and np.array_equal(a.vectors, b.vectors) and np.array_equal(a.potential, b.potential)
    # a different parameter is a different entry
    hamiltonian_basis(creature, 15, mu=11.0, normalize="rms", cache=tmp_path)
    assert len(list(tmp_path.glob("*.npz"))) == 2
    # corrupt the first entry: detected, recomputed, rewritten
    files[0].write_bytes(files[0].read_bytes()[:200])
    with pytest.warns(UserWarning, match="corrupt"):
        c = hamiltonian_basis(creature, 15, mu=10.0, normalize="rms", cache=tmp_path)
    assert "cached" not in c.info and np.allclose(c.vectors, a.vectors)
    d = hamiltonian_basis(creature, 15, mu=10.0, normalize="rms", cache=tmp_path)
    assert "cached" in d.info


def test_bad_inputs(creature):
    with pytest.raises(ShapeError):
        lbo_basis(creature, 0, cache=False)
    with pytest.raises(ShapeError):
        lbo_basis(creature, creature.n_vertices, cache=False)
    with pytest.raises(OptionError):
        hamiltonian_basis(creature, 5, mu=1.0, potential="nope", cache=False)
    with pytest.raises(OptionError):
        hamiltonian_basis(creature, 5, mu=1.0, normalize="zscore", cache=False)
    with pytest.raises(OptionError):
        hamiltonian_basis(creature, 5, mu=float("nan"), cache=False)
    with pytest.raises(ShapeError):
        hamiltonian_basis(creature, 5, mu=1.0, potential=np.ones(3), cache=False)
    with pytest.raises(FmhamilError):
        hamiltonian_basis(creature, 5, mu=1.0, potential=np.full(creature.n_vertices, np.nan), cache=False)
    with pytest.raises(ShapeError):
        lbo_basis(np.zeros((3, 3)), 5, cache=False)
    with pytest.raises(ConvergenceError):
        unit, _, _ = normalize_unit_area(creature)
        eigensolve(stiffness(unit), mass(unit), 20, maxiter=1)


def test_wolf_basis(wolf):
    B = lbo_basis(wolf, 100, cache=False)
    assert B.orthonormality_error() < 1e-9 and _generalized_residual(wolf, B) < 1e-8



def test_cholmod_warnings_dropped_other_output_kept():
    # CHOLMOD prints a C-level warning for an indefinite matrix; it is dropped, while what another thread writes
    # to the same process-wide descriptors meanwhile (fmhamil.parallel.both runs two shapes at once) comes through
    import subprocess, sys, textwrap
    code = textwrap.dedent("""
        import sys, threading, time, scipy.sparse as sp
        from fmhamil.cholmod import quiet_c_output, spd_solver
        from fmhamil.errors import ConvergenceError
        def say(line):                               # one write a line: print's separate writes interleave between threads
            sys.stdout.write(line + "\\n"); sys.stdout.flush()
        def other():
            for i in range(5): say(f"other thread line {i}"); time.sleep(0.01)
        t = threading.Thread(target=other)
        with quiet_c_output():                       # nested windows in one thread do not deadlock
            t.start()
            try: spd_solver(sp.diags([1.0, -1.0, 2.0]))
            except ConvergenceError as e: say(f"ours: {e}".replace("\\n", " "))
            t.join()
        say("after")
    """)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "CHOLMOD" not in r.stdout + r.stderr
    lines = r.stdout.splitlines()                    # every line whole, in whatever order the threads wrote them
    assert all(f"other thread line {i}" in lines for i in range(5))
    assert any(l.startswith("ours: the shifted operator is not positive definite") for l in lines) and lines[-1] == "after"


def test_cholmod_split_solves_equal_one_thread_and_cholespy():
    "The direct CHOLMOD solve gives the same columns whether a block is split over two threads or not, and matches cholespy's interface."
    import scipy.sparse as sp
    import fmhamil.cholmod as fc
    from fmhamil.parallel import serial
    if fc._cholmod_lib() is None: pytest.skip("CHOLMOD is not callable directly here (the cholespy fallback is in use)")
    m = icosphere(4)
    from fmhamil.operators import mass, stiffness
    M = sp.csr_matrix(stiffness(m) + sp.diags(mass(m)))
    B = np.random.default_rng(0).standard_normal((m.n_vertices, 7))
    solve, backend = fc.spd_solver(M)
    X = solve(B)
    with serial(): Xs = solve(B)
    assert backend == "cholmod" and np.array_equal(X, Xs)
    assert np.abs(M @ X - B).max() < 1e-9 * np.abs(B).max()
    assert np.allclose(solve(B, 2), solve(solve(B)), rtol=0, atol=1e-12 * np.abs(solve(solve(B))).max())
    assert np.allclose(solve(B[:, 0]), X[:, 0], rtol=0, atol=1e-13 * np.abs(X).max())
    state = dict(fc._cm_state)
    try:
        fc._cm_state.update(tried=True, lib=None)                 # as if the library had another layout: cholespy's API
        solve2, backend2 = fc.spd_solver(M)
        assert backend2 == "cholmod" and np.abs(solve2(B) - X).max() < 1e-10 * np.abs(X).max()
        with pytest.raises(ConvergenceError, match="not positive definite"): fc.spd_solver(sp.diags([1.0, -1.0, 2.0]))
    finally:
        fc._cm_state.update(state)
    with pytest.raises(ConvergenceError, match="not positive definite"): fc.spd_solver(sp.diags([1.0, -1.0, 2.0]))


# ---- the Hamiltonian study (issue 18): beta on the spectrum's scale, hybrid bases

def test_beta_is_mu_on_the_spectrum_scale(creature):
    from fmhamil.basis import beta_to_mu, mu_to_beta, weyl_eigenvalue
    from fmhamil.registry import compute_basis
    assert weyl_eigenvalue(100) == pytest.approx(4 * np.pi * 100)
    assert mu_to_beta(beta_to_mu(0.37, 150), 150) == pytest.approx(0.37)
    # Weyl's estimate is the right scale on a real shape: λ_k / 4πk near 1 at k = 60
    L = lbo_basis(creature, 61, cache=False)
    assert 0.6 < L.values[60] / weyl_eigenvalue(60) < 1.4
    B = compute_basis(creature, "hamiltonian", 20, beta=0.5, cache=False)
    assert B.mu == pytest.approx(0.5 * 4 * np.pi * 20)
    assert np.allclose(B.values, hamiltonian_basis(creature, 20, B.mu, cache=False).values)
    with pytest.raises(OptionError, match="not both"): compute_basis(creature, "hamiltonian", 20, mu=1.0, beta=1.0, cache=False)
    with pytest.raises(OptionError, match="finite"): beta_to_mu(float("nan"), 10)


@pytest.mark.parametrize("beta,share", [(1.0, 0.2), (4.0, 0.33)])
def test_hybrid_orthonormal_contains_lbo_and_diagonalises_w(creature, beta, share):
    from fmhamil.basis import beta_to_mu, hybrid_basis
    k = 60
    H = hybrid_basis(creature, k, beta_to_mu(beta, k), share=share, cache=False)
    L = lbo_basis(creature, k, cache=False)
    kl = H.info["n_lbo"]
    assert H.k == k and kl == k - round(share * k) and H.kind == "hybrid"
    assert H.orthonormality_error() < 1e-8                                  # A-orthonormal
    assert principal_angles(H, L, kl).max() < 1e-5                          # contains the LBO span it claims
    unit, _, _ = normalize_unit_area(creature)
    W, a = stiffness(unit), mass(unit)
    D = H.vectors.T @ (W @ H.vectors)
    assert np.abs(D - np.diag(H.values)).max() < 1e-6 * H.values.max()     # W diagonal with the stored energies
    assert np.all(np.diff(H.values) > -1e-6 * H.values.max())
    # the added functions are new: not in the span of the LBO functions of the same count
    assert principal_angles(H, L, k).max() > 0.1
    # and they come from the Hamiltonian span
    Hm = hamiltonian_basis(creature, k, beta_to_mu(beta, k), cache=False)
    G = Hm.vectors.T @ (a[:, None] * H.vectors[:, kl:])
    assert np.linalg.norm(G, axis=0).min() > 0.3


def test_hybrid_invariant_to_vertex_order_and_refuses_bad_share(creature):
    from fmhamil.basis import hybrid_basis
    perm = np.random.default_rng(4).permutation(creature.n_vertices)
    H = hybrid_basis(creature, 30, 500.0, cache=False)
    H2 = hybrid_basis(permute_vertices(creature, perm), 30, 500.0, cache=False)
    assert np.allclose(H2.values, H.values, rtol=1e-6)
    cos = np.abs(np.sum(H.mass[perm, None] * H.vectors[perm] * H2.vectors, 0))
    assert cos.min() > 0.999                                                 # the same functions, renumbered
    for bad in (0.0, 1.0, -0.5):
        with pytest.raises(OptionError, match="share"): hybrid_basis(creature, 30, 500.0, share=bad, cache=False)
