"""Where a pair's time goes: the per-pair part of `match` (bases and descriptors given, as a sweep runs it), profiled.

usage: .venv/bin/python bench/bench_profile.py [--shapes tr_reg_000,tr_reg_012,tr_reg_005,tr_reg_017] [--pairs 6]
                                                [--collection faust_r] [--threads 1] [--cache DIR]

The shapes' LBO bases (150 functions, cached under --cache) and descriptors are computed first, then every pair is
matched once to warm the per-shape memos (a sweep's worker meets each shape in many pairs), then --pairs ordered
pairs are matched again under the profiler (pyinstrument if installed, else cProfile). Printed: the mean seconds of
each stage, the mean per pair, and the call tree (pyinstrument) or the 25 most expensive functions (cProfile).
--threads 1 (the default) runs as a sweep's worker does: one BLAS thread and no side-by-side threads inside a pair
(FMHAMIL_THREADS=1); --threads 2 runs as a single `fmhamil match` does on this machine.
"""
import argparse
import os
import sys
import time


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--shapes", default="tr_reg_000,tr_reg_012,tr_reg_005,tr_reg_017")
    ap.add_argument("--pairs", type=int, default=6)
    ap.add_argument("--collection", default="faust_r")
    ap.add_argument("--threads", type=int, default=1, choices=(1, 2))
    ap.add_argument("--cache", default=None, help="basis cache folder (default: fmhamil's)")
    a = ap.parse_args(argv)
    if a.threads == 1:
        for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "FMHAMIL_THREADS"): os.environ[k] = "1"
    import numpy as np
    import fmhamil as fm
    from fmhamil.descriptor import descriptors
    from fmhamil.mesh import find_data_dir
    from fmhamil.registry import compute_basis
    data = find_data_dir(required=True) / a.collection
    names = a.shapes.split(",")
    M = {n: fm.prepare_mesh(fm.load_mesh(data / f"{n}.off")).mesh for n in names}
    o = fm.MatchOptions()
    B = {n: compute_basis(M[n], "lbo", o.k_basis, cache=a.cache) for n in names}
    F = {n: descriptors(B[n], o.descriptors, o.n_descr, n_keep=o.n_keep) for n in names}
    pairs = [(s, t) for s in names for t in names if s != t][:a.pairs]
    run = lambda s, t: fm.match(M[s], M[t], basis_source=B[s], basis_target=B[t], descriptors=(F[s], F[t]), cache=False)
    for s, t in pairs: run(s, t)                                  # warm: the memos a sweep's worker has
    try:
        from pyinstrument import Profiler
        prof = Profiler(interval=0.002)
    except ImportError:
        import cProfile
        prof = cProfile.Profile()
    stages, t0 = {}, time.perf_counter()
    prof.enable() if hasattr(prof, "enable") else prof.start()
    for s, t in pairs:
        for k, v in run(s, t).timings.items(): stages[k] = stages.get(k, 0.0) + v
    prof.disable() if hasattr(prof, "disable") else prof.stop()
    wall = time.perf_counter() - t0
    print(f"{len(pairs)} pairs of {a.collection} ({', '.join(names)}), {a.threads} thread(s); load average {os.getloadavg()[0]:.1f}")
    print("mean s per pair:", " ".join(f"{k} {v / len(pairs):.2f}" for k, v in stages.items()), f"| total {wall / len(pairs):.2f}")
    if hasattr(prof, "output_text"):
        print(prof.output_text(unicode=False, color=False, show_all=False))
    else:
        import pstats
        pstats.Stats(prof, stream=sys.stdout).sort_stats("cumulative").print_stats(25)
    return 0


if __name__ == "__main__":
    sys.exit(main())
