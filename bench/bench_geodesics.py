"""Benchmark of fmhamil.evaluation: accuracy of the geodesic distances and the time of a full evaluation on david.

usage: .venv/bin/python bench/bench_geodesics.py [--sources 8] [--targets 100] [--skip-wolf] [--skip-david]

1. wolf0 (4344 vertices): strip-graph distances (depth 0..6) against the near-exact reference
   (Steiner graphs with 7 and 15 points per edge, paths straightened exactly in their strips, the shorter
   kept), on random source/target pairs and on short pairs; the reference's own consistency (k = 7
   against k = 15); the icosphere against great circles.
2. david0 as a target (52565 vertices): geodesic_error of all source vertices for three maps built from
   the identity ground truth (noise: 6 random edge steps; 10 % of the vertices sent to random targets;
   a left/right flip through the best PCA mirror plane), cold (graph + global landmarks built) and warm,
   and the deviation of a sample of pair distances from full Dijkstra fields on the same graph.
"""
import argparse
import sys
import time

import numpy as np
from scipy.spatial import cKDTree

import fmhamil.evaluation as ev
from fmhamil.mesh import adjacency_matrix, find_data_dir, icosphere, load_mesh, total_area


def rel(a, b):
    with np.errstate(invalid="ignore", divide="ignore"):
        return (a - b) / b


def wolf_accuracy(d, n_src, n_tgt):
    M = load_mesh(d / "tosca" / "wolf0.off")
    rng = np.random.default_rng(0)
    sA = np.sqrt(total_area(M))
    src = rng.choice(M.n_vertices, n_src, replace=False)
    rand = rng.choice(np.setdiff1d(np.arange(M.n_vertices), src), n_tgt, replace=False)
    # plus 30 targets per source closer than 0.1 sqrt(area): the range that matters most for accuracy curves
    D4 = ev.geodesic_distances(M, src)
    near = np.concatenate([rng.choice(np.flatnonzero((row > 0) & (row < 0.1 * sA)), 30, replace=False) for row in D4])
    tgt = np.unique(np.r_[rand, near])
    t = time.perf_counter(); ref15 = ev.reference_geodesics(M, src, tgt, k=15); t15 = time.perf_counter() - t
    t = time.perf_counter(); ref7 = ev.reference_geodesics(M, src, tgt, k=7); t7 = time.perf_counter() - t
    is_rand = np.isin(tgt, rand)
    print(f"wolf0: {M.n_vertices} vertices; {n_src} sources x ({n_tgt} random + {near.size} near) targets; "
          f"reference k=15 in {t15:.1f} s, k=7 in {t7:.1f} s")
    ref = np.minimum(ref7, ref15)                                 # both are lengths of real paths
    ok = ref > 0
    r7 = rel(ref7[ok], ref15[ok])
    print(f"  reference consistency: k=7 vs k=15 mean {100 * r7.mean():.4f} %, max {100 * r7.max():.4f} %, "
          f"min {100 * r7.min():.2e} %")
    pairs_rand = ok & is_rand[None, :]
    short = ok & (ref < 0.1 * sA)
    print(f"  random pairs ({pairs_rand.sum()}) and short pairs (d < 0.1 sqrt(area), {short.sum()}): relative deviation from the reference")
    print(f"  {'depth':>5} {'arcs/v':>7} {'graph s':>8} {'field ms':>9} {'mean %':>8} {'median %':>9} {'max %':>7} "
          f"{'min %':>9} {'short mean %':>13} {'short max %':>12}")
    for depth in range(7):
        t = time.perf_counter(); G = ev.strip_graph(M, depth); tg = time.perf_counter() - t
        ev._GRAPHS[(M.key, depth)] = G
        t = time.perf_counter(); D = ev.geodesic_distances(M, src, tgt, depth=depth); tf = (time.perf_counter() - t) / n_src
        r = np.where(ok, D - ref, 0) / np.where(ok, ref, 1)
        rr = r[pairs_rand]
        print(f"  {depth:5d} {G.nnz / M.n_vertices:7.1f} {tg:8.2f} {1e3 * tf:9.1f} {100 * rr.mean():8.3f} {100 * np.median(rr):9.3f} "
              f"{100 * rr.max():7.2f} {100 * r[ok].min():9.2e} {100 * r[short].mean():13.3f} {100 * r[short].max():12.2f}")
    S = icosphere(4)
    s = np.array([0, 17, 300])
    great = np.arccos(np.clip(S.vertices[s] @ S.vertices.T, -1, 1))
    m = great > 1e-6
    D = ev.geodesic_distances(S, s)
    R = ev.reference_geodesics(S, s, np.arange(0, S.n_vertices, 5), k=15)
    g5, m5 = great[:, ::5], great[:, ::5] > 1e-6
    print(f"icosphere(4), {S.n_vertices} vertices: strip graph vs great circles mean |dev| {100 * np.abs(rel(D, great)[m]).mean():.3f} %; "
          f"reference vs great circles mean {100 * rel(R, g5)[m5].mean():.3f} % (the inscribed polyhedron is shorter)")


def mirror_map(M):
    X = M.vertices - M.vertices.mean(0)
    axes = np.linalg.svd(X, full_matrices=False)[2]
    best = None
    for ax in range(3):
        Y = X @ axes.T; Y[:, ax] *= -1
        dist, j = cKDTree(X).query(Y @ axes)
        if best is None or dist.mean() < best[0]: best = (dist.mean(), j)
    return best[1]


def david_timing(d):
    t = time.perf_counter(); T = load_mesh(d / "tosca" / "david0.off", check=False); tl = time.perf_counter() - t
    n = T.n_vertices
    rng = np.random.default_rng(0)
    gt = np.arange(n)
    adj = adjacency_matrix(T)
    walk = gt.copy()
    for _ in range(6):
        lo, hi = adj.indptr[walk], adj.indptr[walk + 1]
        walk = adj.indices[lo + (rng.random(n) * (hi - lo)).astype(int)]
    rand10 = gt.copy(); k = rng.choice(n, n // 10, replace=False); rand10[k] = rng.integers(0, n, k.size)
    maps = {"noise (6 steps)": walk, "10 % random": rand10, "left/right flip": mirror_map(T)}
    print(f"david0 as target: {n} vertices (loaded in {tl:.1f} s)")
    t = time.perf_counter(); ev.strip_graph(T, 4); print(f"  strip graph (depth 4): {time.perf_counter() - t:.1f} s")
    for cold, (name, p2p) in zip([True, False, False], maps.items()):
        if cold: ev._GRAPHS.clear(); ev._INDEX.clear()
        info = {}
        t = time.perf_counter()
        d = ev.pair_geodesics(T, p2p, gt, info=info)
        e = d / np.sqrt(total_area(T))
        dt = time.perf_counter() - t
        t = time.perf_counter(); e2 = ev.geodesic_error(T, p2p, gt); dt2 = time.perf_counter() - t
        assert np.allclose(e, e2)
        s = ev.summary(e)
        wrong = np.flatnonzero(p2p != gt)
        smp = rng.choice(wrong, min(200, wrong.size), replace=False)
        D = ev.geodesic_distances(T, gt[smp])
        exact = D[np.arange(smp.size), p2p[smp]]
        r = rel(d[smp], exact)
        print(f"  {name:16s} {'cold' if cold else 'warm'} {dt:6.1f} s, again {dt2:5.1f} s;  {wrong.size} wrong vertices, "
              f"{info['unique_pairs']} unique pairs; mean error {s['mean']:.4f}, acc@0.1 {100 * s['at_0.1']:.1f} %")
        print(f"  {'':16s} sample of {smp.size} pairs vs full fields: mean {100 * r.mean():.3f} %, max {100 * r.max():.3f} %")
        print(f"  {'':16s} " + "; ".join(f"{kind} (d <= {R:.3g}): {c}" for kind, R, c in info["how"]))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sources", type=int, default=8)
    ap.add_argument("--targets", type=int, default=100)
    ap.add_argument("--skip-wolf", action="store_true")
    ap.add_argument("--skip-david", action="store_true")
    args = ap.parse_args(argv)
    d = find_data_dir()
    if d is None:
        sys.exit("reference meshes not found (../shared/data); set FMHAMIL_DATA")
    if not args.skip_wolf: wolf_accuracy(d, args.sources, args.targets)
    if not args.skip_david: david_timing(d)


if __name__ == "__main__":
    main()
