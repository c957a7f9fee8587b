"""Are the maps bit for bit what they were? Hashes of the default pipeline's maps on reference pairs, recorded and checked.

usage: .venv/bin/python bench/bench_same_maps.py [--pairs wolf,faust,faust_r] [--record FILE | --check FILE]

For each pair, `fmhamil.match(source, target, cache=False)` with the default options; prints the SHA-256 of the point map
(int64 bytes, source -> target in the files' numbering) and of the final functional map C rounded to 9 decimals (float64
bytes; the last bits of C vary between runs of the same code, as the two shapes' bases run side by side or one after the
other depending on the memory free at that moment, which changes BLAS summation orders; the point maps do not). --record writes
them (with the commit) to FILE; --check compares with FILE and exits 1 on any difference, naming the pair. A refactoring
that must not change behaviour records before and checks after (bench/same_maps.json holds the record of the last
behaviour-preserving refactoring; a change that is meant to change the maps records anew, and says so in its note).

Pairs: wolf (TOSCA wolf0 -> wolf2), faust (FAUST registrations 000 -> 007), faust_r (FAUST_r tr_reg_000 -> tr_reg_011,
seams and all), read from ../shared/data (or $FMHAMIL_DATA).
"""
import argparse
import hashlib
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PAIRS = {"wolf": ("tosca/wolf0.off", "tosca/wolf2.off"), "faust": ("faust/tr_reg_000.off", "faust/tr_reg_007.off"),
         "faust_r": ("faust_r/tr_reg_000.off", "faust_r/tr_reg_011.off")}


def _match():
    "fmhamil.match (the front door), else the function of the module it lived in before."
    import importlib
    import fmhamil
    if callable(getattr(fmhamil, "match", None)): return fmhamil.match
    for mod in ("fmhamil.pipeline", "fmhamil.match"):
        try: return importlib.import_module(mod).match
        except ImportError: pass
    raise ImportError("no fmhamil.match")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pairs", default=",".join(PAIRS))
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--record"); g.add_argument("--check")
    a = ap.parse_args(argv)
    import numpy as np
    from fmhamil.mesh import find_data_dir, load_mesh
    d = find_data_dir(required=True)
    match = _match()
    out = {}
    for name in a.pairs.split(","):
        s, t = (load_mesh(d / p) for p in PAIRS[name])
        t0 = time.perf_counter()
        c = match(s, t, cache=False)
        out[name] = dict(p2p=hashlib.sha256(np.ascontiguousarray(c.p2p, np.int64).tobytes()).hexdigest(),
                         C=hashlib.sha256(np.ascontiguousarray(np.round(c.C, 9) + 0.0, np.float64).tobytes()).hexdigest())
        print(f"{name:8s} p2p {out[name]['p2p'][:16]}  C {out[name]['C'][:16]}  ({time.perf_counter() - t0:.1f} s)", flush=True)
    commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    if a.record:
        Path(a.record).write_text(json.dumps(dict(commit=commit, maps=out), indent=1) + "\n")
        print(f"recorded in {a.record} (commit {commit[:10]})")
    if a.check:
        ref = json.loads(Path(a.check).read_text())
        bad = [n for n in out if ref["maps"].get(n) != out[n]]
        print(f"against {a.check} (recorded at {ref['commit'][:10]}): " + ("identical" if not bad else f"DIFFERENT: {bad}"))
        return 1 if bad else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
