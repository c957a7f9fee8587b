"""How far the default's maps are from what a functional map of their size can hold (issue 17's diagnosis).

    python bench/bench_ceiling.py tosca_r --split tuning --stride 8
    python bench/bench_ceiling.py faust_r --split tuning --stride 12 --pairs 22

For every `stride`-th pair of a split (the first --pairs of them, default all) (the lists of `bench_starts.py`, LBO bases of 200 functions cached under
--cache), the mean geodesic error / sqrt(target area) x100 of:
  default     `fmhamil.match` as it is (150 functions at the end);
  exact       the default's own 60-function start grown to 150 by exact ZoomOut (every vertex, steps of 5);
  truth       the ground truth's functional map at 150 functions (the least-squares fit to the ground-truth rows,
              weighted by the source's vertex areas), converted to a point map as the default converts its own;
  truthK      exact ZoomOut to 150 from the leading K x K block of that map (K = 30, 60, 100).
`truth` is the ceiling of a 150-function map and its conversion; `truth30` / `truth60` say what ZoomOut makes of a
start that is right in its low frequencies. Rows go to OUT/ceiling_COLLECTION_SPLIT.jsonl (resumed).
"""
import argparse, json, warnings
from pathlib import Path

import numpy as np

import fmhamil
from fmhamil.evaluation import geodesic_error
from fmhamil.mesh import find_data_dir
from fmhamil.pipeline import MatchOptions
from fmhamil.pointmap import fmap_to_p2p, zoomout

from bench_starts import load_pair, pair_list

BLOCKS = (30, 60, 100)


def truth_fmap(Bs, Bt, source_rows, target_rows, k:int) -> np.ndarray:
    "C (k, k) with Φ_s[rows] Cᵀ ≈ Φ_t[target rows] in the least-squares sense, rows weighted by the source vertex areas."
    w = np.sqrt(Bs.mass[source_rows])[:, None]
    X, Y = w * Bs.vectors[source_rows, :k], w * Bt.vectors[target_rows, :k]
    return np.linalg.lstsq(X, Y, rcond=None)[0].T


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("collection", choices=("faust_r", "tosca_r"))
    ap.add_argument("--split", default="tuning")
    ap.add_argument("--stride", type=int, default=8)
    ap.add_argument("--pairs", type=int, default=None, help="at most this many of the strided pairs")
    ap.add_argument("--out", default="bench_starts_out")
    ap.add_argument("--cache", default="bench_starts_out/bases")
    a = ap.parse_args()
    data = find_data_dir(required=True)
    out = Path(a.out); out.mkdir(parents=True, exist_ok=True)
    path = out / f"ceiling_{a.collection}_{a.split}.jsonl"
    rows = [json.loads(l) for l in path.open()] if path.exists() else []
    done = {r["pair"] for r in rows}
    o = MatchOptions(); kf = o.k_final
    for s, t, gt in pair_list(data, a.collection, a.split, None)[::a.stride][:a.pairs]:
        name = f"{Path(s).stem}->{Path(t).stem}"
        if name in done: continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            S, T, Ps, Pt, Ls, Lt, F, G = load_pair(s, t, gt, a.cache, kf, o)
            err = lambda p2p: round(100 * float(geodesic_error(T, Pt.to_given(p2p[Ps.index]), G).mean()), 3)
            c = fmhamil.match(Ps.mesh, Pt.mesh, basis_source=Ls, basis_target=Lt, descriptors=F, cache=False)
            r = dict(pair=name, default=err(c.p2p))
            r["exact"] = err(zoomout(c.C_init, Ls, Lt, kf, step=o.step, samples=None)[1])
            Cg = truth_fmap(Ls, Lt, Ps.from_given(G.source_rows), Pt.from_given(G.target_rows), kf)
            r["truth"] = err(fmap_to_p2p(Cg, Ls, Lt))
            for k in BLOCKS: r[f"truth{k}"] = err(zoomout(Cg[:k, :k], Ls, Lt, kf, step=o.step, samples=None)[1])
        rows.append(r)
        with path.open("a") as f: f.write(json.dumps(r) + "\n")
        print("  " + "  ".join(f"{k} {v}" for k, v in r.items()), flush=True)
    keys = [k for k in rows[0] if k != "pair"]
    print(f"== {a.collection}/{a.split}, every {a.stride}th pair: {len(rows)} pairs; mean x100 " +
          ", ".join(f"{k} {np.mean([r[k] for r in rows]):.3f}" for k in keys))


if __name__ == "__main__":
    main()
