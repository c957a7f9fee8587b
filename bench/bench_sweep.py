"""The amortisation curve of `fmhamil sweep`: seconds per pair against the number of pairs, per-shape and per-pair parts.

usage: .venv/bin/python bench/bench_sweep.py [--shapes 2,4,6,20] [--collection faust_r] [--workers N] [--work /tmp/fmhamil_sweep]

For each N of --shapes, the first N shapes of the collection (sorted names, read from ../shared/data or $FMHAMIL_DATA)
and all their N(N-1) ordered pairs, with their .vts rows as ground truth, go through `fmhamil sweep --basis lbo` (the
default pipeline) in a fresh output file, so no basis is reused across runs. Printed per N: pairs, wall seconds of the
sweep command (interpreter start included), wall / pairs (the amortised cost), and from the sweep's rows the mean
per-shape work (load, basis, descriptors: each row holds the seconds of its two shapes' shared results; the geodesic
index of its target) and the mean per-pair work (fit, select, refine, conversion, evaluation), in seconds of one
worker (the workers run side by side), and the peak memory of the largest process so far (resident set of the
sweep command or one of its worker processes: getrusage of the finished children). The machine has two cores shared
with other jobs: compare the rows of one run.
"""
import argparse
import csv
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SHAPE = ("time_load", "time_basis", "time_descriptors", "time_geodesics")
PAIR = ("time_fit", "time_select", "time_refine", "time_conversion", "time_evaluation")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--shapes", default="2,4,6,20")
    ap.add_argument("--collection", default="faust_r")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--work", default="/tmp/fmhamil_sweep")
    a = ap.parse_args(argv)
    from fmhamil.mesh import find_data_dir
    data = find_data_dir(required=True) / a.collection
    names = sorted(p.stem for p in data.glob("*.off"))
    work = Path(a.work); work.mkdir(parents=True, exist_ok=True)
    exe = Path(sys.executable).with_name("fmhamil")
    print(f"fmhamil sweep on {a.collection}, the first N shapes, all ordered pairs; load average {os.getloadavg()[0]:.1f}")
    print(f"{'shapes':>6} {'pairs':>6} {'wall s':>8} {'s/pair':>7} {'per shape s':>12} {'per pair s':>11} {'peak MB':>8}   per-pair stages (mean s)")
    for n in (int(x) for x in a.shapes.split(",")):
        sel = names[:n]
        pairs = work / f"pairs_{n}.txt"
        pairs.write_text("".join(f"{s}.off {t}.off {s}.vts {t}.vts\n" for s in sel for t in sel if s != t))
        out = work / f"sweep_{n}.csv"
        out.unlink(missing_ok=True)
        cmd = [str(exe), "sweep", "--pairs", str(pairs), "--data", str(data), "--basis", "lbo", "--out", str(out), "--quiet"]
        if a.workers: cmd += ["--workers", str(a.workers)]
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
        wall = time.perf_counter() - t0
        rows = [r for r in csv.DictReader(out.open()) if r["status"] == "ok"]
        f = lambda r, keys: sum(float(r[k] or 0) for k in keys)
        shape_s = sum(f(r, SHAPE[:3]) / 2 + float(r["time_geodesics"] or 0) for r in rows) / len(rows)
        pair_s = sum(f(r, PAIR) for r in rows) / len(rows)
        stages = " ".join(f"{k[5:]} {sum(float(r[k] or 0) for r in rows) / len(rows):.2f}" for k in PAIR)
        peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024      # KB on Linux
        print(f"{n:>6} {len(rows):>6} {wall:>8.1f} {wall / len(rows):>7.2f} {shape_s:>12.2f} {pair_s:>11.2f} {peak:>8.0f}   {stages}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
