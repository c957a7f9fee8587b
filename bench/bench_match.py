"""Accuracy of `fmhamil.match` presets on the reference pairs (geodesic error / sqrt(target area)).

usage: OMP_NUM_THREADS=2 .venv/bin/python bench/bench_match.py [--pairs faust,wolf,david] [--bases lbo,hamiltonian]
       [--protocols default,paper] [--reverse] [--json OUT]
Prints one row per (pair, protocol, basis): mean error, fractions within 0.05 / 0.1 / 0.25, per-stage times.
"""
import argparse, json, time
import numpy as np
from fmhamil.data import load_pair
from fmhamil.evaluation import geodesic_error, summary
from fmhamil import PRESETS, match

ap = argparse.ArgumentParser()
ap.add_argument("--pairs", default="faust,wolf,david")
ap.add_argument("--bases", default="lbo,hamiltonian")
ap.add_argument("--protocols", default="default")
ap.add_argument("--orientation", default=None, help="override the preset's orientation handling (auto, term, none)")
ap.add_argument("--reverse", action="store_true", help="also run each pair target -> source")
ap.add_argument("--json", default=None)
a = ap.parse_args()
print("default preset:", PRESETS["default"].to_dict())
rows = []
for name in a.pairs.split(","):
    pair = load_pair(name)
    dirs = [(pair.source, pair.target, pair.gt, "->")]
    if a.reverse: dirs.append((pair.target, pair.source, np.argsort(pair.gt), "<-"))
    for S, T, gt, arrow in dirs:
        for proto in a.protocols.split(","):
            for basis in a.bases.split(","):
                t0 = time.perf_counter()
                c = match(S, T, proto, basis=basis, orientation=a.orientation)
                wall = time.perf_counter() - t0
                s = summary(geodesic_error(T, c.p2p, gt))
                row = dict(pair=f"{S.name}{arrow}{T.name}" if arrow == "->" else f"{T.name}{arrow}{S.name}", protocol=proto,
                           basis=basis, **{k: float(v) for k, v in s.items()}, wall=wall,
                           timings={k: round(v, 2) for k, v in c.timings.items()}, chosen=c.info.get("chosen"))
                rows.append(row)
                print(f"{row['pair']:>22} {proto:>8} {basis:>12}: mean {s['mean']:.4f}  @0.05 {s['at_0.05']:.1%}  "
                      f"@0.1 {s['at_0.1']:.1%}  @0.25 {s['at_0.25']:.1%}  {wall:6.1f} s  {row['timings']}", flush=True)
if a.json:
    with open(a.json, "w") as f: json.dump(rows, f, indent=1)
