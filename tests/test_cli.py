"""The command line end to end: the console script, and main([...]) on the synthetic pair written to disk.

Checks real properties: evaluate of a written map reproduces the summary match --gt stored, the ground truth
scores error 0, --txt round-trips, every bad input gives a one-line message and its exit code."""
import contextlib
import io
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fmhamil.cli import main, read_map
from fmhamil.data import synthetic_pair
from fmhamil.errors import ConvergenceError
from fmhamil.pipeline import PRESETS
from fmhamil.mesh import TriMesh, icosphere, save_mesh

EXE = str(Path(sys.executable).with_name("fmhamil"))
SUMMARY_KEYS = ("mean", "median", "at_0.05", "at_0.1", "at_0.25")


def run(*args):
    return subprocess.run([EXE, *args], capture_output=True, text=True, timeout=600)


def call(*argv):
    "main(argv) in this process: (exit code, stdout, stderr)."
    o, e = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(o), contextlib.redirect_stderr(e):
        rc = main([str(a) for a in argv])
    return rc, o.getvalue(), e.getvalue()


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    "The synthetic pair (1000 vertices, shuffled target) as .off/.ply meshes, with its ground truth as .txt and .npz."
    d = tmp_path_factory.mktemp("pair")
    pair = synthetic_pair(n_vertices=1000)
    src, tgt = save_mesh(pair.source, d / "source.off"), save_mesh(pair.target, d / "target.ply")
    np.savetxt(d / "gt.txt", pair.gt, fmt="%d")
    np.savez(d / "gt.npz", gt=pair.gt)
    return dict(dir=d, pair=pair, src=src, tgt=tgt, gt_txt=d / "gt.txt", gt_npz=d / "gt.npz")


@pytest.fixture(scope="module")
def matched(files):
    "One `match --gt --txt --json` run, shared by the tests that read its output."
    d = files["dir"]
    rc, out, err = call("match", files["src"], files["tgt"], "--gt", files["gt_txt"], "-o", d / "m.npz",
                        "--txt", d / "m.txt", "--json")
    assert rc == 0, err
    return json.loads(out)


# ---- the console script (a real subprocess) ----

def test_info_synthetic_json():
    r = run("--json", "info", "--n-vertices", "2000")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert [m["euler_characteristic"] for m in out["meshes"]] == [2, 2]
    assert all(abs(m["gauss_bonnet_chi"] - 2) < 1e-9 for m in out["meshes"])
    assert 0 < out["isometric_distortion"]["mean"] < 0.05


def test_info_wolf_pair(data_dir):
    r = run("info", str(data_dir / "tosca" / "wolf0.off"), str(data_dir / "tosca" / "wolf2.off"))
    assert r.returncode == 0, r.stderr
    assert "4344 vertices" in r.stdout and "isometric distortion" in r.stdout


def test_basis_file(data_dir, tmp_path):
    out = tmp_path / "b.npz"
    r = run("basis", str(data_dir / "tosca" / "wolf0.off"), "-k", "20", "--basis", "hamiltonian", "--mu", "1000", "-o", str(out))
    assert r.returncode == 0, r.stderr
    z = np.load(out)
    G = z["vectors"].T @ (z["mass"][:, None] * z["vectors"])
    assert z["vectors"].shape == (4344, 20) and np.abs(G - np.eye(20)).max() < 1e-9


def test_bad_input_messages(tmp_path):
    r = run("info", str(tmp_path / "missing.off"))
    assert r.returncode == 2 and "missing.off" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    bad = tmp_path / "bad.off"
    bad.write_text("OFF\n3 1 0\n0 0 0\n1 0\n")
    r = run("info", str(bad))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    r = run("info", str(tmp_path / "mesh.xyz"))
    assert r.returncode == 2 and "Traceback" not in r.stderr


def test_demo_end_to_end(tmp_path):
    r = run("--json", "demo", "--out", str(tmp_path), "--n-vertices", "1500")
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    rows = {(row["basis"], row["protocol"]): row for row in res["rows"]}
    assert set(rows) == {(b, p) for b in ("lbo", "hamiltonian") for p in ("default", "paper")}
    for (b, p), row in rows.items():
        assert 0 <= row["mean"] < (0.05 if p == "default" else 0.25) and row["label"].startswith(("LBO", "Hamiltonian"))
        if p == "default": assert row["at_0.1"] > 0.9
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["rows"][0]["mean"] == res["rows"][0]["mean"]
    for name in ("map_hamiltonian.npz", "map_lbo_paper.npz"):
        z = np.load(tmp_path / name)
        assert z["p2p"].shape == (res["n_vertices"],) and z["p2p"].dtype.kind == "i"
    for name in ("accuracy_curves.png", "error_heatmaps.png", "texture_transfer.png", "functional_maps.png"):
        png = (tmp_path / name).read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 1000, name
    html = (tmp_path / "report.html").read_text()
    assert html.count('src="data:image/png;base64,') == 4 and "Hamiltonian" in html   # self-contained


# ---- match and evaluate in process ----

def test_match_writes_map_and_summary(files, matched):
    d, pair = files["dir"], files["pair"]
    z = np.load(d / "m.npz")
    p2p = z["p2p"]
    assert p2p.shape == (pair.source.n_vertices,) and p2p.dtype == np.int64
    assert p2p.min() >= 0 and p2p.max() < pair.target.n_vertices
    stored = json.loads(str(z["summary"]))
    assert all(stored[k] == matched[k] for k in SUMMARY_KEYS)
    assert stored["ground_truth"] == str(files["gt_txt"]) and stored["protocol"] == "default"
    assert 0 <= matched["at_0.05"] <= matched["at_0.1"] <= matched["at_0.25"] <= 1
    pre = PRESETS["default"]
    assert z["C"].shape == (pre.k_final,) * 2 and z["C_init"].shape[0] == z["C_init"].shape[1] <= pre.k_final   # the default preset: the chosen start, then ZoomOut
    assert np.array_equal(np.loadtxt(d / "m.txt", dtype=np.int64), p2p)          # --txt: one index per line, same map
    assert len((d / "m.txt").read_text().split("\n")) == p2p.size + 1


@pytest.mark.parametrize("mapfile", ["m.npz", "m.txt"])
def test_evaluate_reproduces_match_summary(files, matched, mapfile):
    rc, out, err = call("evaluate", files["src"], files["tgt"], files["dir"] / mapfile, "--gt", files["gt_npz"], "--json")
    assert rc == 0, err
    ev = json.loads(out)
    assert all(ev[k] == matched[k] for k in SUMMARY_KEYS)


def test_evaluate_ground_truth_scores_zero(files):
    rc, out, err = call("--json", "evaluate", files["src"], files["tgt"], files["gt_txt"], "--gt", files["gt_npz"])
    assert rc == 0, err
    ev = json.loads(out)
    assert ev["mean"] == 0 and ev["at_0.05"] == 1 and ev["ground_truth"] == str(files["gt_npz"])


def test_evaluate_identity_default(tmp_path):
    "Without --gt: the identity when both files are one triangulation (and it says so); otherwise a message asking for --gt."
    S = icosphere(2)
    T = S.copy(vertices=S.vertices * [1.0, 1.2, 0.9])
    save_mesh(S, tmp_path / "s.obj"); save_mesh(T, tmp_path / "t.off")
    n = S.n_vertices
    np.savetxt(tmp_path / "id.txt", np.arange(n), fmt="%d")
    rc, out, err = call("evaluate", tmp_path / "s.obj", tmp_path / "t.off", tmp_path / "id.txt")
    assert rc == 0, err
    assert "identity (one triangulation)" in out and "mean error 0.0000" in out
    rng = np.random.default_rng(0)
    np.save(tmp_path / "rand.npy", rng.integers(0, n, n))
    rc, out, err = call("evaluate", tmp_path / "s.obj", tmp_path / "t.off", tmp_path / "rand.npy", "--json")
    assert rc == 0 and json.loads(out)["mean"] > 0.1 and json.loads(out)["at_0.25"] < 1
    save_mesh(icosphere(3), tmp_path / "big.off")
    np.savetxt(tmp_path / "zeros.txt", np.zeros(n, int), fmt="%d")
    rc, out, err = call("evaluate", tmp_path / "s.obj", tmp_path / "big.off", tmp_path / "zeros.txt")
    assert rc == 2 and "--gt" in err and len(err.strip().splitlines()) == 1


def test_match_options(files, tmp_path):
    "Protocol, basis, k and refinement reach match(); CMM without --mu takes the CMM weight, not the Hamiltonian's."
    rc, out, err = call("match", files["src"], files["tgt"], "-o", tmp_path / "h", "--protocol", "paper",
                        "--basis", "hamiltonian", "-k", "30", "--refine", "none", "--mu", "2000", "--json")
    assert rc == 0, err
    s = json.loads(out)
    assert (s["basis"], s["k"], s["refine"], s["mu"], s["protocol"]) == ("hamiltonian", 30, "none", 2000.0, "paper")
    assert s["out"].endswith("h.npz") and "mean" not in s                      # no --gt: no error summary
    z = np.load(tmp_path / "h.npz")
    assert z["C"].shape == (30, 30) and np.array_equal(z["C"], z["C_init"])     # refine none: C is the fit
    rc, out, err = call("match", files["src"], files["tgt"], "-o", tmp_path / "c.npz", "--basis", "cmm", "-k", "10",
                        "--k-final", "10", "--refine", "none", "--json", "--quiet")
    assert rc == 0, err
    s = json.loads(out)
    assert s["basis"] == "cmm" and s["mu"] == 1000.0 and err == ""


def test_json_and_quiet_either_side(files, matched):
    args = ("evaluate", files["src"], files["tgt"], files["dir"] / "m.npz", "--gt", files["gt_txt"])
    a = call("--json", "--quiet", *args)
    b = call(*args, "--json", "--quiet")
    assert a[0] == b[0] == 0 and json.loads(a[1]) == json.loads(b[1]) and a[2] == b[2] == ""


def test_warnings_one_line_or_quiet(tmp_path):
    "A polygon mesh loads with a warning: one 'fmhamil: warning:' line, none with --quiet."
    V = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    Q = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
    (tmp_path / "cube.off").write_text("OFF\n8 6 0\n" + "".join(f"{a} {b} {c}\n" for a, b, c in V)
                                       + "".join(f"4 {' '.join(map(str, q))}\n" for q in Q))
    rc, out, err = call("info", tmp_path / "cube.off")
    assert rc == 0 and "8 vertices" in out
    lines = [l for l in err.splitlines() if l]
    assert len(lines) == 1 and lines[0].startswith("fmhamil: warning:") and "fan-triangulated" in lines[0]
    rc, out, err = call("--quiet", "info", tmp_path / "cube.off")
    assert rc == 0 and err == ""


# ---- bad input: one line, exit code 2 (3 for a solver failure) ----

def _bad_inputs(files, d):
    n_s, n_t = files["pair"].source.n_vertices, files["pair"].target.n_vertices
    (d / "corrupt.off").write_text("OFF\n3 1 0\n0 0 0\n1 0\n")
    np.savetxt(d / "short.txt", np.arange(n_s - 1), fmt="%d")
    np.savetxt(d / "range.txt", np.r_[np.arange(n_s - 1), n_t], fmt="%d")
    np.savetxt(d / "onebased.txt", np.arange(n_s) + 1, fmt="%d")
    (d / "words.txt").write_text("one\ntwo\n")
    np.savez(d / "nop2p.npz", C=np.eye(3))
    (d / "junk.npz").write_bytes(b"not a zip file")
    (d / "map.mat").write_bytes(b"MATLAB 5.0")
    S, T, M = files["src"], files["tgt"], files["dir"] / "m.npz"
    return [
        (["match", d / "nosuch.off", T, "-o", d / "x.npz"], "nosuch.off"),                      # missing mesh
        (["match", d / "corrupt.off", T, "-o", d / "x.npz"], "not a valid .off file"),          # unreadable mesh
        (["evaluate", S, d / "mesh.xyz", M], "unknown mesh file extension"),
        (["match", S, T, "--gt", d / "short.txt", "-o", d / "x.npz"], f"but the source has {n_s} vertices"),
        (["match", S, T, "--gt", d / "range.txt", "-o", d / "x.npz"], "cannot tell whether"),
        (["evaluate", S, T, d / "short.txt"], "short.txt"),                                     # map of the wrong length
        (["evaluate", S, T, d / "range.txt"], f"0-based: 0..{n_t - 1}"),                        # map out of range
        (["evaluate", S, T, d / "onebased.txt"], "1-based"),
        (["evaluate", S, T, d / "nop2p.npz"], "none named 'p2p'"),                              # map file without p2p
        (["evaluate", S, T, d / "junk.npz"], "cannot read map indices"),
        (["evaluate", S, T, d / "words.txt"], "cannot read map indices"),
        (["evaluate", S, T, d / "nosuch.txt"], "map file not found"),
        (["evaluate", S, T, M, "--gt", d / "nosuch.txt"], "ground-truth map file not found"),
        (["evaluate", S, T, d / "map.mat"], "cannot read map indices"),
        (["match", S, T, "-o", d / "x.npz", "-k", "200", "--k-final", "150"], "k_final = 150 is smaller than k = 200"),

    ]


def test_bad_inputs_one_line_exit_2(files, matched, tmp_path):
    for argv, needle in _bad_inputs(files, tmp_path):
        rc, out, err = call(*argv)
        assert rc == 2, (argv, err)
        assert needle in err, (needle, err)
        assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
        assert not (tmp_path / "x.npz").exists()                                  # nothing written on bad input


def test_usage_errors_exit_2(files):
    for argv in (["match", files["src"], files["tgt"]],                           # -o is required
                 ["match", files["src"], files["tgt"], "-o", "x.npz", "--basis", "heat"],
                 ["evaluate", files["src"]], ["table1", "-k", "0"], ["nosuch"],
                 ["match", files["src"], files["tgt"], "-o", "x.npz", "--potential", "heat"],     # choices come from MatchOptions
                 ["match", files["src"], files["tgt"], "-o", "x.npz", "--alpha", "-1"]):
        rc, out, err = call(*argv)
        assert rc == 2 and "error:" in err and "Traceback" not in err, (argv, err)


def test_solver_failure_exit_3(files, tmp_path, monkeypatch):
    import fmhamil.pipeline
    def fail(*a, **k): raise ConvergenceError("ADMM did not converge in 2 iterations")
    monkeypatch.setattr(fmhamil.pipeline, "match", fail)
    rc, out, err = call("match", files["src"], files["tgt"], "-o", tmp_path / "x.npz")
    assert rc == 3 and "solver failed" in err and len(err.strip().splitlines()) == 1


def test_read_map_checks(files):
    n_s, n_t = files["pair"].source.n_vertices, files["pair"].target.n_vertices
    g = read_map(files["gt_npz"], n_s, n_t, "ground truth", keys=("gt", "p2p"))
    assert np.array_equal(g, files["pair"].gt) and g.dtype == np.int64
    assert np.array_equal(read_map(files["gt_txt"], n_s, n_t), g)


def test_match_choose_keeps_the_better_scoring_basis(files, tmp_path):
    "--choose runs match_best: both bases, every score in the summary, the chosen map the one of the best score; a basis option beside it is refused."
    rc, out, err = call("match", files["src"], files["tgt"], "--gt", files["gt_txt"], "-o", tmp_path / "b.npz", "--choose", "--json")
    assert rc == 0, err
    s = json.loads(out)
    scores = {c["candidate"]["basis"]: c["score"] for c in s["choice"]}
    assert set(scores) == {"lbo", "hamiltonian"} and s["basis"] == max(scores, key=scores.get)
    assert s["at_0.1"] > 0.95                                              # the synthetic pair is matched either way
    assert json.loads(str(np.load(tmp_path / "b.npz")["summary"]))["choice"] == s["choice"]
    rc, out, err = call("match", files["src"], files["tgt"], "-o", tmp_path / "x.npz", "--choose", "--basis", "hamiltonian")
    assert rc != 0 and "--choose" in err and "--basis" in err
