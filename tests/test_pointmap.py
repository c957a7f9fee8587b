"""Tests of fmhamil.pointmap: nearest neighbours, p2p <-> functional map conversions, ICP and ZoomOut."""
import numpy as np
import pytest
from scipy.spatial.distance import cdist

from fmhamil.basis import Basis, hamiltonian_basis, lbo_basis
from fmhamil.errors import FmhamilError, NonFiniteError, OptionError, ShapeError
from fmhamil.mesh import icosphere, load_mesh, total_area
import scipy.linalg as sla

from fmhamil.data import permute_vertices
from fmhamil.mesh import adjacency_matrix
from fmhamil.pointmap import (_SEED_TARGETS, W_DESCR, _Sampled, _descriptor_step, _knn_method, fmap_to_p2p, icp_refine, knn,
                              local_nn, p2p_to_fmap, zoomout)

K = 50


# ---------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def wolf(data_dir):
    "wolf0 -> wolf2 (identity ground truth), their LBO bases with K functions."
    src, tgt = load_mesh(data_dir / "tosca/wolf0.off"), load_mesh(data_dir / "tosca/wolf2.off")
    return dict(src=src, tgt=tgt, gt=np.arange(src.n_vertices),
                Bs=lbo_basis(src, K, cache=False), Bt=lbo_basis(tgt, K, cache=False))


def err(p, q, target):
    "Mean Euclidean distance between the images of two maps, over sqrt(target area)."
    return np.linalg.norm(target.vertices[p] - target.vertices[q], axis=1).mean() / np.sqrt(total_area(target))


def permuted(B, perm):
    "The basis of the mesh renumbered so that new vertex j is old vertex perm[j]."
    return Basis(B.vectors[perm], B.values, B.mass[perm])


def manifold_points(n, d, seed):
    "n points on a random 2-D surface in R^d (like a spectral embedding): the cluster pruning has work to do."
    rng = np.random.default_rng(seed)
    uv = rng.uniform(0, 2 * np.pi, (n, 2))
    freq = rng.integers(1, 4, (d, 2)); phase = rng.uniform(0, 2 * np.pi, d)
    return np.cos(uv @ freq.T + phase) / np.sqrt(np.arange(1, d + 1))


# ---------------------------------------------------------------- knn
@pytest.mark.parametrize("d", [1, 3, 8, 9, 24, 60])
def test_knn_methods_match_brute_force(d):
    rng = np.random.default_rng(d)
    X, Y = rng.normal(size=(600, d)), rng.normal(size=(1100, d))
    D = cdist(X, Y, "sqeuclidean")                                             # direct differences: no cancellation
    ref = D.argmin(1)
    for method in ("tree", "blas", "cluster", "auto"):
        idx, dist = knn(X, Y, return_distance=True, method=method, chunk=97)   # odd chunk: partial blocks
        assert idx.dtype == np.int64 and idx.shape == (600,)
        assert np.array_equal(idx, ref), method
        assert np.allclose(dist, np.sqrt(D.min(1)), rtol=1e-12, atol=1e-12)


def test_knn_cluster_exact_on_manifold_data():
    "Structured data, where whole cells are pruned: still the exact answer (and the auto rule picks 'cluster')."
    Y = manifold_points(6000, 30, 0)
    X = manifold_points(6000, 30, 1) + 0.01 * np.random.default_rng(2).normal(size=(6000, 30))
    ref = knn(X, Y, method="blas")
    assert _knn_method(6000, 6000, 30) == "cluster"
    assert np.array_equal(knn(X, Y, method="cluster"), ref)
    assert np.array_equal(knn(X[:, :6], Y[:, :6], method="tree"), knn(X[:, :6], Y[:, :6], method="cluster"))


def test_knn_permutation_and_self():
    rng = np.random.default_rng(3)
    X, Y = rng.normal(size=(300, 12)), rng.normal(size=(500, 12))
    perm = rng.permutation(500)
    for method in ("tree", "blas", "cluster"):
        assert np.array_equal(perm[knn(X, Y[perm], method=method)], knn(X, Y, method=method))
        assert np.array_equal(knn(Y, Y, method=method), np.arange(500))


def first_nearest(X, Y):
    "Brute force by direct differences; an exact tie goes to the lowest index."
    D = cdist(X, Y, "sqeuclidean")
    return np.array([np.flatnonzero(r == r.min())[0] for r in D])


@pytest.mark.parametrize("method", ["blas", "cluster"])
def test_knn_ties_and_duplicates_go_to_the_lowest_index(method):
    "Duplicated references and exact ties: the float32 screening keeps every tied candidate, the re-check picks the first."
    rng = np.random.default_rng(11)
    base = rng.normal(size=(300, 16))
    Y = np.concatenate([base, base[::3], base[5:9], base[5:9]])[rng.permutation(404)]   # 104 duplicates
    X = np.concatenate([Y[:60], rng.normal(size=(200, 16))])
    assert np.array_equal(knn(X, Y, method=method, chunk=64), first_nearest(X, Y))
    grid = np.stack(np.meshgrid(*[np.arange(5.0)] * 3), -1).reshape(-1, 3)          # half-way queries: 8 tied corners
    q = grid[rng.choice(len(grid), 40)] + 0.5
    assert np.array_equal(knn(q, grid, method=method), first_nearest(q, grid))
    assert np.array_equal(knn(Y, Y, method=method), first_nearest(Y, Y))            # each point finds its first copy
    Z = np.zeros((3000, 20))                                                        # every reference tied
    assert np.array_equal(knn(rng.normal(size=(30, 20)), Z, method=method), np.zeros(30))


@pytest.mark.parametrize("method", ["blas", "cluster"])
def test_knn_exact_where_float32_cannot_tell(method):
    "References whose distances differ far below float32 resolution (a large common offset): still the exact nearest."
    rng = np.random.default_rng(12)
    d, n = 30, 2000
    c = 1e3 * rng.normal(size=d)
    U = rng.normal(size=(n, d)); U /= np.linalg.norm(U, axis=1, keepdims=True)
    r = 1.0 + 1e-9 * rng.permutation(n)                                             # radii 1 .. 1 + 2e-6
    Y = c + r[:, None] * U
    assert np.array_equal(knn(c[None], Y, method=method), [np.argmin(r)])
    X = c + 1e-3 * rng.normal(size=(50, d))
    assert np.array_equal(knn(X, Y, method=method), first_nearest(X, Y))


@pytest.mark.parametrize("scale", [1e-200, 1e-20, 1e20, 1e200])
def test_knn_any_scale(scale):
    rng = np.random.default_rng(13)
    X, Y = rng.normal(size=(300, 24)), rng.normal(size=(700, 24))
    ref = first_nearest(X, Y)
    for method in ("blas", "cluster"):
        assert np.array_equal(knn(X * scale, Y * scale, method=method), ref), method
    Xm, Ym = X.copy(), Y.copy(); Xm[:20] *= 1e-9; Ym[:30] *= 1e-9                 # mixed magnitudes in one problem
    for method in ("blas", "cluster"):
        assert np.array_equal(knn(Xm, Ym, method=method), first_nearest(Xm, Ym)), method


def test_knn_cluster_equals_blas_on_spectral_data(wolf):
    "The pruned search returns exactly the brute-force neighbours on a real embedding (the ZoomOut final conversion)."
    Bs, Bt, gt = wolf["Bs"], wolf["Bt"], wolf["gt"]
    C = p2p_to_fmap(gt, Bs, Bt)
    X, Y = Bs.vectors, Bt.vectors @ C
    ref = knn(X, Y, method="blas")
    assert np.array_equal(knn(X, Y, method="cluster"), ref)
    assert np.array_equal(knn(X, Y, method="cluster", chunk=7), ref)
    assert np.array_equal(ref, cdist(X, Y, "sqeuclidean").argmin(1))


def test_knn_auto_rule():
    assert _knn_method(10 ** 6, 10 ** 6, 3) == "tree"
    assert _knn_method(2000, 2000, 150) == "blas"                  # ZoomOut's sampled steps
    assert _knn_method(2000, 52565, 150) == "blas"                 # ... onto every target vertex
    assert _knn_method(52565, 52565, 150) == "cluster"             # the final conversion
    assert _knn_method(6000, 52565, 150) == "cluster" and _knn_method(5000, 52565, 150) == "blas"
    assert _knn_method(10000, 10000, 150) == "blas" and _knn_method(20000, 20000, 150) == "cluster"
    assert _knn_method(12000, 52565, 70) == "cluster"              # the orientation check's corners
    assert _knn_method(2000, 52565, 70) == "blas"


def test_knn_bad_inputs():
    X = np.zeros((4, 3))
    with pytest.raises(ShapeError, match="same space"): knn(X, np.zeros((5, 2)))
    with pytest.raises(ShapeError, match="2-D"): knn(np.zeros(3), X)
    with pytest.raises(ShapeError, match="non-empty"): knn(X, np.zeros((0, 3)))
    with pytest.raises(ShapeError, match="numeric"): knn([["a", "b", "c"]], X)
    with pytest.raises(NonFiniteError, match="NaN/inf in 1 rows"): knn(X, np.array([[0, 0, np.nan]]))
    with pytest.raises(OptionError, match="unknown knn method"): knn(X, X, method="annoy")
    with pytest.raises(OptionError, match="chunk"): knn(X, X, chunk=0)


# ---------------------------------------------------------------- conversions
def test_identity_on_a_sphere_without_data():
    "No reference data needed: the self-map of a sphere is a fixed point of every conversion and refinement."
    B = lbo_basis(icosphere(3), 16, cache=False)
    ident = np.arange(B.n)
    assert np.abs(p2p_to_fmap(ident, B, B) - np.eye(16)).max() < 1e-8
    for space in ("target", "source"):
        assert np.array_equal(fmap_to_p2p(np.eye(16), B, B, space=space), ident)
    C, p2p, _ = zoomout(np.eye(6), B, B, 16, samples=None)
    assert np.abs(C - np.eye(16)).max() < 1e-8 and np.array_equal(p2p, ident)
    C, p2p, info = icp_refine(np.eye(16), B, B)
    assert np.abs(C - np.eye(16)).max() < 1e-8 and np.array_equal(p2p, ident) and info["iterations"] == 1


def test_identity_map_and_identity_fmap(wolf):
    Bs, n = wolf["Bs"], wolf["src"].n_vertices
    assert np.abs(p2p_to_fmap(np.arange(n), Bs, Bs) - np.eye(K)).max() < 1e-8
    B30 = Bs.truncate(30)
    same = np.mean(fmap_to_p2p(np.eye(30), B30, B30) == np.arange(n))
    assert same > 0.99                                         # measured: 100 %
    assert np.mean(fmap_to_p2p(np.eye(30), B30, B30, space="source") == np.arange(n)) > 0.99


def test_round_trip_preserves_the_map(wolf):
    Bs, Bt, gt, tgt = wolf["Bs"], wolf["Bt"], wolf["gt"], wolf["tgt"]
    C = p2p_to_fmap(gt, Bs, Bt)
    assert C.shape == (K, K)
    back = fmap_to_p2p(C, Bs, Bt)
    # measured at K = 50: 57.8 % of the vertices map exactly, mean error 0.0084 (the rest land on neighbours)
    assert np.mean(back == gt) > 0.5
    assert err(back, gt, tgt) < 0.012
    # rectangular maps use the first k_s / k_t functions
    C2 = p2p_to_fmap(gt, Bs, Bt, k_s=20, k_t=30)
    assert C2.shape == (30, 20) and np.allclose(C2, C[:30, :20])
    assert fmap_to_p2p(C2, Bs, Bt).shape == gt.shape
    # a p2p given as integral floats (e.g. read from a text file) is accepted
    assert np.array_equal(p2p_to_fmap(gt.astype(float), Bs, Bt), C)


def test_conversions_follow_a_renumbered_target(wolf):
    Bs, Bt, gt = wolf["Bs"], wolf["Bt"], wolf["gt"]
    perm = np.random.default_rng(0).permutation(Bt.n); inv = np.argsort(perm)
    Btp = permuted(Bt, perm)
    C = p2p_to_fmap(gt, Bs, Bt)
    assert np.abs(p2p_to_fmap(inv[gt], Bs, Btp) - C).max() < 1e-12          # same map, same C
    for space in ("target", "source"):
        assert np.array_equal(perm[fmap_to_p2p(C, Bs, Btp, space=space)], fmap_to_p2p(C, Bs, Bt, space=space))


def test_conversion_bad_inputs(wolf):
    Bs, Bt, gt = wolf["Bs"], wolf["Bt"], wolf["gt"]
    n = Bs.n
    with pytest.raises(ShapeError, match=f"source basis has {n} vertices"): p2p_to_fmap(gt[:10], Bs, Bt)
    with pytest.raises(ShapeError, match=rf"target indices in \[1, {n}\]"): p2p_to_fmap(gt + 1, Bs, Bt)
    with pytest.raises(ShapeError, match=r"\[-1, "): p2p_to_fmap(gt - 1, Bs, Bt)
    with pytest.raises(ShapeError, match="integer"): p2p_to_fmap(gt + 0.5, Bs, Bt)
    with pytest.raises(ShapeError, match="integer"): p2p_to_fmap(gt > 5, Bs, Bt)
    with pytest.raises(ShapeError, match="k_t = 0"): p2p_to_fmap(gt, Bs, Bt, k_t=0)
    with pytest.raises(ShapeError, match=f"basis has {K} functions"): p2p_to_fmap(gt, Bs, Bt, k_s=K + 1)
    with pytest.raises(ShapeError, match=r"\(k_t, k_s\)"): fmap_to_p2p(np.eye(K + 1, 10), Bs, Bt)
    with pytest.raises(ShapeError, match="2-D"): fmap_to_p2p(np.ones(5), Bs, Bt)
    with pytest.raises(NonFiniteError): fmap_to_p2p(np.full((5, 5), np.nan), Bs, Bt)
    with pytest.raises(ShapeError, match="must be a fmhamil Basis"): p2p_to_fmap(gt, Bs.vectors, Bt)
    with pytest.raises(OptionError, match="unknown space"): fmap_to_p2p(np.eye(5), Bs, Bt, space="both")
    assert issubclass(ShapeError, FmhamilError) and issubclass(OptionError, FmhamilError)


# ---------------------------------------------------------------- ICP
def test_icp_keeps_a_good_map_and_repairs_a_noisy_one(wolf):
    Bs, Bt, gt, tgt = wolf["Bs"].truncate(30), wolf["Bt"].truncate(30), wolf["gt"], wolf["tgt"]
    C = p2p_to_fmap(gt, Bs, Bt)
    e0 = err(fmap_to_p2p(C, Bs, Bt), gt, tgt)
    C1, p1, info = icp_refine(C, Bs, Bt)
    assert np.allclose(C1.T @ C1, np.eye(30), atol=1e-10)                      # orthogonal
    assert np.array_equal(p1, fmap_to_p2p(C1, Bs, Bt))                         # the map of the returned C
    # measured: 0.0113 -> 0.0166 (the pair is not exactly isometric, so the orthogonal C is slightly off;
    # the ground truth's own C, converted in the source space, is better than any orthogonal one)
    assert err(p1, gt, tgt) < 1.6 * e0
    assert info["iterations"] <= 10 and len(info["changed"]) == info["iterations"]
    noisy = C + 0.3 * np.linalg.norm(C) / 30 * np.random.default_rng(1).normal(size=C.shape)
    en = err(fmap_to_p2p(noisy, Bs, Bt), gt, tgt)
    _, p2, info = icp_refine(noisy, Bs, Bt, n_iter=20)
    assert err(p2, gt, tgt) < 0.9 * en                                         # measured: 0.0199 -> 0.0166
    assert info["converged"] and info["changed"][-1] <= 1e-3
    _, p3, info = icp_refine(noisy, Bs, Bt, n_iter=20, samples=1500)
    assert info["n_source_samples"] == info["n_target_samples"] == 1500 and p3.shape == gt.shape
    assert err(p3, gt, tgt) < 1.15 * err(p2, gt, tgt)                          # measured: 0.0173 against 0.0166


def test_icp_follows_a_renumbered_target(wolf):
    Bs, Bt, gt = wolf["Bs"].truncate(20), wolf["Bt"].truncate(20), wolf["gt"]
    perm = np.random.default_rng(4).permutation(Bt.n)
    C = p2p_to_fmap(gt, Bs, Bt)
    Ca, pa, _ = icp_refine(C, Bs, Bt, n_iter=5)
    Cb, pb, _ = icp_refine(C, Bs, permuted(Bt, perm), n_iter=5)
    assert np.abs(Ca - Cb).max() < 1e-9 and np.array_equal(perm[pb], pa)


def test_icp_bad_inputs(wolf):
    Bs, Bt = wolf["Bs"], wolf["Bt"]
    with pytest.raises(OptionError, match="n_iter"): icp_refine(np.eye(10), Bs, Bt, n_iter=-1)
    with pytest.raises(OptionError, match="tol"): icp_refine(np.eye(10), Bs, Bt, tol=2)
    with pytest.raises(ShapeError, match=r"\(k_t, k_s\)"): icp_refine(np.eye(K + 5), Bs, Bt)


# ---------------------------------------------------------------- ZoomOut
@pytest.fixture(scope="module")
def zoom(wolf):
    "Exact and sampled ZoomOut 20 -> K on the wolf from the ground truth's C."
    Bs, Bt, gt = wolf["Bs"], wolf["Bt"], wolf["gt"]
    C20 = p2p_to_fmap(gt, Bs, Bt, 20, 20)
    return dict(C20=C20, exact=zoomout(C20, Bs, Bt, K, samples=None), sampled=zoomout(C20, Bs, Bt, K))   # default: 3000 samples


def test_zoomout_from_ground_truth_stays_accurate(wolf, zoom):
    Bs, Bt, gt, tgt = wolf["Bs"], wolf["Bt"], wolf["gt"], wolf["tgt"]
    C, p2p, info = zoom["exact"]
    e20 = err(fmap_to_p2p(zoom["C20"], Bs, Bt, space="source"), gt, tgt)
    eK = err(fmap_to_p2p(p2p_to_fmap(gt, Bs, Bt), Bs, Bt, space="source"), gt, tgt)
    # measured: ground truth at k = 20 0.0180, at k = 50 0.0080; ZoomOut 20 -> 50 0.0084
    assert err(p2p, gt, tgt) < 0.6 * e20 and err(p2p, gt, tgt) < 1.2 * eK
    assert C.shape == (K, K) and np.array_equal(p2p, fmap_to_p2p(C, Bs, Bt, space="source"))
    assert info["iterations"] == K - 20 and info["sizes"] == list(range(21, K + 1))
    assert info["n_source_samples"] == Bs.n and info["n_target_samples"] == Bt.n
    assert {"time_iterations", "time_final", "time_total", "changed", "space"} <= set(info)


def test_sampled_zoomout_agrees_with_exact(wolf, zoom):
    gt, tgt = wolf["gt"], wolf["tgt"]
    _, pe, _ = zoom["exact"]
    _, ps, info = zoom["sampled"]
    assert info["n_source_samples"] == info["n_target_samples"] == 3000
    # measured (3000 samples of 4344, seeds 0, 1, 2): 83 / 86 / 85 % identical images, mean distance
    # 0.0020 / 0.0014 / 0.0017 · sqrt(area); error vs ground truth 0.0093 / 0.0087 / 0.0088 against 0.0084 exact
    assert np.mean(ps == pe) > 0.75
    assert err(ps, pe, tgt) < 0.004
    assert err(ps, gt, tgt) < 1.2 * err(pe, gt, tgt)


def test_zoomout_in_a_hamiltonian_basis(wolf):
    "Nothing in ZoomOut is specific to the LBO basis: from the ground truth at k = 20 it improves the map."
    src, tgt, gt = wolf["src"], wolf["tgt"], wolf["gt"]
    Hs, Ht = (hamiltonian_basis(m, 40, mu=500, smooth=1e-3, normalize="minmax", cache=False) for m in (src, tgt))
    C20 = p2p_to_fmap(gt, Hs, Ht, 20, 20)
    e20 = err(fmap_to_p2p(C20, Hs, Ht, space="source"), gt, tgt)
    _, pe, _ = zoomout(C20, Hs, Ht, 40, samples=None)
    _, ps, _ = zoomout(C20, Hs, Ht, 40)
    # measured: 0.0195 at k = 20 (ground truth 0.0116 at k = 40); ZoomOut exact 0.0141, sampled 0.0144
    assert err(pe, gt, tgt) < 0.85 * e20
    assert err(ps, gt, tgt) < 1.15 * err(pe, gt, tgt)


def test_zoomout_lstsq_on_all_vertices_is_exact(wolf, zoom):
    "Samples that are all vertices go through the least-squares fit, whose Gram matrix is then I: same result."
    Bs, Bt = wolf["Bs"], wolf["Bt"]
    n = np.arange(Bs.n)
    # a few steps only: over many steps ZoomOut amplifies round-off through near-tied neighbours
    C, p2p, _ = zoomout(zoom["C20"], Bs, Bt, 23, samples=(n, None))   # None: every target vertex
    Ce, pe, _ = zoomout(zoom["C20"], Bs, Bt, 23, samples=None)
    assert np.abs(C - Ce).max() < 1e-8 and np.mean(p2p == pe) > 0.999


def test_zoomout_from_p2p_and_rectangular(wolf, zoom):
    Bs, Bt, gt = wolf["Bs"], wolf["Bt"], wolf["gt"]
    Ca, pa, _ = zoomout(gt, Bs, Bt, 24, k_init=20, samples=None)
    Cb, pb, _ = zoomout(zoom["C20"], Bs, Bt, 24, samples=None)
    assert np.allclose(Ca, Cb) and np.array_equal(pa, pb)
    C, _, info = zoomout(p2p_to_fmap(gt, Bs, Bt, 20, 24), Bs, Bt, 30, step=4, samples=None)
    assert C.shape == (30, 30) and info["sizes"] == [(28, 24), (30, 28), 30]


def test_zoomout_follows_a_renumbered_target(wolf, zoom):
    Bs, Bt = wolf["Bs"], wolf["Bt"]
    perm = np.random.default_rng(5).permutation(Bt.n); inv = np.argsort(perm)
    Btp = permuted(Bt, perm)
    Ca, pa, _ = zoomout(zoom["C20"], Bs, Bt, 26, samples=None)
    Cb, pb, _ = zoomout(zoom["C20"], Bs, Btp, 26, samples=None)
    assert np.abs(Ca - Cb).max() < 1e-9 and np.array_equal(perm[pb], pa)
    # sampled: the same physical target samples, renumbered
    rng = np.random.default_rng(6)
    si, ti = rng.choice(Bs.n, 800, replace=False), rng.choice(Bt.n, 800, replace=False)
    Ca, pa, _ = zoomout(zoom["C20"], Bs, Bt, 26, samples=(si, ti))
    Cb, pb, _ = zoomout(zoom["C20"], Bs, Btp, 26, samples=(si, inv[ti]))
    assert np.abs(Ca - Cb).max() < 1e-9 and np.array_equal(perm[pb], pa)


def test_zoomout_bad_inputs(wolf, zoom):
    Bs, Bt, gt, C20 = wolf["Bs"], wolf["Bt"], wolf["gt"], zoom["C20"]
    with pytest.raises(ShapeError, match="k_final = 60"): zoomout(C20, Bs, Bt, 60)
    with pytest.raises(ShapeError, match="larger than k_final"): zoomout(C20, Bs, Bt, 10)
    with pytest.raises(OptionError, match="needs k_init"): zoomout(gt, Bs, Bt, 30)
    with pytest.raises(ShapeError, match="k_init = 40"): zoomout(gt, Bs, Bt, 30, k_init=40)
    with pytest.raises(OptionError, match="step"): zoomout(C20, Bs, Bt, 30, step=0)
    with pytest.raises(OptionError, match="at least 60"): zoomout(C20, Bs, Bt, 30, samples=50)
    with pytest.raises(OptionError, match="positive"): zoomout(C20, Bs, Bt, 30, samples=0)
    with pytest.raises(ShapeError, match="samples hold indices"): zoomout(C20, Bs, Bt, 30, samples=(gt, gt + 1))
    with pytest.raises(OptionError, match="unknown space"): zoomout(C20, Bs, Bt, 30, space="middle")
    with pytest.raises(ShapeError, match="source basis has"): zoomout(gt[:-1], Bs, Bt, 30, k_init=20)


def test_partial_conversion(wolf, zoom):
    "`vertices` converts only those source vertices: the same images as the full map, and the same C."
    Bs, Bt, gt = wolf["Bs"], wolf["Bt"], wolf["gt"]
    C = p2p_to_fmap(gt, Bs, Bt)
    v = np.random.default_rng(14).choice(Bs.n, 700)                # any order, repeats allowed
    assert np.array_equal(fmap_to_p2p(C, Bs, Bt, vertices=v), fmap_to_p2p(C, Bs, Bt)[v])
    assert fmap_to_p2p(C, Bs, Bt, vertices=np.zeros(0, int)).shape == (0,)
    Ca, pa, _ = zoomout(zoom["C20"], Bs, Bt, 30, samples=1000)
    Cb, pb, info = zoomout(zoom["C20"], Bs, Bt, 30, samples=1000, vertices=v)
    assert np.array_equal(Ca, Cb) and np.array_equal(pb, pa[v]) and info["n_source_samples"] == 1000
    with pytest.raises(ShapeError, match="vertices hold indices"): fmap_to_p2p(C, Bs, Bt, vertices=[0, Bs.n])
    with pytest.raises(ShapeError, match="1-D integer"): zoomout(zoom["C20"], Bs, Bt, 30, vertices=np.ones(3) / 2)


def test_sampled_fit_factored_once_equals_a_solve_per_size(wolf):
    "The least-squares fit from the one Cholesky factor equals a fresh factorisation of each leading block."
    Bs, Bt = wolf["Bs"], wolf["Bt"]
    S = _Sampled(Bs, Bt, (np.arange(0, Bs.n, 3), np.arange(0, Bt.n, 2)), 0, K)
    X, w = Bs.vectors[S.src], Bs.mass[S.src]
    G = X.T @ (w[:, None] * X)
    T = np.random.default_rng(15).integers(0, S.n_target, S.n_source)
    for k_s, k_t in ((20, 20), (33, 41), (K, K)):
        M = S.Y[T, :k_t].T @ (w[:, None] * X[:, :k_s])
        ref = sla.cho_solve(sla.cho_factor(G[:k_s, :k_s]), M.T).T
        assert np.abs(S.to_fmap(T, k_s, k_t) - ref).max() < 1e-10 * np.abs(ref).max()
    full = _Sampled(Bs, Bt, None, 0, K)                            # every source vertex: the plain inner products
    Tf = np.random.default_rng(16).integers(0, Bt.n, Bs.n)
    assert np.allclose(full.to_fmap(Tf, 30, 20), p2p_to_fmap(Tf, Bs, Bt, 30, 20), atol=1e-13)


# ---------------------------------------------------------------- walks along the target's edges
def test_local_nn_is_a_local_minimum():
    "No graph neighbour of the result is nearer to its query, and the result is never farther than the start."
    m = icosphere(3); rng = np.random.default_rng(0)
    Y = np.c_[m.vertices, 0.4 * rng.normal(size=(m.n_vertices, 5))]     # bumpy: the walk has local minima to find
    X = rng.normal(size=(600, 8)); start = rng.integers(0, m.n_vertices, 600)
    g = local_nn(X, Y, start, m)
    D = cdist(X, Y, "sqeuclidean"); A = adjacency_matrix(m)[g].tocsr()
    own = np.repeat(np.arange(g.size), np.diff(A.indptr))
    tol = 1e-5 * D.max()                                               # the walk compares float32 values
    assert (D[own, A.indices] >= D[own, g[own]] - tol).all()
    assert (D[np.arange(g.size), g] <= D[np.arange(g.size), start] + tol).all()
    assert np.mean(g == knn(X, Y)) < 0.9                                # not every walk reaches the global minimum here ...
    assert not np.array_equal(g, start)


def test_local_nn_on_a_sphere_is_exact():
    "... but where the distance has one minimum along the graph (points near a sphere), it does."
    m = icosphere(4); rng = np.random.default_rng(1)
    X = rng.normal(size=(3000, 3)); X *= rng.uniform(0.8, 1.2, (3000, 1)) / np.linalg.norm(X, axis=1)[:, None]
    start = rng.integers(0, m.n_vertices, 3000)
    assert np.array_equal(local_nn(X, m.vertices, start, m), knn(X, m.vertices))
    assert np.array_equal(local_nn(X, m.vertices, start, adjacency_matrix(m)), knn(X, m.vertices))   # a sparse graph works too


def test_graph_of_a_mesh_is_remembered_read_only():
    "A mesh's adjacency is built once for its walks (a pair's ZoomOuts share it), read-only, and per mesh: a mesh with the same vertex count but other faces gets its own."
    from fmhamil.pointmap import _graph_csr
    m = icosphere(2)
    a = _graph_csr(m, m.n_vertices); b = _graph_csr(m, m.n_vertices)
    assert a[0] is b[0] and a[1] is b[1]
    assert not a[0].flags.writeable and not a[1].flags.writeable
    A = adjacency_matrix(m); A.sort_indices()
    assert np.array_equal(a[0], A.indptr) and np.array_equal(a[1], A.indices)
    other = type(m)(m.vertices, m.faces[: m.n_faces // 2])          # same vertices, fewer edges
    c = _graph_csr(other, other.n_vertices)
    assert c[1].size < a[1].size


def test_local_nn_bad_inputs():
    m = icosphere(2); X = np.zeros((4, 3)); start = np.zeros(4, int)
    with pytest.raises(ShapeError, match="vertices"): local_nn(X, m.vertices[:-1], start, m)
    with pytest.raises(ShapeError, match="shape"): local_nn(X, m.vertices, start, adjacency_matrix(icosphere(1)))
    with pytest.raises(ShapeError, match="TriMesh or a scipy sparse"): local_nn(X, m.vertices, start, m.faces)
    with pytest.raises(ShapeError, match="start"): local_nn(X, m.vertices, np.full(4, m.n_vertices), m)
    with pytest.raises(ShapeError, match="columns"): local_nn(np.zeros((4, 2)), m.vertices, start, m)
    with pytest.raises(NonFiniteError): local_nn(np.full((4, 3), np.nan), m.vertices, start, m)


def test_zoomout_walks_reach_every_target(wolf, zoom):
    "Sampled source points walking over every target vertex: closer to the exact algorithm than images restricted to target samples."
    Bs, Bt, gt, tgt = wolf["Bs"], wolf["Bt"], wolf["gt"], wolf["tgt"]
    _, pe, _ = zoom["exact"]
    _, pw, info = zoomout(zoom["C20"], Bs, Bt, K, samples=1000, target_mesh=tgt)
    _, ps, _ = zoomout(zoom["C20"], Bs, Bt, K, samples=1000)
    # measured (seeds 0, 1, 2): walks 0.0094 / 0.0093 / 0.0088, target samples 0.0104 / 0.0139 / 0.0100, exact 0.0084
    assert info["walks"] and info["n_source_samples"] == 1000 and info["n_target_samples"] == _SEED_TARGETS
    assert err(pw, gt, tgt) < 1.25 * err(pe, gt, tgt)
    assert err(pw, gt, tgt) < err(ps, gt, tgt)
    assert len(info["changed"]) == K - 20 - 1 and info["sizes"] == list(range(21, K + 1))


def test_zoomout_walks_follow_a_renumbered_target(wolf, zoom):
    Bs, Bt, tgt = wolf["Bs"], wolf["Bt"], wolf["tgt"]
    perm = np.random.default_rng(5).permutation(Bt.n); inv = np.argsort(perm)
    rng = np.random.default_rng(6)
    si, ti = rng.choice(Bs.n, 800, replace=False), rng.choice(Bt.n, 300, replace=False)
    Ca, pa, _ = zoomout(zoom["C20"], Bs, Bt, 40, samples=(si, ti), target_mesh=tgt)
    Cb, pb, _ = zoomout(zoom["C20"], Bs, permuted(Bt, perm), 40, samples=(si, inv[ti]), target_mesh=permute_vertices(tgt, perm))
    assert np.abs(Ca - Cb).max() < 1e-9 and np.array_equal(perm[pb], pa)


def test_zoomout_walks_need_the_target_mesh(wolf, zoom):
    with pytest.raises(ShapeError, match="target mesh"):
        zoomout(zoom["C20"], wolf["Bs"], wolf["Bt"], 30, samples=1000, target_mesh=icosphere(2))


def test_zoomout_descriptor_term(wolf, zoom):
    """Each step's C pulled toward preserving the descriptors: a lower descriptor residual than plain ZoomOut, the
    wolf's error (one triangulation, near the ground truth's) within a bound; w_descr = 0 is plain ZoomOut; the walked, sampled run follows a
    renumbered target (descriptor rows renumbered with it); bad descriptors and weights are refused."""
    from fmhamil.descriptor import descriptors
    from fmhamil.fmap import FMapProblem
    Bs, Bt, gt, tgt, C20 = wolf["Bs"], wolf["Bt"], wolf["gt"], wolf["tgt"], zoom["C20"]
    F = (descriptors(Bs, n_keep=40), descriptors(Bt, n_keep=40))
    C0, p0, _ = zoom["exact"]
    C1, p1, info = zoomout(C20, Bs, Bt, K, samples=None, descriptors=F)
    P = FMapProblem(None, None, Bs, Bt, *F, k_s=K, k_t=K)
    resid = lambda C: np.linalg.norm(C @ P.A - P.B)
    assert info["w_descr"] == W_DESCR and resid(C1) < resid(C0)
    # measured 0.0099 against 0.0084 here (20 -> 50, exact); from 60 to 150 functions 0.00079 against 0.00082
    assert err(p1, gt, tgt) < 1.3 * err(p0, gt, tgt)
    assert np.array_equal(zoomout(C20, Bs, Bt, K, samples=None, descriptors=F, w_descr=0.0)[0], C0)
    # the closed form of one step is the minimiser: its gradient vanishes
    X = _descriptor_step(C0, P.A, P.B, 0.01)
    l = 0.01 * np.linalg.norm(P.A, 2) ** 2
    assert np.abs((X @ P.A - P.B) @ P.A.T + l * (X - C0)).max() < 1e-8 * np.abs(l * C0).max()
    perm = np.random.default_rng(5).permutation(Bt.n); inv = np.argsort(perm)
    rng = np.random.default_rng(6)
    si, ti = rng.choice(Bs.n, 800, replace=False), rng.choice(Bt.n, 300, replace=False)
    Ca, pa, _ = zoomout(C20, Bs, Bt, 40, samples=(si, ti), target_mesh=tgt, descriptors=F)
    Cb, pb, _ = zoomout(C20, Bs, permuted(Bt, perm), 40, samples=(si, inv[ti]), target_mesh=permute_vertices(tgt, perm),
                        descriptors=(F[0], F[1][perm]))
    # B's sums run in another order, and each step's solve (condition up to 1 / w_descr) magnifies that round-off
    assert np.abs(Ca - Cb).max() < 1e-6 and np.array_equal(perm[pb], pa)
    with pytest.raises(ShapeError, match="F_s"): zoomout(C20, Bs, Bt, K, descriptors=(F[0][:-1], F[1]))
    with pytest.raises(NonFiniteError): zoomout(C20, Bs, Bt, K, descriptors=(F[0], np.full_like(F[1], np.nan)))
    for bad in (-1.0, float("nan"), True, "0.1"):
        with pytest.raises(OptionError, match="w_descr must be a finite number"): zoomout(C20, Bs, Bt, K, descriptors=F, w_descr=bad)
    with pytest.raises(OptionError, match="pair"): zoomout(C20, Bs, Bt, K, descriptors=F[0])
    with pytest.raises(ShapeError, match=f"k_final = {K}"): zoomout(C20, Bs, Bt, K, descriptors=FMapProblem(None, None, Bs, Bt, *F, k_s=30, k_t=30))
    Bo = lbo_basis(icosphere(3), K, cache=False)                     # a problem on other bases is refused
    with pytest.raises(ShapeError, match="build it on the bases"):
        zoomout(C20, Bs, Bt, K, descriptors=FMapProblem(None, None, Bs, Bo, F[0], F[1][:Bo.n], k_s=K, k_t=K))
    # descriptors with nothing to preserve (zero) leave plain ZoomOut, instead of a singular solve
    Z = np.zeros((Bs.n, 3))
    assert np.array_equal(zoomout(C20, Bs, Bt, K, samples=None, descriptors=(Z, Z))[0], C0)
