"""How fmhamil's stages grow with the mesh size: the synthetic pair at several n, each stage timed on its own, a
log-log fit of every stage's exponent, and the end-to-end time and peak memory at the largest n.

usage: .venv/bin/python bench/bench_scale.py [--sizes 2000,5000,12000,25000,50000,100000,200000] [--repeat 1]
                                             [--e2e 200000] [--json OUT.json] [--timeout 3600] [--work /tmp/fmhamil_bench]

Pair: fmhamil.data.synthetic_pair(n_vertices=n, seed=0, shuffle=True), generated once per n and handed to the runs as
an .npz under --work. Each (n, repeat) runs in a fresh subprocess (own peak memory, no caches). Stages, with the
'default' protocol of fmhamil.match (printed below) and k = max(k, k_final) basis functions:

  operators    normalize_unit_area + stiffness + mass (W, A), both meshes
  bases        fmhamil.basis.lbo_basis(mesh, k, cache=False), both meshes one after the other (match runs them side by
               side since 00b_parallel; this includes its own W, A; 'eigen' is
               the eigen-solve alone, Basis.info factor_time + solve_time)
  descriptors, fit, select, refine, conversion
               Correspondence.timings of match(source, target, basis_source=Bs, basis_target=Bt)
  evaluation   fmhamil.evaluation.geodesic_error(target, p2p, gt) (+ summary: mean error, % within 0.1)

With --repeat R every n runs R times and the minimum of each stage is kept (the machine is shared: the minimum is
the least disturbed). The exponent b of t ~ c n^b is the least-squares slope of log t on log n, over all sizes and
over n >= 25000 (small sizes are dominated by fixed costs). Then, at --e2e n (0: skip), one more subprocess times
`match(source, target, cache=False)` end to end (what a user runs; evaluation excluded) and its peak RSS, against
the targets <= 3 min and <= 8 GB.
"""
import argparse
import json
import os
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve()
sys.path.insert(0, str(HERE.parent))
from bench_pyfm import git_state, prepare_synthetic, rss_mb, source_hash  # noqa: E402

STAGES = ("operators", "bases", "eigen", "descriptors", "fit", "select", "refine", "conversion", "evaluation")
FIT_STAGES = tuple(s for s in STAGES if s != "eigen")
MATCH_STAGES = ("bases", "descriptors", "fit", "select", "refine", "conversion")   # 'sum': what match() does


def match_sum(st: dict) -> float:
    "Seconds of the stages match() runs (bases include their own W, A: 'operators' and 'eigen' are not added again)."
    return sum(st[s] for s in MATCH_STAGES)
TARGET_TIME, TARGET_MB = 180.0, 8 * 1024


def k_basis() -> int:
    from fmhamil import PRESETS
    return PRESETS["default"].k_basis


def load(n: int, work: Path):
    from fmhamil.mesh import TriMesh
    with np.load(work / f"synthetic{n}.npz") as z:
        return TriMesh(z["Vs"], z["Fs"]), TriMesh(z["Vt"], z["Ft"]), z["gt"]


def worker_stages(n: int, work: Path) -> dict:
    from fmhamil.basis import lbo_basis
    from fmhamil.evaluation import geodesic_error, summary
    from fmhamil import match
    from fmhamil.mesh import normalize_unit_area
    from fmhamil.operators import mass, stiffness
    source, target, gt = load(n, work)
    k = k_basis()
    st = {}
    t0 = time.perf_counter()
    for m in (source, target):
        unit, _, _ = normalize_unit_area(m); stiffness(unit); mass(unit)
    st["operators"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    Bs, Bt = lbo_basis(source, k, cache=False), lbo_basis(target, k, cache=False)
    st["bases"] = time.perf_counter() - t0
    st["eigen"] = sum(B.info["factor_time"] + B.info["solve_time"] for B in (Bs, Bt))
    corr = match(source, target, basis_source=Bs, basis_target=Bt)
    for s in ("descriptors", "fit", "select", "refine", "conversion"): st[s] = corr.timings.get(s, 0.0)
    peak_match = rss_mb()
    t0 = time.perf_counter()
    acc = summary(geodesic_error(target, corr.p2p, gt))
    st["evaluation"] = time.perf_counter() - t0
    return dict(n=source.n_vertices, k=k, stages=st, accuracy=acc, peak_rss_match_mb=peak_match, peak_rss_mb=rss_mb(),
                check_bases_s=corr.timings.get("bases", 0.0), chosen=corr.info.get("chosen"))


def worker_e2e(n: int, work: Path) -> dict:
    from fmhamil.evaluation import geodesic_error, summary
    from fmhamil import match
    source, target, gt = load(n, work)
    base = rss_mb()
    t0, c0 = time.perf_counter(), time.process_time()
    corr = match(source, target, cache=False)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    peak_match = rss_mb()
    t0 = time.perf_counter()
    acc = summary(geodesic_error(target, corr.p2p, gt))
    return dict(n=source.n_vertices, wall=wall, cpu=cpu, timings=corr.timings, rss_after_load_mb=base,
                peak_rss_match_mb=peak_match, evaluation=time.perf_counter() - t0, peak_rss_mb=rss_mb(), accuracy=acc)


def launch(kind: str, n: int, work: Path, timeout: float) -> dict:
    out = work / f"scale-{kind}-{n}-{os.getpid()}.json"
    out.unlink(missing_ok=True)
    cmd = [sys.executable, str(HERE), "--worker", kind, str(n), "--work", str(work), "--out", str(out)]
    t0 = time.perf_counter()
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return dict(error=f"timed out after {timeout:.0f} s")
    if r.returncode != 0 or not out.exists():
        return dict(error=f"exit {r.returncode}: {r.stderr.strip()[-800:]}")
    res = json.loads(out.read_text()); out.unlink()
    res["wall_process"] = time.perf_counter() - t0
    return res


def exponent(ns, ts):
    "Least-squares slope of log t on log n (None with fewer than two usable points)."
    ns, ts = np.asarray(ns, float), np.asarray(ts, float)
    ok = ts > 0
    if ok.sum() < 2: return None
    return float(np.polyfit(np.log(ns[ok]), np.log(ts[ok]), 1)[0])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="2000,5000,12000,25000,50000,100000,200000")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--e2e", type=int, default=200_000, help="n of the end-to-end run (0: none)")
    ap.add_argument("--json", default=None)
    ap.add_argument("--timeout", type=float, default=3600.0)
    ap.add_argument("--work", default="/tmp/fmhamil_bench")
    ap.add_argument("--worker", nargs=2, metavar=("KIND", "N"), help=argparse.SUPPRESS)
    ap.add_argument("--out", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    work = Path(args.work); work.mkdir(parents=True, exist_ok=True)
    warnings.simplefilter("ignore")
    if args.worker:
        kind, n = args.worker[0], int(args.worker[1])
        res = (worker_stages if kind == "stages" else worker_e2e)(n, work)
        res["fmhamil_sources"] = source_hash()
        Path(args.out).write_text(json.dumps(res, indent=1, default=float))
        return

    from fmhamil import PRESETS
    sizes = [int(s) for s in args.sizes.split(",") if s.strip()]
    g = git_state()
    print(f"fmhamil {g['commit'][:10]}{' (fmhamil/ modified)' if g['dirty_fmhamil'] else ''}, sources {g['fmhamil_sources']}; "
          f"{os.cpu_count()} CPUs; OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}; "
          f"load average at start {os.getloadavg()[0]:.1f}")
    print(f"fmhamil match.PRESETS['default'] = {PRESETS['default']}  (basis k = {k_basis()})")
    t_start = time.perf_counter()
    rows = []
    print(f"\n{'n':>7} " + " ".join(f"{s[:8]:>8}" for s in STAGES) + f" {'sum':>8} {'mean':>7} {'<=0.1':>6} {'peakMB':>7}")
    for n in sizes:
        prepare_synthetic(f"synthetic{n}", work)
        runs = [launch("stages", n, work, args.timeout) for _ in range(max(1, args.repeat))]
        ok = [r for r in runs if "error" not in r]
        if not ok:
            print(f"{n:>7} {runs[0]['error']}"); rows.append(dict(n=n, error=runs[0]["error"])); continue
        st = {s: min(r["stages"][s] for r in ok) for s in STAGES}
        r0 = ok[0]
        row = dict(n=r0["n"], stages=st, accuracy=r0["accuracy"], peak_rss_mb=max(r["peak_rss_mb"] for r in ok),
                   peak_rss_match_mb=max(r["peak_rss_match_mb"] for r in ok), runs=runs)
        rows.append(row)
        tot = match_sum(st)
        print(f"{row['n']:>7} " + " ".join(f"{st[s]:8.2f}" for s in STAGES)
              + f" {tot:8.2f} {row['accuracy']['mean']:7.4f} {100 * row['accuracy']['at_0.1']:5.1f}% {row['peak_rss_mb']:7.0f}")
        sys.stdout.flush()
    good = [r for r in rows if "error" not in r]
    exps = {}
    print("(sum = bases + descriptors + fit + select + refine + conversion, i.e. match() without evaluation)")
    print("\ngrowth exponent b (t ~ n^b, least squares on log-log):")
    print(f"  {'stage':<12} {'all n':>7} {'n>=25k':>7}   seconds at the largest n")
    for s in FIT_STAGES + ("sum",):
        val = (lambda r: match_sum(r["stages"])) if s == "sum" else (lambda r: r["stages"][s])
        ns, ts = [r["n"] for r in good], [val(r) for r in good]
        big = [(a, b) for a, b in zip(ns, ts) if a >= 25000]
        e_all = exponent(ns, ts); e_big = exponent(*zip(*big)) if len(big) >= 2 else None
        exps[s] = dict(all=e_all, large=e_big)
        f = lambda e: f"{e:7.2f}" if e is not None else "      -"
        print(f"  {s:<12} {f(e_all)} {f(e_big)}   {ts[-1] if ts else float('nan'):8.2f}")
    e2e = None
    if args.e2e:
        prepare_synthetic(f"synthetic{args.e2e}", work)
        e2e = launch("e2e", args.e2e, work, args.timeout)
        if "error" in e2e: print(f"\nend to end at {args.e2e}: {e2e['error']}")
        else:
            t_ok, m_ok = e2e["wall"] <= TARGET_TIME, e2e["peak_rss_match_mb"] <= TARGET_MB
            print(f"\nend to end, match(source, target, cache=False) at n = {e2e['n']}: {e2e['wall']:.1f} s wall "
                  f"({e2e['cpu']:.1f} s CPU), peak RSS {e2e['peak_rss_match_mb']:.0f} MB "
                  f"(after loading {e2e['rss_after_load_mb']:.0f} MB)")
            print("  stages: " + ", ".join(f"{k} {v:.1f} s" for k, v in e2e["timings"].items()))
            print(f"  target <= {TARGET_TIME:.0f} s: {'met' if t_ok else 'MISSED'}; target <= {TARGET_MB / 1024:.0f} GB: "
                  f"{'met' if m_ok else 'MISSED'}; then evaluation {e2e['evaluation']:.1f} s (peak RSS with it "
                  f"{e2e['peak_rss_mb']:.0f} MB), mean error {e2e['accuracy']['mean']:.4f}, "
                  f"{100 * e2e['accuracy']['at_0.1']:.1f}% within 0.1")
    print(f"\nbench wall time {time.perf_counter() - t_start:.0f} s, load average at end {os.getloadavg()[0]:.1f}")
    if args.json:
        Path(args.json).write_text(json.dumps(dict(git=g, protocol_default=PRESETS["default"].to_dict(), rows=rows, exponents=exps,
                                                   e2e=e2e), indent=1, default=float))
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
