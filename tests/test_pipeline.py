"""End-to-end matching (fmhamil.match, chapter pipeline): identity, invariance to vertex order, accuracy bounds, I/O, errors, orientation."""
import numpy as np
import pytest

from fmhamil.basis import lbo_basis
from fmhamil.data import inverse_permutation, load_pair, permute_vertices, synthetic_pair
from fmhamil.evaluation import geodesic_error
from fmhamil.errors import FmhamilError, NonFiniteError, OptionError, ShapeError
import fmhamil.pipeline as fm
from fmhamil.fmap import FMapProblem
from fmhamil.pipeline import PRESETS, Correspondence, MatchOptions, match, orientation_score, score_faces
from fmhamil.mesh import icosphere, total_area


def _error(target, p2p, gt):
    "Per-vertex geodesic error normalised by sqrt(target area)."
    return np.asarray(geodesic_error(target, p2p, gt))


# bounds stated in nbs/05b_match.ipynb; measured values are far inside them
SYNTHETIC_MEAN_BOUND = 0.03      # default pipeline, synthetic_pair(2000): measured ~0.001
FAUST_ACC_BOUND = 0.95           # default pipeline, FAUST tr_reg_000 -> 007, fraction within 0.1: measured 0.966


@pytest.fixture(scope="module")
def pair():
    return synthetic_pair(2000)


@pytest.fixture(scope="module")
def default_result(pair):
    return match(pair.source, pair.target, cache=False)


def test_self_map_is_identity(pair):
    S = pair.source
    r = match(S, S, k=20, k_final=30, cache=False)
    assert np.mean(r.p2p == np.arange(S.n_vertices)) >= 0.99
    low = r.C_init[:10, :10]
    assert np.abs(np.abs(low) - np.eye(10)).max() < 0.1      # diagonal ±1 (eigenvector signs are arbitrary)
    assert r.info["chosen"] in r.info["start_scores"]                 # the default starts (fmhamil.starts)
    f = match(S, S, k=20, k_final=30, start="fit", cache=False)
    assert np.mean(f.p2p == np.arange(S.n_vertices)) >= 0.99 and f.info["chosen"] == "preserving"


def test_exact_solver_in_the_pipeline(pair):
    "solver='exact' (the direct solution of the quadratic energy) fits the one-fit pipeline as L-BFGS does; too large a k is refused."
    r = match(pair.source, pair.target, start="fit", solver="exact", cache=False)
    assert r.params["solver"] == "exact" and r.info["solver"]["solver"] == "exact"
    assert _error(pair.target, r.p2p, pair.gt).mean() < SYNTHETIC_MEAN_BOUND
    with pytest.raises(OptionError, match="at most 4096 unknowns"):
        match(pair.source, pair.target, start="fit", solver="exact", k=70, cache=False)


def test_synthetic_accuracy_bound(pair, default_result):
    e = _error(pair.target, default_result.p2p, pair.gt)
    assert e.mean() < SYNTHETIC_MEAN_BOUND
    assert set(default_result.timings) >= {"bases", "descriptors", "fit", "refine", "conversion"}


def test_shuffled_target_gives_permuted_result(pair, default_result):
    perm = np.random.default_rng(7).permutation(pair.target.n_vertices)
    T2 = permute_vertices(pair.target, perm)           # new vertex j is old vertex perm[j]
    gt2 = inverse_permutation(perm)[pair.gt]
    r2 = match(pair.source, T2, cache=False)
    e1 = _error(pair.target, default_result.p2p, pair.gt).mean()
    e2 = _error(T2, r2.p2p, gt2).mean()
    assert e2 < SYNTHETIC_MEAN_BOUND and abs(e1 - e2) < 0.01
    # the same map up to the renumbering, except where sampling noise moves an image to a neighbour
    assert np.mean(perm[r2.p2p] == default_result.p2p) > 0.8


def test_save_load_roundtrip(default_result, tmp_path):
    path = default_result.save(tmp_path / "corr.npz")
    with np.load(path) as z:
        assert "p2p" in z.files and "basis_source" not in z.files and "source_vectors" not in z.files
    back = Correspondence.load(path)
    assert np.array_equal(back.p2p, default_result.p2p) and back.p2p.dtype == np.int64
    assert np.array_equal(back.C, default_result.C) and np.array_equal(back.C_init, default_result.C_init)
    assert back.params["k"] == default_result.params["k"] and back.basis_source is None
    assert back.timings == pytest.approx(default_result.timings)
    full = Correspondence.load(default_result.save(tmp_path / "full", include_bases=True))
    assert np.array_equal(full.basis_target.vectors, default_result.basis_target.vectors)


def test_bad_inputs():
    S = icosphere(2)
    B = lbo_basis(S, 12, cache=False)
    B8 = B.truncate(8)
    with pytest.raises(ShapeError, match="8 functions"):
        match(S, S, k=10, refine="none", basis_source=B, basis_target=B8)
    with pytest.raises(ShapeError, match="rows"):
        match(icosphere(1), S, k=10, refine="none", basis_source=B, basis_target=B)
    F = np.ones((S.n_vertices, 5)); F[3, 2] = np.nan
    with pytest.raises(NonFiniteError, match="NaN"):
        match(S, S, k=10, refine="none", orientation="none", descriptors=(F, np.ones((S.n_vertices, 5))))
    with pytest.raises(ShapeError, match="20 are needed"):
        match(S, S, k=20, refine="none", basis_source=B, basis_target=B)
    with pytest.raises(ShapeError, match="vertices"):
        match(S, S, k=5000, refine="icp", cache=False)
    for kw, msg in ((dict(basis="fourier"), "unknown basis"), (dict(refine="magic"), "unknown refine"),
                    (dict(orientation="maybe"), "unknown orientation"), (dict(solver="adam"), "unknown solver"),
                    (dict(descriptors="sift"), "unknown descriptors"), (dict(k=0), "positive integer"),
                    (dict(k=60, k_final=50), "ZoomOut only grows"), (dict(w_orient=0.0), "w_orient > 0"),
                    (dict(k_start=0), "positive integer"), (dict(step=0), "positive integer")):
        with pytest.raises(OptionError, match=msg):
            match(S, S, **kw)
    with pytest.raises(OptionError, match="protocol"):
        match(S, S, "fastest")
    with pytest.raises(FmhamilError):
        match(S.vertices, S)


def test_orientation_score_on_mirror():
    S = icosphere(3)
    from fmhamil.pointmap import knn
    mirror = knn(S.vertices * [-1, 1, 1], S.vertices)
    assert orientation_score(S, S, np.arange(S.n_vertices)) > 0.999 and orientation_score(S, S, mirror) < -0.99
    few = score_faces(S, 150)                                      # a fixed sample of the 1 280 faces
    assert few.shape == (150,) and np.array_equal(few, score_faces(S, 150)) and np.all(np.diff(few) > 0)
    assert np.array_equal(score_faces(S, 10 ** 6), np.arange(S.n_faces))
    assert orientation_score(S, S, np.arange(S.n_vertices), faces=few) > 0.999
    assert orientation_score(S, S, mirror, faces=few) < -0.99
    assert orientation_score(S, S, np.arange(S.n_vertices), faces=np.arange(S.n_faces)) == orientation_score(S, S, np.arange(S.n_vertices))
    with pytest.raises(ShapeError, match="face indices"): orientation_score(S, S, mirror, faces=[S.n_faces])
    with pytest.raises(ShapeError, match="face indices"): orientation_score(S, S, mirror, faces=[])


def test_sampled_orientation_score_agrees_with_the_full_one(pair, default_result):
    "On a real map and its mirror candidate, scores on a few hundred faces have the full score's sign and are close to it."
    S, T = pair.source, pair.target
    p = default_result.p2p
    full = orientation_score(S, T, p)
    M = T.copy(vertices=T.vertices * [-1, 1, 1], faces=T.faces[:, ::-1])    # the target's mirror image, outward
    mirrored = orientation_score(S, M, p)                                       # the same map now reverses orientation
    assert full > 0.5 and mirrored < -0.5
    for seed in range(5):
        faces = score_faces(S, 600, seed=seed)
        for target, ref in ((T, full), (M, mirrored)):
            part = orientation_score(S, target, p, faces=faces)
            assert np.sign(part) == np.sign(ref) and abs(part - ref) < 0.2


@pytest.fixture(scope="module")
def fit_result(pair):
    return match(pair.source, pair.target, start="fit", cache=False)


def test_selection_on_a_face_sample_and_its_fallback(pair, fit_result, monkeypatch):
    "start='fit': scoring a sample of the faces (and falling back to every face when the sample is not decisive) keeps the choice."
    default_result = fit_result
    info = default_result.info
    assert info["orientation_faces"] == pair.source.n_faces       # a small mesh: every face (_SELECT_FACES = 4000)
    monkeypatch.setattr(fm, "_SELECT_FACES", 800)
    r = match(pair.source, pair.target, start="fit", cache=False)
    assert r.info["orientation_faces"] == 800 and r.info["chosen"] == info["chosen"]
    assert np.array_equal(r.p2p, default_result.p2p)
    assert np.sign(r.info["orientation_scores"]).tolist() == np.sign(info["orientation_scores"]).tolist()
    monkeypatch.setattr(fm, "_SELECT_GAP", 10.0)                   # never decisive: recomputed on every face
    r = match(pair.source, pair.target, start="fit", cache=False)
    assert r.info["orientation_faces"] == pair.source.n_faces
    assert np.allclose(r.info["orientation_scores"], info["orientation_scores"], atol=1e-12)
    assert np.array_equal(r.p2p, default_result.p2p)


@pytest.mark.slow
def test_orientation_handling_beats_none_on_faust(data_dir):
    """FAUST humans are left/right symmetric: one fit without orientation handling flips sides (measured 67 %); the
    default (many starts, orientation term) and one fit with the mirror candidate do not."""
    p = load_pair("faust", data_dir)
    acc = lambda r: np.mean(_error(p.target, r.p2p, p.gt) < 0.1)
    a_on = min(acc(match(p.source, p.target, cache=False)), acc(match(p.source, p.target, start="fit", cache=False)))
    a_off = acc(match(p.source, p.target, start="fit", orientation="none", cache=False))
    assert a_on >= FAUST_ACC_BOUND and a_on > a_off + 0.1


def test_side_by_side_equals_serial(pair, monkeypatch):
    # the source and target halves run in two threads (fmhamil.parallel.both): the same map as one after the other
    from threadpoolctl import threadpool_limits
    with threadpool_limits(limits=1, user_api="blas"):     # a BLAS result may depend on its thread count
        monkeypatch.setenv("FMHAMIL_THREADS", "1")
        serial = match(pair.source, pair.target, cache=False)
        monkeypatch.setenv("FMHAMIL_THREADS", "2")
        side = match(pair.source, pair.target, cache=False)
    assert np.array_equal(serial.p2p, side.p2p) and np.array_equal(serial.C, side.C)
    assert np.array_equal(serial.basis_target.vectors, side.basis_target.vectors)


def test_side_by_side_starts_and_candidates_equal_serial(data_dir, monkeypatch):
    # a FAUST_r pair whose default grows several basins and refines two candidates: the starts' ZoomOuts and the
    # candidates run two at a time (fmhamil.parallel.each); the same map, scores and choice as one after the other
    from threadpoolctl import threadpool_limits
    from fmhamil.mesh import load_mesh
    S, T = (load_mesh(data_dir / "faust_r" / f"tr_reg_0{i}.off") for i in (41, 67))
    with threadpool_limits(limits=1, user_api="blas"):
        monkeypatch.setenv("FMHAMIL_THREADS", "1")
        serial = match(S, T, cache=False)
        monkeypatch.setenv("FMHAMIL_THREADS", "2")
        side = match(S, T, cache=False)
    assert len(serial.info["final_scores"]) >= 2
    assert np.array_equal(serial.p2p, side.p2p) and np.array_equal(serial.C, side.C)
    assert serial.info["start_scores"] == side.info["start_scores"] and serial.info["final_scores"] == side.info["final_scores"]


def test_candidates_are_compared_before_the_descriptor_term(data_dir):
    """A FAUST_r pair with two refined candidates: they are compared after plain ZoomOut (w_descr_zoomout=0 gives the
    same scores and choice), then the winner alone is refined again with the descriptor term, which preserves the
    descriptors better than the plain map and stays as accurate (within 5 %)."""
    from fmhamil.datasets import PairSpec
    from fmhamil.descriptor import descriptors
    from fmhamil.mesh import load_mesh
    files = [data_dir / "faust_r" / f"tr_reg_0{i}.off" for i in (41, 67)]
    S, T = (load_mesh(f) for f in files)
    r = match(S, T, cache=False)
    plain = match(S, T, w_descr_zoomout=0, basis_source=r.basis_source, basis_target=r.basis_target, cache=False)
    assert r.info["polished"] and not plain.info["polished"] and len(r.info["final_scores"]) >= 2
    assert r.info["final_scores"] == plain.info["final_scores"] and r.info["chosen"] == plain.info["chosen"]
    assert np.array_equal(r.C_init, plain.C_init)
    o = PRESETS["default"]
    F_s, F_t = (descriptors(B, o.descriptors, o.n_descr, n_keep=o.n_keep) for B in (r.basis_source, r.basis_target))
    P = FMapProblem(None, None, r.basis_source, r.basis_target, F_s, F_t, k_s=o.k_final, k_t=o.k_final)
    resid = lambda C: np.linalg.norm(C @ P.A - P.B)
    assert resid(r.C) < resid(plain.C)
    G = PairSpec(*map(str, files)).ground_truth(S, T)             # the .vts rows beside the meshes
    err = lambda c: _error(T, c.p2p, G).mean()
    assert err(r) < 1.05 * err(plain)          # measured 0.0231 against 0.0228: one of the pairs where it costs a little


def test_zoomout_starts_from_the_leading_block(pair, fit_result):
    "start='fit': k_start picks the leading block of the fitted map that ZoomOut grows; any k_start >= k means the whole map."
    from fmhamil.descriptor import descriptors
    from fmhamil.pointmap import zoomout
    default_result = fit_result
    p = PRESETS["default"].replace(start="fit")
    Bs, Bt, C0 = default_result.basis_source, default_result.basis_target, default_result.C_init
    assert C0.shape == (p.k, p.k) and p.k_start < p.k
    ks = p.k_start
    F = [descriptors(B, p.descriptors, p.n_descr, n_keep=p.n_keep) for B in (Bs, Bt)]    # the fit's, preserved by ZoomOut too
    C, T, _ = zoomout(C0[:ks, :ks], Bs, Bt, p.k_final, step=p.step, samples=p.samples, target_mesh=pair.target,
                      descriptors=F, w_descr=p.w_descr_zoomout)
    assert np.array_equal(T, default_result.p2p) and np.allclose(C, default_result.C)
    whole = [match(pair.source, pair.target, start="fit", k_start=v, basis_source=Bs, basis_target=Bt).p2p for v in (p.k, 999)]
    assert np.array_equal(*whole)


# ---- the Hamiltonian study (issue 18): beta / share options, hybrid maps, the adaptive potential

def test_beta_and_share_options():
    o = MatchOptions(basis="hybrid", beta=2.0, share=0.25)
    assert o.basis_settings["beta"] == 2.0 and o.basis_settings["share"] == 0.25 and o.basis_settings["mu"] is None
    assert MatchOptions(basis="hamiltonian", mu=300.0).basis_settings == dict(mu=300.0, beta=None, potential="gaussian", normalize="minmax")
    with pytest.raises(OptionError, match="not both"): MatchOptions(basis="hamiltonian", mu=1.0, beta=1.0)
    with pytest.raises(OptionError, match="share"): MatchOptions(basis="hybrid", share=1.5)
    with pytest.raises(OptionError, match="finite"): MatchOptions(beta=float("inf"))
    with pytest.raises(OptionError, match="has none"): MatchOptions(basis="lbo", potential="adaptive")


def test_hybrid_match_is_accurate(pair):
    r = match(pair.source, pair.target, basis="hybrid", cache=False)
    assert r.basis_source.kind == "hybrid" and r.params["share"] == pytest.approx(0.2)
    assert _error(pair.target, r.p2p, pair.gt).mean() < SYNTHETIC_MEAN_BOUND


def test_adaptive_potential_deterministic_and_follows_the_vertices(pair):
    "potential='adaptive': two runs give the same map and potentials; the potentials of a renumbered target are the renumbered ones."
    a = match(pair.source, pair.target, basis="hamiltonian", beta=0.5, potential="adaptive", cache=False)
    b = match(pair.source, pair.target, basis="hamiltonian", beta=0.5, potential="adaptive", cache=False)
    assert np.array_equal(a.p2p, b.p2p) and np.array_equal(a.basis_target.potential, b.basis_target.potential)
    assert a.info["adaptive"][0]["basis"] == "lbo" and a.params["potential"] == "adaptive" and "adapt" in a.timings
    assert _error(pair.target, a.p2p, pair.gt).mean() < SYNTHETIC_MEAN_BOUND
    perm = np.random.default_rng(11).permutation(pair.target.n_vertices)
    T2 = permute_vertices(pair.target, perm)                     # new vertex j is old vertex perm[j]
    c = match(pair.source, T2, basis="hamiltonian", beta=0.5, potential="adaptive", cache=False)
    # the prepared target is T2 itself (a clean mesh); its potential is the old one renumbered, up to sampling noise
    v1, v2 = a.basis_target.potential[perm], c.basis_target.potential
    assert np.abs(v1 - v2).mean() < 0.02 and v1.max() <= 1 and v1.min() >= 0
    # given the maps, the potentials follow a renumbering exactly
    back = match(pair.target, pair.source, cache=False).p2p
    Vs, Vt = fm.adaptive_potentials(pair.source, pair.target, a.p2p, back)
    Vs2, Vt2 = fm.adaptive_potentials(pair.source, T2, inverse_permutation(perm)[a.p2p], back[perm])
    assert np.allclose(Vs2, Vs, atol=1e-10) and np.allclose(Vt2, Vt[perm], atol=1e-10)
    assert _error(T2, c.p2p, inverse_permutation(perm)[pair.gt]).mean() < SYNTHETIC_MEAN_BOUND


def test_match_best_never_picks_a_failed_candidate(pair):
    "A candidate that raises is reported and skipped; a candidate whose basis is noise (a map that failed) scores below the real one."
    import fmhamil
    from fmhamil.basis import Basis

    def noise_basis(mesh, k, cache=None, **_):
        L = lbo_basis(mesh, k, cache=False)
        X = np.random.default_rng(0).standard_normal((mesh.n_vertices, k))
        X = X @ np.linalg.inv(np.linalg.cholesky(X.T @ (L.mass[:, None] * X))).T    # A-orthonormal, meaningless functions
        return Basis(X, L.values, L.mass, "noise", mesh_key=mesh.key)
    fmhamil.register_basis(fmhamil.BasisKind("noise", "Noise", noise_basis))
    try:
        r = fm.match_best(pair.source, pair.target, [{"basis": "noise"}, {"k_final": 10 ** 5}, {"basis": "lbo"}], cache=False)
        assert r.params["choice"] == {"basis": "lbo"}
        rep = r.info["choice"]
        assert [c["candidate"] for c in rep if "failed" in c] == [{"k_final": 10 ** 5}]
        scores = {c["candidate"]["basis"]: c["score"] for c in rep if "score" in c}
        assert scores["lbo"] > scores["noise"] + 0.1
        assert _error(pair.target, r.p2p, pair.gt).mean() < SYNTHETIC_MEAN_BOUND
        with pytest.raises(ShapeError): fm.match_best(pair.source, pair.target, [{"k_final": 10 ** 5}], cache=False)
        with pytest.raises(OptionError, match="candidates"): fm.match_best(pair.source, pair.target, [], cache=False)
    finally:
        fmhamil.BASES.pop("noise")


def test_pair_score_weighs_the_geodesic_distortion(pair):
    "pair_score is coverage − residual in the LBO bases minus DISTORTION_WEIGHT × the distortion: a map that tears a part loses to the exact one by at least that term's difference."
    from fmhamil.pointmap import knn, p2p_to_fmap
    from fmhamil.starts import DISTORTION_WEIGHT, geodesic_distortion, start_score
    L = tuple(lbo_basis(m, 60, cache=False) for m in (pair.source, pair.target))
    V = pair.target.vertices
    folded = np.where(V[:, 1] > 0, np.arange(len(V)), knn(V * [1, -1, 1], V))[pair.gt]     # the left side onto the right
    ps = lambda T: fm.pair_score(pair.source, pair.target, T, bases=L)
    d_gt, d_fold = (geodesic_distortion(pair.source, pair.target, T) for T in (pair.gt, folded))
    assert ps(pair.gt) == pytest.approx(start_score(p2p_to_fmap(pair.gt, *L), *L, pair.gt) - DISTORTION_WEIGHT * d_gt)
    assert d_fold > 2 * d_gt and ps(pair.gt) > ps(folded)


def test_match_best_side_by_side_gives_the_single_calls_maps(pair):
    "The two candidates run in two threads; each map is the one match() gives alone, and the chosen one is the best scored."
    r = fm.match_best(pair.source, pair.target, [{"basis": "lbo"}, {"basis": "hamiltonian", "mu": 500.0}], cache=False)
    alone = {b: match(pair.source, pair.target, basis=b, cache=False, **({"mu": 500.0} if b == "hamiltonian" else {})).p2p
             for b in ("lbo", "hamiltonian")}
    scores = {c["candidate"]["basis"]: c["score"] for c in r.info["choice"]}
    for b, T in alone.items():
        assert scores[b] == pytest.approx(fm.pair_score(pair.source, pair.target, T, cache=False), abs=1e-9)
    assert np.array_equal(r.p2p, alone[max(scores, key=scores.get)])
