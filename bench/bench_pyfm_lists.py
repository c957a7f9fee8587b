"""pyFM's README recipe on a benchmark list of fmhamil: the same seeded pairs `fmhamil benchmark` runs, evaluated the same way.

usage: .venv/bin/python bench/bench_pyfm_lists.py COLLECTION [--split report] [--pairs 100] [--seed 0] [--inter 0.5]
                                                  [--out DIR] [--jobs 2] [--fmhamil RESULTS.csv] [--data DIR]

Needs the bench extra (`.venv/bin/pip install -e ".[bench]"`: pyfmaps, pyFM 1.3.1). For each pair of
fmhamil.datasets.benchmark_pairs(COLLECTION, split, n, seed, inter) — exactly the list of
`fmhamil benchmark COLLECTION --split ... --pairs N --seed S` — pyFM runs its README quick start as bench_pyfm.py does
(FunctionalMapping(target, source), so that its point map goes source -> target; preprocess with 200 eigenpairs, 100 WKS
kept every second; fit(K=30, w_descr=1, w_lap=0.1, w_dcomm=1, w_orient=1); zoomout_refine(nit=16, step=5): 30 -> 110;
get_p2p), on the meshes as fmhamil.mesh.prepare_mesh makes them (the same reoriented surface fmhamil computes on; the
numbering of these collections does not change). Its map is scored by fmhamil.evaluation.geodesic_error at the pair's
ground-truth rows (.vts), like fmhamil's. Pairs run in --jobs processes with one BLAS thread each.

Prints per pair and in total: mean x100, % of rows within 0.05 / 0.1 / 0.25, seconds; writes DIR/pyfm.csv. With
--fmhamil (a results.csv of `fmhamil benchmark` on the same list): both side by side per pair, and on how many pairs
each is the more accurate.
"""
import argparse
import csv
import json
import os
import sys
import time
import warnings
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import numpy as np

README = dict(k_process=200, n_descr=100, subsample_step=2, K=30, w_descr=1e0, w_lap=1e-1, w_dcomm=1e0, w_orient=1e0,
              nit=16, step=5)


def run_pair(spec):
    "pyFM README on one PairSpec: a row dict (pair, mean, at_*, seconds)."
    warnings.simplefilter("ignore")
    from pyFM.functional import FunctionalMapping
    from pyFM.mesh import TriMesh as PTriMesh
    from fmhamil.evaluation import geodesic_error, summary
    from fmhamil.mesh import load_mesh, prepare_mesh
    S, T = (prepare_mesh(load_mesh(p)) for p in (spec.source, spec.target))
    gt = spec.ground_truth(S.given, T.given)
    t0 = time.perf_counter()
    m = FunctionalMapping(PTriMesh(T.mesh.vertices, T.mesh.faces, area_normalize=True, center=True),
                          PTriMesh(S.mesh.vertices, S.mesh.faces, area_normalize=True, center=True))
    r = README
    m.preprocess(n_descr=r["n_descr"], descr_type="WKS", subsample_step=r["subsample_step"], k_process=r["k_process"], verbose=False)
    m.fit(K=r["K"], w_descr=r["w_descr"], w_lap=r["w_lap"], w_dcomm=r["w_dcomm"], w_orient=r["w_orient"], verbose=False)
    FM = m.zoomout_refine(nit=r["nit"], step=r["step"], verbose=False)
    p2p = np.asarray(m.get_p2p(FM), np.int64)
    seconds = time.perf_counter() - t0
    p2p = T.to_given(p2p[S.index])                                  # the files' numbering, as fmhamil's maps
    err = geodesic_error(T.given, p2p, gt)
    return dict(pair=spec.name, source=spec.source, target=spec.target, n_rows=gt.n_rows, seconds=seconds, **summary(err))


def totals(rows):
    w = np.array([r["n_rows"] for r in rows], float)
    worst = max(rows, key=lambda r: r["mean"])
    return dict(pairs=len(rows), mean_x100=100 * float(np.mean([r["mean"] for r in rows])),
                **{k: float(np.average([r[k] for r in rows], weights=w)) for k in ("at_0.05", "at_0.1", "at_0.25")},
                worst_pair=worst["pair"], worst_x100=100 * worst["mean"], pairs_above_6=int(sum(100 * r["mean"] > 6 for r in rows)),
                seconds_per_pair=float(np.mean([r["seconds"] for r in rows])))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("collection"); ap.add_argument("--split", default="report"); ap.add_argument("--pairs", default="100")
    ap.add_argument("--seed", type=int, default=0); ap.add_argument("--inter", default="0.5"); ap.add_argument("--data")
    ap.add_argument("--out", default="/tmp/fmhamil_pyfm_lists"); ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--fmhamil", help="results.csv of `fmhamil benchmark` on the same list, printed side by side")
    a = ap.parse_args(argv)
    from fmhamil.benchmark import collection_folder
    from fmhamil.datasets import benchmark_pairs
    folder = collection_folder(a.collection, a.data)
    pairs = benchmark_pairs(folder, a.split, None if a.pairs == "all" else int(a.pairs), a.seed,
                            None if a.inter == "none" else float(a.inter))
    out = Path(a.out); out.mkdir(parents=True, exist_ok=True)
    print(f"pyFM README recipe on {len(pairs)} pairs of {folder.name} {a.split} (seed {a.seed}), {a.jobs} processes", flush=True)
    t0 = time.perf_counter()
    if a.jobs > 1:
        from concurrent.futures import ProcessPoolExecutor
        with ProcessPoolExecutor(a.jobs) as ex: rows = list(ex.map(run_pair, pairs))
    else: rows = [run_pair(p) for p in pairs]
    wall = time.perf_counter() - t0
    with open(out / "pyfm.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0])); w.writeheader(); w.writerows(rows)
    ours = {}
    if a.fmhamil:
        with open(a.fmhamil) as f:
            for r in csv.DictReader(f):
                if r["status"] == "ok": ours[r["pair"]] = float(r["mean"])
    for r in rows:
        extra = f"   fmhamil {100 * ours[r['pair']]:6.2f}" if r["pair"] in ours else ""
        print(f"{r['pair']:<28} {100 * r['mean']:7.2f} {100 * r['at_0.05']:6.1f}% {100 * r['at_0.1']:6.1f}% "
              f"{100 * r['at_0.25']:6.1f}% {r['seconds']:6.1f}s{extra}")
    t = totals(rows)
    print(f"pyFM README on {folder.name} {a.split} (seed {a.seed}): {t['pairs']} pairs, mean x100 {t['mean_x100']:.2f}, within "
          f"0.05 / 0.1 / 0.25: {100 * t['at_0.05']:.1f} / {100 * t['at_0.1']:.1f} / {100 * t['at_0.25']:.1f} %; worst "
          f"{t['worst_pair']} {t['worst_x100']:.2f}, {t['pairs_above_6']} pairs above 6; {t['seconds_per_pair']:.1f} s per pair "
          f"({wall:.0f} s wall on {a.jobs} processes)")
    both = [r for r in rows if r["pair"] in ours]
    if both:
        better = sum(ours[r["pair"]] < r["mean"] for r in both)
        ties = sum(ours[r["pair"]] == r["mean"] for r in both)
        print(f"fmhamil more accurate on {better} of {len(both)} pairs (pyFM on {len(both) - better - ties}); fmhamil mean x100 "
              f"{100 * np.mean([ours[r['pair']] for r in both]):.2f} on these pairs")
    (out / "pyfm.json").write_text(json.dumps(dict(totals=t, rows=rows, wall=wall), indent=1))


if __name__ == "__main__":
    sys.exit(main())
