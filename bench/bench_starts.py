"""Variants of `fmhamil.match` on a split of a collection, with each shape's LBO basis cached on disk (the issue on accuracy).

    python bench/bench_starts.py faust_r --split tuning --pairs 30 --name multi
    python bench/bench_starts.py faust_r --split tuning --pairs 30 --name fit start=fit
    python bench/bench_starts.py tosca_r --split report --pairs all --name multi
    python bench/bench_starts.py faust --split tuning --name multi      # FAUST registrations: 000<->030, 007<->030
    python bench/bench_starts.py faust --split all --name multi         # every ordered pair of different subjects
    python bench/bench_starts.py reg --name multi                       # wolf0->wolf2, david0->david1, FAUST 000->007

Trailing key=value pairs are MatchOptions overrides; with another basis (basis=hamiltonian beta=1, basis=hybrid
share=0.33, ...) each shape's basis of that kind is cached too and the descriptors still come from its LBO basis,
as `match` computes them; potential=adaptive runs `match` on the meshes (its rounds need the maps both ways).
Every row also holds `pair_score`, the ground-truth-free score of the map in the LBO basis that `match_best`
compares (bench/bench_hamiltonian.py reads it for the per-pair choice); --save-maps keeps each map (.npy). The lists are those of `fmhamil benchmark` (benchmark_pairs,
seed 0; TOSCA_r: every intra-class pair of the split). Per pair and in total: mean error / sqrt(area) x100, % of rows
within 0.1, the chosen start, seconds of `match` with the bases given (the bases are per-shape work, cached under
--cache). Rows go to OUT/NAME_COLLECTION_SPLIT.jsonl (resumed); with --pyfm CSV (bench_pyfm_lists.py's output),
the same pairs are compared with pyFM's README recipe.
"""
import argparse, ast, csv, json, time, warnings
from pathlib import Path

import numpy as np

import fmhamil
from fmhamil.basis import lbo_basis
from fmhamil.descriptor import descriptors
from fmhamil.pipeline import MatchOptions, pair_score
from fmhamil.registry import compute_basis
from fmhamil.data import read_ground_truth
from fmhamil.datasets import benchmark_pairs
from fmhamil.evaluation import geodesic_error
from fmhamil.mesh import find_data_dir, load_mesh, prepare_mesh


REG_TUNING = {"000", "007", "030"}     # the FAUST registrations' tuning shapes (the rest: report)


def pair_list(data, coll, split, n):
    if coll == "reg":
        return [(data / "tosca" / "wolf0.off", data / "tosca" / "wolf2.off", "identity"),
                (data / "tosca" / "david0.off", data / "tosca" / "david1.off", "identity"),
                (data / "faust" / "tr_reg_000.off", data / "faust" / "tr_reg_007.off", "identity")]
    if coll == "faust":                                   # registrations: one triangulation, identity ground truth
        f = lambda a: data / "faust" / f"tr_reg_{a}.off"
        if split == "tuning":
            return [(f(a), f(b), "identity") for a, b in (("000", "030"), ("030", "000"), ("007", "030"), ("030", "007"))]
        names = sorted(p.stem[7:] for p in (data / "faust").glob("tr_reg_*.off"))
        names = [a for a in names if (a not in REG_TUNING) == (split == "report")] if split in ("tuning", "report") else names
        return [(f(a), f(b), "identity") for a in names for b in names if int(a) // 10 != int(b) // 10]
    inter = None if coll == "tosca_r" else 0.5
    return [(p.source, p.target, p.gt) for p in benchmark_pairs(data / coll, split, n, 0, inter)]


def load_pair(s, t, gt, cache, kf:int, o:MatchOptions):
    "(S, T) as read, (Ps, Pt) prepared, their LBO bases (200 functions cached, kf kept), the descriptors of `o`, the ground truth."
    S, T = load_mesh(s), load_mesh(t)
    Ps, Pt = prepare_mesh(S), prepare_mesh(T)
    Ls, Lt = (lbo_basis(P.mesh, 200, cache=cache).truncate(kf) for P in (Ps, Pt))
    F = tuple(descriptors(L, o.descriptors, o.n_descr, n_keep=o.n_keep) for L in (Ls, Lt))
    G = read_ground_truth(gt if isinstance(gt, str) else list(gt), S, T, source_path=s, target_path=t)
    return S, T, Ps, Pt, Ls, Lt, F, G


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("collection", choices=("faust_r", "tosca_r", "faust", "reg"))
    ap.add_argument("--split", default="report")
    ap.add_argument("--pairs", default="all")
    ap.add_argument("--name", default="default")
    ap.add_argument("--out", default="bench_starts_out")
    ap.add_argument("--cache", default="bench_starts_out/bases")
    ap.add_argument("--pyfm", help="pyfm.csv of bench_pyfm_lists.py on the same list")
    ap.add_argument("--save-maps", action="store_true", help="keep each map as OUT/maps/NAME_COLLECTION_PAIR.npy")
    ap.add_argument("options", nargs="*", help="key=value MatchOptions overrides")
    a = ap.parse_intermixed_args()       # options may follow the flags, as in the examples above
    over = {}
    for kv in a.options:
        k, v = kv.split("=", 1)
        try: over[k] = ast.literal_eval(v)
        except (ValueError, SyntaxError): over[k] = v
    data = find_data_dir(required=True)
    out = Path(a.out); out.mkdir(parents=True, exist_ok=True); cache = Path(a.cache); cache.mkdir(parents=True, exist_ok=True)
    path = out / f"{a.name}_{a.collection}_{a.split}.jsonl"
    rows = [json.loads(l) for l in path.open()] if path.exists() else []
    done = {r["pair"] for r in rows}
    kf = max(over.get("k_final", 150), 60)
    o = MatchOptions(**over)
    adaptive = o.potential == "adaptive"
    if a.save_maps: (out / "maps").mkdir(exist_ok=True)
    for s, t, gt in pair_list(data, a.collection, a.split, None if a.pairs == "all" else int(a.pairs)):
        name = f"{Path(s).stem}->{Path(t).stem}"
        if name in done: continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            S, T, Ps, Pt, Ls, Lt, F, G = load_pair(s, t, gt, cache, kf, o)
            if o.basis == "lbo" or adaptive: Bs, Bt = Ls, Lt
            else: Bs, Bt = (compute_basis(P.mesh, o.basis, kf, cache=cache, **o.basis_settings) for P in (Ps, Pt))
            t0 = time.perf_counter()
            if adaptive: c = fmhamil.match(Ps.mesh, Pt.mesh, descriptors=F, cache=cache, **over)
            else: c = fmhamil.match(Ps.mesh, Pt.mesh, basis_source=Bs, basis_target=Bt, descriptors=F, cache=False, **over)
            dt = time.perf_counter() - t0
            e = geodesic_error(T, Pt.to_given(c.p2p[Ps.index]), G)
            score = pair_score(Ps.mesh, Pt.mesh, c.p2p, bases=(Ls, Lt))
        if a.save_maps: np.save(out / "maps" / f"{a.name}_{a.collection}_{name}.npy", c.p2p)
        r = dict(pair=name, mean=100 * float(e.mean()), acc=100 * float((e <= 0.1).mean()), sec=dt, chosen=c.info.get("chosen"),
                 pair_score=score)
        rows.append(r)
        with path.open("a") as f: f.write(json.dumps(r) + "\n")
        print(f"  {a.name:<12} {name:<26} mean {r['mean']:6.2f}  within 0.1 {r['acc']:5.1f} %  {dt:5.2f} s  {r['chosen']}", flush=True)
    m = np.array([r["mean"] for r in rows]); acc = np.array([r["acc"] for r in rows])
    w = int(np.argmax(m))
    print(f"== {a.name} {a.collection}/{a.split}: {len(rows)} pairs, mean x100 {m.mean():.2f}, median {np.median(m):.2f}, "
          f"within 0.1 {acc.mean():.1f} % (lowest {acc.min():.1f} %), worst {m[w]:.2f} ({rows[w]['pair']}), above 6: {(m > 6).sum()}, "
          f"{np.mean([r['sec'] for r in rows]):.1f} s/pair")
    if a.pyfm:
        py = {r["pair"]: r for r in csv.DictReader(open(a.pyfm))}
        ks = [r["pair"] for r in rows if r["pair"] in py]
        P = np.array([100 * float(py[k]["mean"]) for k in ks]); N = np.array([r["mean"] for r in rows if r["pair"] in py])
        Pa = np.array([100 * float(py[k]["at_0.1"]) for k in ks])
        print(f"   pyFM README on the same {len(ks)} pairs: mean x100 {P.mean():.2f}, within 0.1 {Pa.mean():.1f} %, "
              f"worst {P.max():.2f}, above 6: {(P > 6).sum()}; {a.name} more accurate on {(N < P).sum()} of {len(ks)}")


if __name__ == "__main__":
    main()
