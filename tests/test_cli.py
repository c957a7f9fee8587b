"""The console script end to end: the embedded default, a real mesh, a basis file, bad input."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

EXE = str(Path(sys.executable).with_name("fmhamil"))


def run(*args):
    return subprocess.run([EXE, *args], capture_output=True, text=True, timeout=600)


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
    rows = {row["basis"]: row for row in res["rows"]}
    assert set(rows) == {"lbo", "hamiltonian"}
    for row in rows.values():
        assert row["at_0.1"] > 0.9 and 0 <= row["mean"] < 0.05
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["rows"][0]["mean"] == res["rows"][0]["mean"]
    z = np.load(tmp_path / "map_hamiltonian.npz")
    assert z["p2p"].shape == (res["n_vertices"],) and z["p2p"].dtype.kind == "i"
    assert (tmp_path / "accuracy_curves.png").stat().st_size > 1000
