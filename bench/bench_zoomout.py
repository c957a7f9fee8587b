"""Benchmark of ZoomOut 20 -> 150: exact (every vertex) against sampled (the default), on wolf, FAUST and david.

usage: .venv/bin/python bench/bench_zoomout.py [--pairs wolf,faust,david] [--k-init 20] [--k-final 150]
                                               [--samples 3000] [--cache /tmp/fmhamil_bench_cache] [--no-exact]
       OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/bench_zoomout.py --knn

--knn times the exact nearest-neighbour methods instead ("blas": float32 brute force with an exact re-check;
"cluster": the same with pruned cells) on david's LBO embedding mapped by its ground-truth functional map, at the
sizes and dimensions behind the `knn(method="auto")` rule of nbs/05a_pointmap.ipynb, and prints which one the rule
picks and whether the two agree.

Each pair's LBO bases (k = 150) are cached under --cache (david's take minutes the first time). ZoomOut starts
from the ground truth's functional map at k-init. The exact run is slow on david (tens of minutes on two cores),
so its result is cached there too, keyed by the bases and the parameters; --no-exact skips pairs whose exact
result is not cached yet. Printed per pair: the time of each run, each run's error against the ground truth
(mean Euclidean distance between the computed and the true image, over sqrt(target area)), and the agreement of
the sampled map with the exact one (identical images; images within 1% of sqrt(area); mean distance).
Times are wall-clock; the sampled run also reports its CPU time (all threads), which is what to compare when
other jobs share the machine.
"""
import argparse
import hashlib
import os
import sys
import time
from pathlib import Path

import numpy as np

from fmhamil.basis import lbo_basis
from fmhamil.mesh import find_data_dir, load_mesh, total_area
from fmhamil.pointmap import _knn_method, knn, p2p_to_fmap, zoomout

PAIRS = {"wolf": ("tosca/wolf0.off", "tosca/wolf2.off"),
         "faust": ("faust/tr_reg_000.off", "faust/tr_reg_007.off"),
         "david": ("tosca/david0.off", "tosca/david1.off")}


def exact_path(folder, Bs, Bt, C0, k_final, space) -> Path:
    "Cache file of an exact ZoomOut run, named by a hash of its inputs (C0 rounded: BLAS threads change its last bits)."
    h = hashlib.sha1()
    for x in (Bs.vectors, Bs.mass, Bt.vectors, np.round(C0, 8)): h.update(np.ascontiguousarray(x).tobytes())
    h.update(f"{k_final}-{space}".encode())
    return Path(folder) / f"zoomout-exact-{h.hexdigest()[:20]}.npz"


def exact_cached(folder, Bs, Bt, C0, k_final, space):
    "Exact ZoomOut (samples=None), cached on disk: (C, p2p, seconds, was_cached)."
    path = exact_path(folder, Bs, Bt, C0, k_final, space)
    if path.exists():
        with np.load(path) as z: return z["C"], z["p2p"], float(z["time"]), True
    C, p2p, info = zoomout(C0, Bs, Bt, k_final, samples=None, space=space)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, C=C, p2p=p2p, time=info["time_total"])
    return C, p2p, info["time_total"], False


def knn_table(d, cache):
    "Seconds of knn(method='blas') and knn(method='cluster') on random subsets of david's embedding (best of 2)."
    src, tgt = (load_mesh(d / p) for p in PAIRS["david"])
    Bs, Bt = lbo_basis(src, 150, cache=cache), lbo_basis(tgt, 150, cache=cache)
    C = p2p_to_fmap(np.arange(src.n_vertices), Bs, Bt)
    rng = np.random.default_rng(0)
    print("knn on david's embedding: seconds, best of 2 (1 run above 2^28 pairs)")
    for k in (12, 40, 70, 150):
        for nx, ny in ((2000, 2000), (5800, 5800), (10000, 10000), (20000, 20000), (2000, 52565), (6000, 52565),
                       (12000, 52565), (52565, 52565)):
            X = Bs.vectors[np.sort(rng.choice(src.n_vertices, nx, replace=False)), :k]
            Y = Bt.vectors[np.sort(rng.choice(tgt.n_vertices, ny, replace=False)), :k] @ C[:k, :k]
            t, idx = {}, {}
            for method in ("blas", "cluster"):
                runs = []
                for _ in range(1 if nx * ny > 2 ** 28 else 2):
                    t0 = time.perf_counter(); idx[method] = knn(X, Y, method=method); runs.append(time.perf_counter() - t0)
                t[method] = min(runs)
            print(f"  d = {k:3d}, {nx:6d} x {ny:6d} (2^{np.log2(nx * ny):4.1f}): blas {t['blas']:6.3f}  cluster {t['cluster']:6.3f}  "
                  f"-> auto: {_knn_method(nx, ny, k):7s}  same answer: {np.array_equal(idx['blas'], idx['cluster'])}", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", default="wolf,faust,david")
    ap.add_argument("--k-init", type=int, default=20)
    ap.add_argument("--k-final", type=int, default=150)
    ap.add_argument("--samples", type=int, default=3000)
    ap.add_argument("--space", default="source")
    ap.add_argument("--cache", default="/tmp/fmhamil_bench_cache")
    ap.add_argument("--no-exact", action="store_true", help="skip the exact run unless its result is cached")
    ap.add_argument("--knn", action="store_true", help="time the nearest-neighbour methods instead (see above)")
    args = ap.parse_args(argv)
    d = find_data_dir()
    if d is None: sys.exit("reference meshes not found (../shared/data); set FMHAMIL_DATA")
    if args.knn: return knn_table(d, args.cache)
    print(f"ZoomOut {args.k_init} -> {args.k_final}, step 1, space={args.space!r}; sampled: {args.samples} vertices per shape; "
          f"{os.cpu_count()} CPUs, OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}")
    for name in args.pairs.split(","):
        src, tgt = (load_mesh(d / p) for p in PAIRS[name])
        t = time.perf_counter()
        Bs, Bt = lbo_basis(src, args.k_final, cache=args.cache), lbo_basis(tgt, args.k_final, cache=args.cache)
        t_basis = time.perf_counter() - t
        gt = np.arange(src.n_vertices)                    # these pairs share one triangulation
        X, s = tgt.vertices, np.sqrt(total_area(tgt))
        err = lambda p, q: np.linalg.norm(X[p] - X[q], axis=1) / s
        C0 = p2p_to_fmap(gt, Bs, Bt, args.k_init, args.k_init)
        cpu = time.process_time()
        _, ps, info = zoomout(C0, Bs, Bt, args.k_final, samples=args.samples, space=args.space)
        cpu = time.process_time() - cpu
        print(f"{name}: {src.n_vertices} vertices (bases {t_basis:.1f} s)")
        print(f"  sampled: {info['time_total']:6.1f} s wall, {cpu:.1f} s CPU  (iterations {info['time_iterations']:.1f} s on "
              f"{info['n_source_samples']}/{info['n_target_samples']} samples, final full conversion {info['time_final']:.1f} s)"
              f"   error vs ground truth {err(ps, gt).mean():.4f}")
        if args.no_exact:
            if not exact_path(args.cache, Bs, Bt, C0, args.k_final, args.space).exists():
                print("  exact:   skipped (--no-exact, not cached)"); continue
        _, pe, t_exact, cached = exact_cached(args.cache, Bs, Bt, C0, args.k_final, args.space)
        print(f"  exact:   {t_exact:6.1f} s{' (cached result)' if cached else ''}"
              f"   error vs ground truth {err(pe, gt).mean():.4f}")
        e = err(ps, pe)
        print(f"  sampled vs exact: identical {np.mean(ps == pe):.1%}, within 0.01*sqrt(area) {np.mean(e < 0.01):.1%}, "
              f"mean distance {e.mean():.4f} (max {e.max():.3f})   speed-up x{t_exact / info['time_total']:.1f}")


if __name__ == "__main__":
    main()
