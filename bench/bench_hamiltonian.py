"""The Hamiltonian study's table (issue 18): bases side by side on the lists of bench_starts.py, and the per-pair choice.

    python bench/bench_starts.py faust_r --split tuning --pairs 30 --name lbo
    python bench/bench_starts.py faust_r --split tuning --pairs 30 --name ham_paper basis=hamiltonian mu=5000
    python bench/bench_starts.py faust_r --split tuning --pairs 30 --name hyb basis=hybrid beta=3 share=0.33
    python bench/bench_hamiltonian.py --lists faust_r_tuning --runs lbo,ham_paper,hyb --choice lbo+ham_paper

Reads OUT/NAME_LIST.jsonl of each run (rows: pair, mean error / sqrt(area) x100, % within 0.1, seconds, pair_score)
and prints one markdown row per run and list: mean x100, median, % within 0.1, worst pair, pairs above 6, seconds per
pair (match with the bases given), and on how many pairs it is more / less accurate than the first run by more than
0.5 (and by any margin: the majority rule of the issue). A --choice A+B row (or A+B+C...) takes, pair by pair, the map of the largest pair_score (what `fmhamil.match_best` does) and
says how often that was the most accurate where they differ by more than 0.5; the oracle row takes the
more accurate one (it needs the ground truth: a bound, not a method).

--rescore recomputes every row's pair_score with the installed fmhamil from the saved maps (bench_starts.py --save-maps:
MAPS/NAME_COLLECTION_PAIR.npy, default OUT/maps), for rows recorded before the score changed; the scores are kept in
OUT/NAME_LIST.scores.json.

    python bench/bench_hamiltonian.py --lists faust_r_report --runs lbo,ham_paper --choice lbo+ham_paper --rescore
"""
import argparse, json, warnings
from pathlib import Path

import numpy as np

DIFF = 0.5          # pairs whose errors x100 differ by less than this count as ties


def load(out, name, lst):
    p = Path(out) / f"{name}_{lst}.jsonl"
    if not p.exists(): return None
    rows = [json.loads(l) for l in p.open()]
    for r in rows: r.setdefault("pair_score", r.get("lscore"))      # the scratch runner's name for it
    return {r["pair"]: r for r in rows}


def rescore(out, maps, cache, name, lst, rows):
    "pair_score of each row's saved map (installed fmhamil), cached in OUT/NAME_LIST.scores.json; None where no map was saved."
    from fmhamil.basis import lbo_basis
    from fmhamil.mesh import find_data_dir, load_mesh, prepare_mesh
    from fmhamil.pipeline import pair_score
    coll = lst.rsplit("_", 1)[0]
    store = Path(out) / f"{name}_{lst}.scores.json"
    have = json.loads(store.read_text()) if store.exists() else {}
    data = find_data_dir(required=True)
    for p, r in rows.items():
        if p not in have:
            f = Path(maps) / f"{name}_{coll}_{p}.npy"
            if not f.exists(): have[p] = None; continue
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                Ps, Pt = (prepare_mesh(load_mesh(data / coll / f"{x}.off")) for x in p.split("->"))
                L = tuple(lbo_basis(P.mesh, 200, cache=cache).truncate(150) for P in (Ps, Pt))
                have[p] = pair_score(Ps.mesh, Pt.mesh, np.load(f), bases=L)
            store.write_text(json.dumps(have))
        r["pair_score"] = have[p]
    return rows


def row(lst, label, rows, ref=None):
    m = np.array([r["mean"] for r in rows]); acc = np.array([r["acc"] for r in rows])
    w = int(np.argmax(m))
    vs = ""
    if ref is not None:
        d = m - np.array([r["mean"] for r in ref])
        vs = f"{(d < -DIFF).sum()} / {(d > DIFF).sum()} ({(d < 0).sum()} / {(d > 0).sum()})"
    return (f"| {lst} ({len(rows)} pairs) | {label} | {m.mean():.2f} | {np.median(m):.2f} | {acc.mean():.1f} % | "
            f"{m[w]:.2f} ({rows[w]['pair']}) | {(m > 6).sum()} | {np.mean([r['sec'] for r in rows]):.1f} | {vs} |")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="bench_starts_out")
    ap.add_argument("--lists", required=True, help="comma-separated COLLECTION_SPLIT, e.g. faust_r_tuning,tosca_r_tuning")
    ap.add_argument("--runs", required=True, help="comma-separated run names (the first is the reference)")
    ap.add_argument("--choice", action="append", default=[], help="A+B[+C...]: the per-pair choice among runs by pair_score")
    ap.add_argument("--rescore", action="store_true", help="recompute pair_score from the saved maps (see above)")
    ap.add_argument("--maps", help="folder of the saved maps (default OUT/maps)")
    ap.add_argument("--cache", default="bench_starts_out/bases", help="basis cache (as bench_starts.py's)")
    a = ap.parse_args()
    runs = a.runs.split(",")
    print("| list | variant | mean x100 | median | within 0.1 | worst pair | > 6 | s / pair | better / worse than " + runs[0]
          + " by > 0.5 (by any margin) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for lst in a.lists.split(","):
        res = {n: load(a.out, n, lst) for n in runs}
        for c in a.choice:
            for n in c.split("+"): res.setdefault(n, load(a.out, n, lst))
        have = [n for n, r in res.items() if r is not None]
        if a.rescore:
            for n in have: res[n] = rescore(a.out, a.maps or Path(a.out) / "maps", a.cache, n, lst, res[n])
        pairs = sorted(set.intersection(*(set(res[n]) for n in have)))
        if not pairs: continue
        ref = [res[runs[0]][p] for p in pairs] if res.get(runs[0]) else None
        for n in runs:
            if res[n] is not None: print(row(lst, n, [res[n][p] for p in pairs], ref if n != runs[0] else None))
        for c in a.choice:
            names = c.split("+")
            if any(res.get(n) is None for n in names): continue
            if any(res[n][p]["pair_score"] is None for n in names for p in pairs): continue      # a run without scores
            chosen, oracle, right, differ = [], [], 0, 0
            for p in pairs:
                rs = [res[n][p] for n in names]                   # the first of equal scores wins, as in match_best
                pick = max(rs, key=lambda r: r["pair_score"])
                sec = sum(r["sec"] for r in rs)
                chosen.append(dict(pick, sec=sec)); oracle.append(dict(min(rs, key=lambda r: r["mean"]), sec=sec))
                ms = [r["mean"] for r in rs]
                if max(ms) - min(ms) > DIFF:
                    differ += 1
                    right += pick["mean"] == min(ms)
            label = " / ".join(names)
            print(row(lst, f"choice {label} by pair_score (best on {right} of {differ} that differ)", chosen, ref))
            print(row(lst, f"oracle {label} (ground truth: a bound)", oracle, ref))


if __name__ == "__main__":
    main()
