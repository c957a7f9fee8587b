"""The default pipeline between shapes of different resolution: FAUST_r / TOSCA_r pairs with the target remeshed coarser.

usage: .venv/bin/python bench/bench_resolution.py [faust_r|tosca_r|cross] [--split tuning] [--pairs 40]
                                                  [--targets none,2500,1200] [--out FILE.jsonl]

For each pair of a seeded list of one split (`fmhamil.datasets.benchmark_pairs`, as `fmhamil benchmark` draws it;
FAUST_r: half between subjects) the target is decimated to each vertex count of --targets by pymeshlab's quadric edge
collapse with the original vertices kept in place (no optimal placement), 'none' being the file as it is. The ground
truth of a remeshed target is, for each of its `.vts` rows, the vertex of the decimated mesh nearest to the row's
original vertex (so the error has a floor of about half a coarse edge). `cross` pairs the FAUST registrations
(`../shared/data/faust`, 6 890 vertices, the template's triangulation) with FAUST_r shapes (about 5 000 vertices,
remeshed) both ways, with the exact ground truth of `faust_r/sampleID.vts` (--split picks the FAUST_r shapes and the registrations: tuning 000, 007, 030).
Printed per target resolution: pairs, mean geodesic error / sqrt(target area) x 100, % of rows within 0.1, pairs
above 6 (named). The maps come from `fmhamil.match` with its defaults; bases are not cached (each remeshed target is
a new shape).
"""
import argparse
import json
import time
from pathlib import Path

import numpy as np


def decimate(V, F, n_vertices):
    "The mesh decimated to about n_vertices vertices, original vertices kept in place."
    import pymeshlab
    ms = pymeshlab.MeshSet(); ms.add_mesh(pymeshlab.Mesh(V, F))
    ms.meshing_decimation_quadric_edge_collapse(targetfacenum=2 * n_vertices, preservenormal=True,
                                                preservetopology=True, optimalplacement=False)
    m = ms.current_mesh()
    return m.vertex_matrix(), m.face_matrix()


def rows(path, n):
    "The 0-based vertex of each row of the `.vts` file `path` (or the one beside the mesh file `path`) of a mesh of n vertices, read and checked by fmhamil."
    from fmhamil.data import read_indices
    return read_indices(Path(path).with_suffix(".vts"), n)[0]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("collection", nargs="?", default="faust_r", choices=("faust_r", "tosca_r", "cross"))
    ap.add_argument("--split", default="tuning")
    ap.add_argument("--pairs", type=int, default=40)
    ap.add_argument("--targets", default="none,2500,1200")
    ap.add_argument("--out", default=None, help="also write one JSON row per pair and resolution")
    a = ap.parse_args(argv)
    from scipy.spatial import cKDTree
    import fmhamil as fm
    from fmhamil.datasets import benchmark_pairs
    from fmhamil.evaluation import geodesic_error
    from fmhamil.mesh import find_data_dir
    data = find_data_dir(required=True)
    jobs = []                                      # (name, source file, source rows, target (V, F), target rows, label)
    if a.collection == "cross":
        from bench_starts import REG_TUNING              # the registrations' tuning split
        regs = [g for g in sorted((data / "faust").glob("tr_reg_*.off")) if (g.stem[7:] in REG_TUNING) == (a.split == "tuning")]
        sid = rows(data / "faust_r" / "sampleID.vts", fm.load_mesh(regs[0]).n_vertices)   # rows of the template's vertices
        shapes = sorted({Path(q) for p in benchmark_pairs(data / "faust_r", a.split, None, 0, None) for q in (p.source, p.target)})
        per = max(1, a.pairs // (2 * len(regs)))
        step = max(1, len(shapes) // per)
        for g in regs:
            G = fm.load_mesh(g)
            for r in shapes[step // 2::step][:per]:                 # spread over the split's subjects
                R = fm.load_mesh(r)
                jobs.append((f"{g.stem}(reg)->{r.stem}", g, sid, (R.vertices, R.faces), rows(r, R.n_vertices), "reg->r"))
                jobs.append((f"{r.stem}->{g.stem}(reg)", r, rows(r, R.n_vertices), (G.vertices, G.faces), sid, "r->reg"))
    else:
        for p in benchmark_pairs(data / a.collection, a.split, a.pairs, 0, 0.5 if a.collection == "faust_r" else None):
            S, T = fm.load_mesh(p.source), fm.load_mesh(p.target)
            rs, rt = rows(p.source, S.n_vertices), rows(p.target, T.n_vertices)
            for t in a.targets.split(","):
                if t == "none":
                    jobs.append((p.name, p.source, rs, (T.vertices, T.faces), rt, "as given"))
                    continue
                V, F = decimate(T.vertices, T.faces, int(t))
                gt = cKDTree(V).query(T.vertices[rt])[1]
                jobs.append((f"{p.name}@{t}", p.source, rs, (V, F), gt, f"target {t}"))
    out = open(a.out, "a") if a.out else None
    res: dict = {}
    for name, src, rs, tgt, rt, label in jobs:
        t0 = time.perf_counter()
        r = fm.match(src, tgt, cache=False)
        e = np.asarray(geodesic_error(tgt, r.p2p[rs], rt))
        row = dict(pair=name, label=label, n_target=len(tgt[0]), mean=100 * float(e.mean()),
                   within=float(np.mean(e <= 0.1)), seconds=time.perf_counter() - t0)
        res.setdefault(label, []).append(row)
        if out: out.write(json.dumps(row) + "\n"); out.flush()
        print(f"  {name:36s} {row['n_target']:6d} v  {row['mean']:6.2f}  {100 * row['within']:5.1f} %", flush=True)
    print(f"\n{a.collection} {a.split}: the default pipeline, targets at other resolutions")
    print(f"{'target':12s} {'pairs':>5s} {'mean x100':>9s} {'<= 0.1':>7s}  pairs > 6")
    for label, rr in res.items():
        m = np.array([x["mean"] for x in rr])
        bad = [f"{x['pair']} {x['mean']:.1f}" for x in rr if x["mean"] > 6]
        print(f"{label:12s} {len(rr):5d} {m.mean():9.2f} {100 * np.mean([x['within'] for x in rr]):6.1f} %  {len(bad)} {bad}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
