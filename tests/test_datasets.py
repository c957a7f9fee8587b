"""The field's benchmark files as users have them: every remeshed mesh through the command line, full default matches on
remeshed pairs and on raw TOSCA david (maps in the files' numbering), row ground truth evaluated against an independent
exact geodesic computation (tvb-gdist, MMP), the ground-truth conventions and their refusals, the benchmark command."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fmhamil.data import GroundTruth, read_ground_truth
from fmhamil.datasets import benchmark_pairs, collection_pairs
from fmhamil.evaluation import geodesic_error
from fmhamil.mesh import load_mesh, prepare_mesh, total_area

EXE = str(Path(sys.executable).with_name("fmhamil"))


def run(*args, timeout=900):
    return subprocess.run([EXE, *map(str, args)], capture_output=True, text=True, timeout=timeout)


def off_counts(path):
    "(vertices, faces) from an OFF header, read independently of fmhamil."
    tok = Path(path).read_text().split()
    return int(tok[1]), int(tok[2])


def remeshed(data_dir):
    return sorted((data_dir / "faust_r").glob("*.off")) + sorted((data_dir / "tosca_r").glob("*.off"))


# ---- every mesh of the remeshed collections, as it is ----

def test_info_on_every_remeshed_mesh(data_dir):
    "`fmhamil info` (one subprocess) takes all 142 meshes of faust_r and tosca_r as they are; Gauss-Bonnet holds on each."
    files = remeshed(data_dir)
    assert len(files) == 80 + 62
    r = run("info", "--json", *files)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)["meshes"]
    assert len(out) == len(files)
    for f, m in zip(files, out):
        nv, nf = off_counts(f)
        assert (m["name"], m["n_vertices"], m["n_faces"]) == (f.stem, nv, nf)
        assert m["preparation"]["n_given"] == nv and m["preparation"]["dropped_vertices"] == 0
        assert abs(m["gauss_bonnet_chi"] - m["euler_characteristic"]) < 1e-6, m["name"]
    seams = [m for m in out if m["preparation"]["coincident_vertices"]]
    assert seams and all(m["name"].startswith("tr_reg_") for m in seams)      # FAUST_r's touching sheets, kept apart


def _pair_files(data_dir):
    return [(data_dir / "faust_r" / "tr_reg_003.off", data_dir / "faust_r" / "tr_reg_018.off"),   # seams on both sides
            (data_dir / "tosca_r" / "victoria10.off", data_dir / "tosca_r" / "victoria2.off"),  # boundaries
            (data_dir / "tosca_r" / "dog1.off", data_dir / "tosca_r" / "dog5.off")]


@pytest.mark.parametrize("k", range(3))
def test_default_match_on_remeshed_pairs(data_dir, tmp_path, k):
    "The full default `fmhamil match --gt auto`: one entry per source vertex of the file, indices of the target file, rows evaluated; `evaluate` agrees."
    src, tgt = _pair_files(data_dir)[k]
    (ns, _), (nt, _) = off_counts(src), off_counts(tgt)
    r = run("match", src, tgt, "-o", tmp_path / "m.npz", "--txt", tmp_path / "m.txt", "--gt", "auto", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    p2p = np.loadtxt(tmp_path / "m.txt", dtype=np.int64)
    assert p2p.shape == (ns,) and p2p.min() >= 0 and p2p.max() < nt
    with np.load(tmp_path / "m.npz") as z: assert np.array_equal(z["p2p"], p2p)
    assert out["n_rows"] == 5000 and out["ground_truth_used"] == f"rows {src.stem}.vts <-> {tgt.stem}.vts"
    assert 0 <= out["at_0.05"] <= out["at_0.1"] <= out["at_0.25"] <= 1 and out["mean"] < 0.25
    assert out["source_mesh"]["n_given"] == ns and out["target_mesh"]["n_given"] == nt
    e = run("evaluate", src, tgt, tmp_path / "m.txt", "--json")             # --gt auto is the default there
    assert e.returncode == 0, e.stderr
    assert all(np.isclose(json.loads(e.stdout)[m], out[m], rtol=1e-12) for m in ("mean", "median", "at_0.1"))


def test_default_match_on_raw_david(data_dir, tmp_path):
    "TOSCA's david as written (a reversed patch of 1612 faces): matched without complaint, reported, in the file's numbering."
    src, tgt = data_dir / "tosca" / "david0.off", data_dir / "tosca" / "david1.off"
    r = run("match", src, tgt, "-o", tmp_path / "d.npz", "--gt", "auto", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["source_mesh"]["flipped_faces"] == 1612 and out["target_mesh"]["flipped_faces"] == 1612
    assert out["ground_truth_used"].startswith("identity") and out["n_rows"] == 52565
    assert out["at_0.1"] > 0.99                                              # the regression bar of the reference pair
    with np.load(tmp_path / "d.npz") as z: p2p = z["p2p"]
    assert p2p.shape == (52565,) and p2p.max() < 52565
    strict = run("match", src, tgt, "-o", tmp_path / "s.npz", "--strict")
    assert strict.returncode == 2 and "not consistently oriented" in strict.stderr and len(strict.stderr.strip().splitlines()) == 1


# ---- evaluation at rows ----

@pytest.mark.parametrize("pair", [("tr_reg_000", "tr_reg_011"), ("tr_reg_043", "tr_reg_067")])
def test_row_errors_agree_with_exact_geodesics(data_dir, pair):
    "geodesic_error at .vts rows against tvb-gdist's exact (MMP) distances: mean within 1 %, 95 % of rows within 2 %."
    gdist = pytest.importorskip("gdist") if not __import__("os").environ.get("CI") else __import__("gdist")
    a, b = (data_dir / "faust_r" / f"{n}.off" for n in pair)
    S, T = load_mesh(a), load_mesh(b)
    g = read_ground_truth("auto", S, T, source_path=a, target_path=b)
    rng = np.random.default_rng(1)
    p2p = rng.integers(0, T.n_vertices, S.n_vertices)                       # far errors ...
    near = rng.random(g.n_rows) < 0.5
    p2p[g.source_rows[near]] = T.faces[rng.integers(0, T.n_faces, near.sum()), 0]   # ... and many short ones
    rows = rng.choice(g.n_rows, 40, replace=False)
    ours = geodesic_error(T, p2p, (g.source_rows[rows], g.target_rows[rows]))
    V, F = T.vertices, T.faces.astype(np.int32)
    exact = np.array([gdist.compute_gdist(V, F, np.array([p2p[g.source_rows[k]]], np.int32),
                                          np.array([g.target_rows[k]], np.int32))[0] for k in rows]) / np.sqrt(total_area(T))
    assert abs(ours.mean() - exact.mean()) <= 0.01 * exact.mean(), (ours.mean(), exact.mean())
    pos = exact > 0
    assert np.array_equal(pos, ours > 0)
    assert np.quantile(np.abs(ours[pos] - exact[pos]) / exact[pos], 0.95) <= 0.02


def test_rows_follow_the_vertices_when_the_target_is_shuffled(data_dir):
    "Renumbering the target (and its row file with it) leaves every row error unchanged; the ground truth's own images score 0."
    from fmhamil.data import permute_vertices
    a, b = data_dir / "faust_r" / "tr_reg_001.off", data_dir / "faust_r" / "tr_reg_017.off"
    S, T = load_mesh(a), load_mesh(b)
    g = read_ground_truth("auto", S, T, source_path=a, target_path=b)
    p2p = np.random.default_rng(2).integers(0, T.n_vertices, S.n_vertices)
    p2p[g.source_rows] = g.target_rows                                      # rows sharing a source vertex: the last wins
    e = geodesic_error(T, p2p, g)
    hit = p2p[g.source_rows] == g.target_rows
    assert (e[hit] == 0).all() and (e[~hit] > 0).all() and hit.mean() > 0.5
    perm = np.random.default_rng(3).permutation(T.n_vertices)
    inv = np.argsort(perm)                                                  # old vertex i is new vertex inv[i]
    Tp = permute_vertices(T, perm)
    ep = geodesic_error(Tp, inv[p2p], GroundTruth(g.source_rows, inv[g.target_rows], S.n_vertices, T.n_vertices))
    assert np.allclose(ep, e, rtol=1e-9, atol=1e-12)


# ---- conventions and refusals ----

def test_ground_truth_conventions_on_the_command_line(data_dir, tmp_path):
    "Dense maps 0- or 1-based, row files, identity: the same map scores the same; a 1-based file read as 0-based is refused."
    a, b = data_dir / "faust" / "tr_reg_000.off", data_dir / "faust" / "tr_reg_007.off"   # one triangulation
    n = off_counts(a)[0]
    p2p = np.random.default_rng(4).integers(0, n, n)
    np.savetxt(tmp_path / "map.txt", p2p, fmt="%d")
    np.savetxt(tmp_path / "gt0.txt", np.arange(n), fmt="%d"); np.savetxt(tmp_path / "gt1.txt", np.arange(n) + 1, fmt="%d")
    rows = np.random.default_rng(5).choice(n, 300, replace=False)
    np.savetxt(tmp_path / "a.vts", rows + 1, fmt="%d"); np.savetxt(tmp_path / "b.vts", rows + 1, fmt="%d")
    res = {}
    for name, gt in [("auto", []), ("identity", ["--gt", "identity"]), ("0", ["--gt", tmp_path / "gt0.txt"]),
                     ("1", ["--gt", tmp_path / "gt1.txt"]), ("rows", ["--gt", tmp_path / "a.vts", tmp_path / "b.vts"])]:
        r = run("evaluate", a, b, tmp_path / "map.txt", *gt, "--json")
        assert r.returncode == 0, (name, r.stderr)
        res[name] = json.loads(r.stdout)
    assert res["auto"]["ground_truth_used"].startswith("identity (one triangulation")
    assert len({round(res[k]["mean"], 12) for k in ("auto", "identity", "0", "1")}) == 1 and res["rows"]["n_rows"] == 300
    assert abs(res["rows"]["mean"] - res["0"]["mean"]) < 0.05                # 300 of the same rows
    r = run("evaluate", a, b, tmp_path / "map.txt", "--gt", tmp_path / "gt1.txt", "--gt-base", "0")
    assert r.returncode == 2 and "is 1-based; pass base=1 (--gt-base 1)" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = run("match", data_dir / "faust_r" / "tr_reg_000.off", data_dir / "faust_r" / "tr_reg_011.off", "-o", tmp_path / "x.npz",
            "--gt", "identity")
    assert r.returncode == 2 and "equal vertex counts" in r.stderr                # 4999 and 5000 vertices: no identity


def test_bad_row_files_exit_2_with_one_line(data_dir, tmp_path):
    fr = data_dir / "faust_r"
    S, T, A, B = fr / "tr_reg_000.off", fr / "tr_reg_011.off", fr / "tr_reg_000.vts", fr / "tr_reg_011.vts"
    np.savetxt(tmp_path / "short.vts", np.loadtxt(B, dtype=int)[:-3], fmt="%d")
    np.savetxt(tmp_path / "range.vts", np.r_[np.loadtxt(B, dtype=int)[:-1], 6000], fmt="%d")
    np.savetxt(tmp_path / "zero.vts", np.r_[np.loadtxt(B, dtype=int)[:-1], 0], fmt="%d")
    np.savetxt(tmp_path / "m.txt", np.zeros(4999, int), fmt="%d")
    np.savetxt(tmp_path / "wrong.txt", np.zeros(100, int), fmt="%d")
    cases = [(["evaluate", S, T, tmp_path / "m.txt", "--gt", A, tmp_path / "short.vts"], "mismatched row files"),
             (["evaluate", S, T, tmp_path / "m.txt", "--gt", A, tmp_path / "range.vts"], "is it the file of another mesh"),
             (["evaluate", S, T, tmp_path / "m.txt", "--gt", A, tmp_path / "zero.vts"], "1-based: 1..5000"),
             (["evaluate", S, T, tmp_path / "m.txt", "--gt", A], "row ground truth needs two files"),
             (["evaluate", S, T, tmp_path / "m.txt", "--gt", A, B, A], "got 3 values"),
             (["evaluate", S, T, tmp_path / "wrong.txt", "--gt", A, B], "has 100 entries but the source has 4999"),
             (["evaluate", S, T, tmp_path / "m.txt", "--gt", tmp_path / "wrong.txt"], "has 100 entries but the source has 4999"),
             (["evaluate", S, T, tmp_path / "m.txt"] , None)]
    for argv, needle in cases:
        r = run(*argv)
        if needle is None: assert r.returncode == 0, r.stderr; continue     # rows found beside the meshes
        assert r.returncode == 2 and needle in r.stderr, (argv, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


# ---- collections and the benchmark command ----

def test_benchmark_command(data_dir, tmp_path):
    "`fmhamil benchmark tosca_r`: seeded pairs of the report split with their rows, per-pair and total figures, files written."
    r = run("benchmark", "tosca_r", "--pairs", "2", "--seed", "3", "--k-final", "60", "--out", tmp_path, "--workers", "2", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    expect = [p.name for p in benchmark_pairs(data_dir / "tosca_r", "report", 2, 3)]
    assert [row["pair"] for row in out["rows"]] == expect and out["computed"] == 2
    t = out["totals"]["lbo"]
    assert t["pairs"] == 2 and np.isclose(t["mean_x100"], 100 * np.mean([row["mean"] for row in out["rows"]]))
    assert {Path(f).name for f in out["files"]} == {"results.csv", "benchmark.json", "accuracy.png"}
    assert all(Path(f).stat().st_size > 0 for f in out["files"])
    txt = run("benchmark", "tosca_r", "--pairs", "2", "--seed", "3", "--k-final", "60", "--out", tmp_path, "--quiet")
    assert txt.returncode == 0 and "already finished" in txt.stdout and "mean x100" in txt.stdout


def test_faust_r_benchmark_lists(data_dir):
    "The tuning and report lists of FAUST_r never share a subject; at least half of each list is inter-subject."
    tune = benchmark_pairs(data_dir / "faust_r", "tuning", 100, 0)
    rep = benchmark_pairs(data_dir / "faust_r", "report", 100, 0)
    sub = lambda p: int(Path(p).stem[-3:]) // 10
    assert {sub(p.source) for p in tune} | {sub(p.target) for p in tune} == {0, 1, 2, 3}
    assert {sub(p.source) for p in rep} | {sub(p.target) for p in rep} == {4, 5, 6, 7}
    for lst in (tune, rep):
        assert len(lst) == 100 and sum(sub(p.source) != sub(p.target) for p in lst) >= 50
    assert len(collection_pairs(data_dir / "tosca_r", "intra-class")) == sum(
        k * (k - 1) for k in (11, 9, 7, 20, 12, 3))                          # cats, dogs, davids, michaels, victorias, wolves
