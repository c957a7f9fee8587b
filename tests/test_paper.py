"""Table 1: the runner on the synthetic pair (fast), its JSON and figures, the CLI front end, the paper's numbers."""
import contextlib
import io
import json
import re
from pathlib import Path

import numpy as np
import pytest

from fmhamil.cli import main
from fmhamil.errors import OptionError
from fmhamil.evaluation import THRESHOLDS
from fmhamil.paper import PAPER_TABLE1, TABLE_BASES, TABLE_PROTOCOLS, estimate_seconds, table1

PAPER = Path(__file__).resolve().parents[2] / "shared" / "paper" / "detail-preserving-correspondence.txt"


def call(*argv):
    o, e = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(o), contextlib.redirect_stderr(e):
        rc = main([str(a) for a in argv])
    return rc, o.getvalue(), e.getvalue()


def test_cli_table1_synthetic(tmp_path):
    "fmhamil table1 on the synthetic pair: the table on stdout, the JSON file, the figures, the progress lines."
    rc, out, err = call("table1", "--pairs", "synthetic", "--n-vertices", "800", "-k", "20", "--skip-cmm",
                        "--out", tmp_path / "out", "--json", tmp_path / "t1.json")
    assert rc == 0, err
    assert "Table 1" in out and "protocol 'paper'" in out and "protocol 'default'" in out and "CMM" not in out
    d = json.loads((tmp_path / "t1.json").read_text())
    assert {k: v for k, v in d.items() if k != "files"} == json.loads((tmp_path / "out" / "table1.json").read_text())
    assert str(tmp_path / "t1.json") in d["files"]
    rows = d["rows"]
    assert {(r["protocol"], r["basis"]) for r in rows} == {(q, b) for q in TABLE_PROTOCOLS for b in ("lbo", "hamiltonian")}
    for r in rows:
        assert r["pair"] == "synthetic" and r["k"] == 20 and r["paper_at_0_1"] is None
        assert 0 <= r["at_0.05"] <= r["at_0.1"] <= r["at_0.25"] <= 1 and r["mean"] >= 0
        cur = d["curves"][f"synthetic/{r['protocol']}/{r['basis']}"]
        assert len(cur) == len(d["thresholds"]) and np.all(np.diff(cur) >= 0)
        assert np.isclose(cur[int(np.searchsorted(d["thresholds"], 0.1))], r["at_0.1"])
    assert d["meta"]["threshold"] == 0.1 and "sqrt(target area)" in d["meta"]["normalization"]
    assert d["meta"]["total_seconds"] > 0 and d["meta"]["estimated_seconds"] > 0
    for name in ("fig5_accuracy_synthetic_paper.png", "fig4_fmaps_synthetic_default.png"):
        assert (tmp_path / "out" / name).read_bytes()[:4] == b"\x89PNG"
    assert "[4/4]" in err and "done in" in err                                        # progress lines on stderr


def test_cli_table1_json_stdout_and_quiet(tmp_path):
    rc, out, err = call("table1", "--pairs", "synthetic", "--n-vertices", "800", "-k", "12", "--skip-cmm",
                        "--protocols", "paper", "--out", tmp_path, "--json", "--quiet")
    assert rc == 0 and err == ""
    d = json.loads(out)                                                               # stdout is JSON only
    assert [r["basis"] for r in d["rows"]] == ["lbo", "hamiltonian"] and d["meta"]["protocols"] == ["paper"]


def test_table1_with_cmm_rows():
    "All three bases, in the paper's order; each row's curve and maps; CMM rows carry the CMM weight."
    res = table1(["synthetic"], k=10, n_vertices=600, protocols=["paper"], quiet=True)
    assert [r["basis"] for r in res.rows] == list(TABLE_BASES)
    cmm = res.row("synthetic", "paper", "cmm")
    assert cmm["mu"] == 1000.0 and res.row("synthetic", "paper", "hamiltonian")["mu"] == 5000.0
    for r in res.rows:
        C0, C = res.fmaps[("synthetic", "paper", r["basis"])]
        assert C0.shape == C.shape == (10, 10) and r["refine"] == "icp"
        assert res.curves[("synthetic", "paper", r["basis"])].shape == THRESHOLDS.shape
    assert "CMM" in res.format() and "Hamiltonian" in res.format()


def test_table1_bad_arguments(tmp_path):
    with pytest.raises(OptionError): table1(["synthetic"], bases=["heat"])
    with pytest.raises(OptionError): table1(["synthetic"], protocols=[])
    rc, out, err = call("table1", "--pairs", "horse", "--out", tmp_path)
    assert rc == 2 and "unknown pair 'horse'" in err and len(err.strip().splitlines()) == 1
    rc, out, err = call("table1", "--pairs", "wolf", "--data", tmp_path / "nodata", "--out", tmp_path)
    assert rc == 2 and "nodata" in err and len(err.strip().splitlines()) == 1
    rc, out, err = call("table1", "--protocols", "fast", "--out", tmp_path)
    assert rc == 2 and "fast" in err


def test_estimate_grows_with_work():
    full = estimate_seconds([4344, 52565])
    assert estimate_seconds([4344, 52565], bases=("lbo", "hamiltonian")) < full
    assert estimate_seconds([4344]) < full and estimate_seconds([4344, 52565], protocols=("paper",)) < full


@pytest.mark.skipif(not PAPER.is_file(), reason="the paper's text is not in ../shared/paper")
def test_paper_numbers_are_the_papers():
    text = PAPER.read_text()
    for label, key in (("LBO Eigenfunctions", "lbo"), ("CMM", "cmm"), ("Proposed basis", "hamiltonian")):
        m = re.search(rf"^{label}\s+([\d.]+)%\s+([\d.]+)%", text, re.M)
        assert m, label
        assert np.isclose(float(m[1]) / 100, PAPER_TABLE1["wolf"][key]) and np.isclose(float(m[2]) / 100, PAPER_TABLE1["david"][key])
    assert "threshold of 0.1" in text


def test_table1_wolf_default_lbo(data_dir):
    "On the real wolf, our default pipeline's LBO row matches almost every vertex (and the paper row is reported beside 84.7%)."
    res = table1(["wolf"], data_dir=data_dir, bases=["lbo"], quiet=True)
    assert res.row("wolf", "default", "lbo")["at_0.1"] > 0.95
    paper = res.row("wolf", "paper", "lbo")
    assert paper["paper_at_0_1"] == 0.847 and paper["n_source"] == 4344 and 0 < paper["at_0.1"] <= 1
