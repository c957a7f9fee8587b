"""The starts of the default pipeline (fmhamil.starts, chapter starts): sign starts, regularised ZoomOut, coverage, multistart."""
import numpy as np
import pytest

import fmhamil
from fmhamil.basis import lbo_basis
from fmhamil.data import synthetic_pair
from fmhamil.descriptor import descriptors
from fmhamil.errors import OptionError, ShapeError
from fmhamil.fmap import EXACT_MAX, FMapProblem, fmap_energy, solve_lbfgs
from fmhamil.pointmap import fmap_to_p2p, knn, p2p_to_fmap
from fmhamil.mesh import TriMesh, boundary_edges, icosphere
from fmhamil.starts import (CURVATURE_WEIGHT, DISTORTION_WEIGHT, FINAL_DISTORTION_WEIGHT, coverage, curvature_residual, distinct_maps,
                            farthest_samples, final_score, fine_curvature, geodesic_distortion, grow_starts, map_score, multistart,
                            descriptor_starts, regularized_zoomout, score_subset, sign_starts, spectral_residual,
                            start_score)


@pytest.fixture(scope="module")
def pair():
    return synthetic_pair(1500)


@pytest.fixture(scope="module")
def bases(pair):
    return lbo_basis(pair.source, 70, cache=False), lbo_basis(pair.target, 70, cache=False)


def _problem(S, T, Bs, Bt, k=40):
    F = lambda B: descriptors(B, "hks+wks", 50, n_keep=20)
    return FMapProblem(S, T, Bs, Bt, F(Bs), F(Bt), k_s=k, k_t=k)


@pytest.fixture(scope="module")
def self_problem(pair, bases):
    return _problem(pair.source, pair.source, bases[0], bases[0])


def test_sign_starts_are_the_lowest_sign_patterns(self_problem):
    D = sign_starts(self_problem, m=5, top=16)          # every pattern of 5 functions (first sign fixed)
    assert len(D) == 16 and all(np.array_equal(np.abs(d), np.eye(5)) and d[0, 0] == 1 for d in D)
    assert len({tuple(np.diag(d)) for d in D}) == 16
    E = [fmap_energy(d, self_problem.truncate(5, 5), 0.1, 0.1, 1.0) for d in D]
    assert E == sorted(E)
    assert np.array_equal(D[0], np.eye(5)) and E[0] < 1e-12   # a shape to itself: the identity, at zero energy
    with pytest.raises(OptionError, match="at most 16"):
        sign_starts(self_problem, m=20)


def test_descriptor_starts_are_the_exact_minimisers(pair, bases, monkeypatch):
    "Small fits are solved exactly: no L-BFGS run reaches a lower energy, and the two agree to its tolerance; a size beyond EXACT_MAX unknowns falls back to L-BFGS."
    Bs, Bt = bases
    prob = _problem(pair.source, pair.target, Bs, Bt)
    w = (0.1, 0.1, 0.1)
    for k, C in zip((10, 15), descriptor_starts(prob, (10, 15), *w)):
        Q = prob.truncate(k, k)
        L, _ = solve_lbfgs(Q, *w, maxiter=5000)
        assert C.shape == (k, k)
        assert fmap_energy(C, Q, *w) <= fmap_energy(L, Q, *w) * (1 + 1e-12)
        assert np.linalg.norm(C - L) < 1e-3 * np.linalg.norm(C)
    assert 15 * 15 <= EXACT_MAX
    import fmhamil.starts as st
    monkeypatch.setattr(st, "EXACT_MAX", 99)                     # 10² unknowns above it: the L-BFGS fit
    (C,) = st.descriptor_starts(prob, (10,), *w)
    assert np.array_equal(C, solve_lbfgs(prob.truncate(10, 10), *w, maxiter=5000)[0])


def test_regularized_zoomout_keeps_the_exact_map(self_problem, bases):
    "The identity of a shape to itself is a fixed point: zero energy and its own ZoomOut map."
    B = bases[0]
    C = regularized_zoomout(np.eye(6), self_problem, B, B, k_final=30, step=4)
    assert C.shape == (30, 30) and np.abs(C - np.eye(30)).max() < 1e-6
    with pytest.raises(ShapeError, match="square"):
        regularized_zoomout(np.eye(6)[:4], self_problem, B, B)
    with pytest.raises(OptionError, match="lam"):
        regularized_zoomout(np.eye(6), self_problem, B, B, lam=0.0)


def test_regularized_zoomout_grows_a_list_of_starts_as_each_alone(pair, bases):
    "Starts grown together (one factorisation per size) equal each grown alone; a target subset still gives a map of the right size."
    Bs, Bt = bases
    prob = _problem(pair.source, pair.target, Bs, Bt)
    starts = [np.diag([1.0, -1, 1, 1, -1, 1, 1, 1]), np.eye(10)]
    together = regularized_zoomout(starts, prob, Bs, Bt, k_final=24)
    alone = [regularized_zoomout(C, prob, Bs, Bt, k_final=24) for C in starts]
    assert len(together) == 2 and all(np.array_equal(a, b) for a, b in zip(together, alone))
    sub = regularized_zoomout(np.eye(10), prob, Bs, Bt, k_final=24, target_samples=600)
    assert sub.shape == (24, 24) and np.isfinite(sub).all()
    with pytest.raises(ShapeError, match="square"):
        regularized_zoomout([np.eye(6), np.eye(6)[:4]], prob, Bs, Bt)


def test_regularized_zoomout_steps_to_multiples_of_step(pair, bases):
    "Each step goes to the next multiple of `step`, so a start of 10 functions passes through 12 (and shares the sizes of a start of 8): growing it to 12 and then on to 24 is the same as growing it to 24."
    Bs, Bt = bases
    prob = _problem(pair.source, pair.target, Bs, Bt)
    C0 = np.eye(10)
    at12 = regularized_zoomout(C0, prob, Bs, Bt, k_final=12, step=4)
    assert np.array_equal(regularized_zoomout(at12, prob, Bs, Bt, k_final=24, step=4),
                          regularized_zoomout(C0, prob, Bs, Bt, k_final=24, step=4))
    at14 = regularized_zoomout(C0, prob, Bs, Bt, k_final=14, step=4)          # 10 -> 12 -> 14 (k_final caps the last step)
    assert not np.allclose(regularized_zoomout(at14, prob, Bs, Bt, k_final=24, step=4),
                           regularized_zoomout(C0, prob, Bs, Bt, k_final=24, step=4))


def test_distinct_maps_keeps_one_map_per_basin():
    A, B = np.eye(5), np.diag([1.0, -1, 1, -1, 1])
    assert distinct_maps([A, 1.01 * A, B, B + 0.001], 0.05) == [0, 2]
    assert distinct_maps([A, 1.01 * A], 0.0) == [0, 1]
    with pytest.raises(OptionError, match="tol"):
        distinct_maps([A], -1)


def test_grow_starts_merges_starts_that_meet(pair, bases):
    "Starts that meet after the regularised ZoomOut share one result (same map, same score); all ten are listed; the best basin is kept."
    Bs, Bt = bases
    prob = _problem(pair.source, pair.target, Bs, Bt)
    ranked = grow_starts(prob, Bs, Bt, pair.target)
    alone = grow_starts(prob, Bs, Bt, pair.target, merge_tol=0.0)      # nothing merged: every start grown on its own
    assert len(ranked) == len(alone) == 10 and {n for n, _, _ in ranked} == {n for n, _, _ in alone}
    groups = {}
    for n, C, s in ranked: groups.setdefault(id(C), set()).add(s)
    assert len(groups) < 10 and all(len(g) == 1 for g in groups.values())   # this symmetric pair has starts that meet
    assert len({id(C) for _, C, _ in alone}) == 10
    assert ranked[0][2] == pytest.approx(alone[0][2], abs=1e-3)


def test_score_subset():
    assert score_subset(500, 1000) is None
    v = score_subset(5000, 1000)
    assert v.size == 1000 and np.all(np.diff(v) > 0) and v.max() < 5000 and np.array_equal(v, score_subset(5000, 1000))


def test_coverage_and_residual(pair, bases):
    Bs, Bt = bases
    n = pair.target.n_vertices
    assert coverage(np.arange(n), Bt.mass) == pytest.approx(1.0)
    assert coverage(np.zeros(n, np.int64), Bt.mass) < 0.01                       # everything onto one vertex
    assert coverage(pair.gt, Bt.mass) > 0.99
    B = bases[0]
    assert spectral_residual(np.eye(20), B, B, np.arange(B.n)) < 1e-20            # the identity is a proper map
    assert spectral_residual(np.eye(20), B, B, np.random.default_rng(0).permutation(B.n)) > 0.5
    with pytest.raises(ShapeError):
        coverage(np.full(3, n + 5), Bt.mass)


def test_grow_starts_ranks_and_multistart_takes_the_first(pair, bases):
    Bs, Bt = bases
    prob = _problem(pair.source, pair.target, Bs, Bt)
    ranked = grow_starts(prob, Bs, Bt, pair.target, signs=((8, 2), (6, 1)), fit_ks=(10,))
    assert [n for n, _, _ in ranked] and {n for n, _, _ in ranked} == {"sign8.0", "sign8.1", "sign6.0", "fit10"}
    assert [s for _, _, s in ranked] == sorted((s for _, _, s in ranked), reverse=True)
    C, info = multistart(prob, Bs, Bt, pair.target, signs=((8, 2), (6, 1)), fit_ks=(10,))
    assert np.array_equal(C, ranked[0][1]) and info["chosen"] == ranked[0][0]


def test_multistart_picks_its_best_candidate_and_is_accurate(pair, bases):
    Bs, Bt = bases
    prob = _problem(pair.source, pair.target, Bs, Bt)
    C, info = multistart(prob, Bs, Bt, pair.target)
    assert C.shape == (60, 60)
    s = info["start_scores"]
    assert set(s) == {"sign8.0", "sign8.1", "sign8.2", "sign8.3", "sign6.0", "sign6.1", "sign6.2", "sign6.3", "fit10", "fit15"} and s[info["chosen"]] == max(s.values())
    T = fmap_to_p2p(C, Bs.truncate(60), Bt.truncate(60))
    assert start_score(C, Bs, Bt, T) == pytest.approx(max(s.values()), abs=0.02)
    e = fmhamil.geodesic_error(pair.target, T, pair.gt)
    assert e.mean() < 0.03
    C2, info2 = multistart(prob, Bs, Bt, pair.target, score_vertices=500)   # large meshes: scored on a vertex subset
    s2 = info2["start_scores"]
    assert set(s2) == set(s) and s2[info2["chosen"]] == max(s2.values()) and s2 != s
    T2 = fmap_to_p2p(C2, Bs.truncate(60), Bt.truncate(60))
    assert fmhamil.geodesic_error(pair.target, T2, pair.gt).mean() < 0.03


def test_match_default_uses_the_starts_and_any_basis(pair):
    r = fmhamil.match(pair.source, pair.target, cache=False)
    assert r.info["chosen"] in r.info["start_scores"] and r.C_init.shape == (60, 60)
    fs, ss = r.info["final_scores"], r.info["start_scores"]
    best = max(ss.values())                  # refined and rescored: the best start and distinct ones scoring close to it
    assert 1 <= len(fs) <= 3 and list(fs)[0] == list(ss)[0] and fs[r.info["chosen"]] == max(fs.values())
    assert all(ss[n] >= best - fmhamil.pipeline._REFINE_GAP * abs(best) for n in fs)
    assert list(ss.values()) == sorted(ss.values(), reverse=True)
    assert fmhamil.geodesic_error(pair.target, r.p2p, pair.gt).mean() < 0.03
    f = fmhamil.match(pair.source, pair.target, start="fit", cache=False)
    assert f.info["chosen"] in ("preserving", "reversing") and "start_scores" not in f.info
    h = fmhamil.match(pair.source, pair.target, basis="hamiltonian", mu=100, cache=False)   # works in any registered basis
    assert h.info["chosen"] in h.info["start_scores"] and fmhamil.geodesic_error(pair.target, h.p2p, pair.gt).mean() < 0.05
    with pytest.raises(OptionError, match="unknown start"):
        fmhamil.match(pair.source, pair.target, start="many")


def _folded(pair):
    "A map that folds the target's left side onto its right (a torn part), and the whole mirror (an intrinsic flip)."
    V = pair.target.vertices
    mirror = knn(V * [1, -1, 1], V)
    return np.where(V[:, 1] > 0, np.arange(len(V)), mirror)[pair.gt], mirror[pair.gt]


def test_geodesic_distortion_is_zero_for_an_isometry_and_grows_with_tears(pair):
    S = pair.source
    assert geodesic_distortion(S, S, np.arange(S.n_vertices)) == 0.0
    exact = geodesic_distortion(S, pair.target, pair.gt)
    folded, mirrored = (geodesic_distortion(S, pair.target, T) for T in _folded(pair))
    assert exact < 0.015 and folded > 3 * exact and mirrored > exact


def test_geodesic_distortion_ignores_scale_motion_and_vertex_order(pair):
    S, T, gt = pair.source, pair.target, pair.gt
    ref = geodesic_distortion(S, T, gt)
    R, _ = np.linalg.qr(np.random.default_rng(1).normal(size=(3, 3)))
    moved = TriMesh(3.7 * T.vertices @ R.T + [1.0, -2.0, 0.5], T.faces)          # unit-area lengths: scale and motion drop out
    assert geodesic_distortion(S, moved, gt) == pytest.approx(ref, rel=1e-9)
    p = np.random.default_rng(2).permutation(T.n_vertices)                        # new target vertex j is old p[j]
    shuffled = TriMesh(T.vertices[p], np.argsort(p)[T.faces])
    assert geodesic_distortion(S, shuffled, np.argsort(p)[gt]) == pytest.approx(ref, rel=1e-9)
    q = np.random.default_rng(3).permutation(S.n_vertices)                        # the samples are points, not indices
    s2 = TriMesh(S.vertices[q], np.argsort(q)[S.faces])
    assert geodesic_distortion(s2, T, gt[q]) == pytest.approx(ref, rel=1e-9)
    assert set(map(tuple, S.vertices[farthest_samples(S, 40)])) == set(map(tuple, s2.vertices[farthest_samples(s2, 40)]))


def test_geodesic_distortion_on_a_subset_and_bad_input(pair):
    S, T, gt = pair.source, pair.target, pair.gt
    v = np.sort(np.random.default_rng(4).choice(S.n_vertices, 600, replace=False))
    d = geodesic_distortion(S, T, gt[v], vertices=v)
    assert np.isclose(d, geodesic_distortion(S, T, gt), rtol=0.3) and set(farthest_samples(S, 30, among=v)) <= set(v)
    with pytest.raises(ShapeError): geodesic_distortion(S, T, gt[:-1])
    with pytest.raises(ShapeError): geodesic_distortion(S, T, np.full(S.n_vertices, T.n_vertices))
    with pytest.raises(OptionError): farthest_samples(S, S.n_vertices + 1)
    with pytest.raises(OptionError): geodesic_distortion(S, T, gt, samples=0)


def test_geodesic_distortion_across_components():
    a = icosphere(2); b = TriMesh(a.vertices + [3.0, 0, 0], a.faces)
    two = TriMesh(np.r_[a.vertices, b.vertices], np.r_[a.faces, a.faces + a.n_vertices])
    n = a.n_vertices
    assert geodesic_distortion(two, two, np.arange(2 * n)) == 0.0
    swap = np.r_[np.arange(n, 2 * n), np.arange(n)]                # the two spheres exchanged: still an isometry
    assert geodesic_distortion(two, two, swap) < 1e-12
    glued = np.r_[np.arange(n), np.arange(n)]                       # both onto one sphere: unreachable pairs now close
    assert np.isfinite(geodesic_distortion(two, two, glued)) and geodesic_distortion(two, two, glued) > 0.1


def test_map_score_prefers_the_exact_map_to_a_folded_one(pair, bases):
    Bs, Bt = bases
    sc = lambda T: map_score(p2p_to_fmap(T, Bs, Bt), Bs, Bt, T, pair.source, pair.target)
    folded, _ = _folded(pair)
    assert sc(pair.gt) > sc(folded) + 0.05
    assert sc(pair.gt) == pytest.approx(start_score(p2p_to_fmap(pair.gt, Bs, Bt), Bs, Bt, pair.gt)
                                        - DISTORTION_WEIGHT * geodesic_distortion(pair.source, pair.target, pair.gt))


def test_curvature_residual_known_answers_and_invariances(pair):
    S, T, gt = pair.source, pair.target, pair.gt
    ref = curvature_residual(S, T, gt)
    unrelated = np.random.default_rng(5).integers(0, T.n_vertices, S.n_vertices)
    assert ref < 0.05 and curvature_residual(S, T, unrelated) > 1.5          # ~0 for the exact map, ~2 for noise
    assert curvature_residual(S, S, np.arange(S.n_vertices)) == 0.0
    R, _ = np.linalg.qr(np.random.default_rng(1).normal(size=(3, 3)))
    R = R * np.sign(np.linalg.det(R))                                          # a rotation: keeps the normals outward
    moved = TriMesh(3.7 * T.vertices @ R.T + [1.0, -2.0, 0.5], T.faces)      # units and motion drop out
    assert curvature_residual(S, moved, gt) == pytest.approx(ref, rel=1e-6)
    p = np.random.default_rng(2).permutation(T.n_vertices)                    # new target vertex j is old p[j]
    assert curvature_residual(S, TriMesh(T.vertices[p], np.argsort(p)[T.faces]), np.argsort(p)[gt]) == pytest.approx(ref, rel=1e-9)
    inside_out = TriMesh(T.vertices, T.faces[:, ::-1])                         # H changes sign with the normals ...
    assert curvature_residual(S, inside_out, gt, sign=-1) == pytest.approx(ref, rel=1e-9)
    assert curvature_residual(S, inside_out, gt) > 10 * ref                    # ... which sign=-1 undoes
    v = np.sort(np.random.default_rng(4).choice(S.n_vertices, 600, replace=False))
    assert curvature_residual(S, T, gt[v], vertices=v) == pytest.approx(ref, rel=0.3)


def test_curvature_residual_on_an_open_mesh_and_bad_input(pair):
    S, T, gt = pair.source, pair.target, pair.gt
    ico = icosphere(3)
    keep = ico.vertices[ico.faces].mean(1)[:, 2] > -0.3                        # a cap: its rim is a boundary
    used = np.unique(ico.faces[keep]); at = np.full(ico.n_vertices, -1); at[used] = np.arange(used.size)
    cap = TriMesh(ico.vertices[used], at[ico.faces[keep]])
    h, w = fine_curvature(cap)
    rim = np.isin(np.arange(cap.n_vertices), np.unique(boundary_edges(cap)))
    assert rim.any() and np.all(w[rim] == 0) and np.all(w[~rim] > 0) and not h.flags.writeable
    assert curvature_residual(cap, cap, np.arange(cap.n_vertices)) == 0.0
    assert np.isfinite(curvature_residual(cap, cap, np.roll(np.arange(cap.n_vertices), 7)))
    with pytest.raises(OptionError, match="sign"): curvature_residual(S, T, gt, sign=0)
    with pytest.raises(OptionError, match="t must"): fine_curvature(S, t=-1.0)
    with pytest.raises(OptionError, match="t must"): fine_curvature(S, t="short")
    with pytest.raises(ShapeError): curvature_residual(S, T, gt[:-1])
    with pytest.raises(ShapeError): curvature_residual(S, T, np.full(S.n_vertices, T.n_vertices))


def test_final_score_weighs_distortion_and_curvature(pair, bases):
    Bs, Bt = bases
    C = p2p_to_fmap(pair.gt, Bs, Bt)
    want = (start_score(C, Bs, Bt, pair.gt) - FINAL_DISTORTION_WEIGHT * geodesic_distortion(pair.source, pair.target, pair.gt)
            - CURVATURE_WEIGHT * curvature_residual(pair.source, pair.target, pair.gt))
    assert final_score(C, Bs, Bt, pair.gt, pair.source, pair.target) == pytest.approx(want, rel=1e-12)
    folded, _ = _folded(pair)
    assert final_score(C, Bs, Bt, pair.gt, pair.source, pair.target) > final_score(p2p_to_fmap(folded, Bs, Bt), Bs, Bt, folded, pair.source, pair.target) + 0.05


def test_six_function_sign_starts_find_the_map_past_a_near_double_eigenvalue(data_dir, monkeypatch):
    """FAUST registrations 000 -> 057: the eigenvalues of their 7th and 8th eigenfunctions differ by 0.8 and 3.1 %, so the two mix by a
    rotation and no sign pattern of the first eight is right: with those starts only the map is wrong (measured 1 %
    within 0.1); with the default's six-function starts too it is right (measured 98.5 %, a six-function start)."""
    import functools
    import fmhamil.pipeline as pl
    from fmhamil.mesh import load_mesh
    S, T = (load_mesh(data_dir / "faust" / f"tr_reg_{i}.off") for i in ("000", "057"))
    Bs, Bt = lbo_basis(S, 150, cache=False), lbo_basis(T, 150, cache=False)
    within = lambda r: np.mean(np.asarray(fmhamil.geodesic_error(T, r.p2p, np.arange(T.n_vertices))) < 0.1)
    r = fmhamil.match(S, T, basis_source=Bs, basis_target=Bt, cache=False)
    assert r.info["chosen"].startswith("sign6") and within(r) >= 0.95
    monkeypatch.setattr(pl, "grow_starts", functools.partial(grow_starts, signs=((8, 4),)))
    assert within(fmhamil.match(S, T, basis_source=Bs, basis_target=Bt, cache=False)) < 0.5
