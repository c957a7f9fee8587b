"""fmhamil.batch on a 2-worker Dask cluster, on the reference wolf pair.

A sweep row equals what `match` (and `fmhamil match`) gives for the same pair and setting; a sweep cut
short (a results file truncated mid-row, or the `fmhamil sweep` process killed with SIGKILL) resumes to the
full table without duplicates; a corrupt mesh or a bad ground truth in a pair-list file gives a failed row
with its message while the other rows succeed. The sweeps use the default protocol without the ZoomOut
refinement (refine='none'): the initial maps are quick to compute and their accuracies are not all 100 %,
so equal numbers mean something."""
import contextlib
import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fmhamil.batch import COLUMNS, ResultsFile, Setting, plan_sweep, read_results, row_key, settings_grid, sweep
from fmhamil.datasets import PairSpec, collection_pairs, intra_class_pairs, mesh_class, read_pair_list
from fmhamil.cli import main
from fmhamil.errors import OptionError
from fmhamil.evaluation import geodesic_error, summary
from fmhamil.pipeline import match
from fmhamil.mesh import load_mesh

OPTS = dict(refine="none")
METRICS = ("mean", "median", "at_0.05", "at_0.1", "at_0.25")
EXE = str(Path(sys.executable).with_name("fmhamil"))


@pytest.fixture(scope="module")
def client():
    "A 2-worker cluster of threads in this process (quick to start); the sweeps with worker processes start their own."
    from distributed import Client, LocalCluster
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as cluster, Client(cluster) as c:
        yield c


@pytest.fixture(scope="module")
def wolf(data_dir):
    return PairSpec(str(data_dir / "tosca" / "wolf0.off"), str(data_dir / "tosca" / "wolf2.off"))


def close(a, b):
    return np.isclose(a, b, rtol=1e-9, atol=1e-12)


# ---- pair lists and settings (no cluster) ----

def test_intra_class_pairs(data_dir):
    pairs = intra_class_pairs(data_dir / "tosca")
    assert sorted(p.name for p in pairs) == sorted(["wolf0->wolf2", "wolf2->wolf0", "david0->david1", "david1->david0"])
    assert all(p.gt == ("auto",) and Path(p.source).is_absolute() and Path(p.source).is_file() for p in pairs)
    faust = {p.name for p in intra_class_pairs(data_dir / "faust")}       # subjects 0 (000, 007) and 4 (043, 044)
    assert faust == {"tr_reg_000->tr_reg_007", "tr_reg_007->tr_reg_000", "tr_reg_043->tr_reg_044", "tr_reg_044->tr_reg_043"}
    assert mesh_class("tr_reg_019") == "tr_reg_subject1" and mesh_class("centaur10") == "centaur"


def test_remeshed_collections_pair_with_their_rows(data_dir):
    "FAUST_r: every ordered pair of the 80 shapes corresponds (rows), intra-class = one subject; TOSCA_r: within a class only."
    allp = collection_pairs(data_dir / "faust_r", "all")
    assert len(allp) == 80 * 79 and all(Path(p.gt[0]).name == Path(p.source).stem + ".vts" for p in allp)
    intra = collection_pairs(data_dir / "faust_r", "intra-class")
    assert len(intra) == 8 * 10 * 9 and all(mesh_class(p.source) == mesh_class(p.target) for p in intra)
    tr = collection_pairs(data_dir / "tosca_r", "all")
    assert all(Path(p.source).stem.rstrip("0123456789") == Path(p.target).stem.rstrip("0123456789") for p in tr)
    assert all(len(p.gt) == 2 and p.gt[1].endswith(Path(p.target).stem + ".vts") for p in tr)


def test_read_pair_list(tmp_path):
    (tmp_path / "sub").mkdir()
    f = tmp_path / "pairs.txt"
    f.write_text("# a comment\n\na.off b.off   # trailing comment\n'my c.off' /abs/d.off sub/gt.npy\ne.off f.off identity\n")
    f.write_text(f.read_text() + "g.off h.off g.vts h.vts\ni.off j.off none\n")
    p = read_pair_list(f)
    assert [(Path(x.source).name, Path(x.target).name, tuple(Path(g).name for g in x.gt)) for x in p] == \
        [("a.off", "b.off", ("auto",)), ("my c.off", "d.off", ("gt.npy",)), ("e.off", "f.off", ("identity",)),
         ("g.off", "h.off", ("g.vts", "h.vts")), ("i.off", "j.off", ())]
    assert p[0].source == str(tmp_path / "a.off") and p[1].target == "/abs/d.off" and p[1].gt == (str(tmp_path / "sub" / "gt.npy"),)
    assert read_pair_list(f, data_dir="/data")[0].source == "/data/a.off"
    f.write_text("a.off\n")
    with pytest.raises(OptionError, match=r"pairs.txt:1"): read_pair_list(f)


def test_plan_shares_per_shape_tasks(wolf):
    "One basis task per shape and setting, however many pairs use it; one load, descriptor set and geodesic index per shape."
    back = PairSpec(wolf.target, wolf.source)
    settings = settings_grid(["lbo", "hamiltonian"], [10, 100], ["gaussian"])
    plan = plan_sweep([wolf, back], settings, options=OPTS)
    assert plan.stages() == dict(load=2, basis=2 * 3, descriptors=2, geodesics=2, pair=6)
    assert plan_sweep([wolf, back], settings, options=OPTS, reuse=False).stages()["pair"] == 6


# ---- a sweep's numbers are match's numbers ----

def test_sweep_equals_match_and_cli(wolf, tmp_path):
    "Worker processes (the default LocalCluster): the LBO row equals match(), the Hamiltonian row `fmhamil match --gt`."
    settings = [Setting("lbo"), Setting("hamiltonian", 1000.0, "gaussian")]
    res = sweep([wolf], settings, tmp_path / "r.csv", options=OPTS, n_workers=2, processes=True)
    assert res.computed == 2 and res.failed == 0 and res.stages == dict(load=2, basis=4, descriptors=2, geodesics=1, pair=2)
    rows = {r["basis"]: r for r in read_results(tmp_path / "r.csv")}
    assert set(rows) == {"lbo", "hamiltonian"} and all(r["status"] == "ok" for r in rows.values())
    assert {r["worker"] for r in rows.values()} <= {"0", "1"} and all(r["time_pair"] > 0 for r in rows.values())
    S, T = load_mesh(wolf.source), load_mesh(wolf.target)
    gt = np.arange(S.n_vertices)
    ref = summary(geodesic_error(T, match(S, T, basis="lbo", cache=False, **OPTS).p2p, gt))
    assert all(close(rows["lbo"][m], ref[m]) for m in METRICS), (rows["lbo"], ref)
    assert 0.5 < ref["at_0.05"] < 1                                  # an informative number, not a saturated 100 %
    np.save(tmp_path / "gt.npy", gt)
    o, e = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(o), contextlib.redirect_stderr(e):
        rc = main(["match", wolf.source, wolf.target, "-o", str(tmp_path / "m.npz"), "--gt", str(tmp_path / "gt.npy"),
                   "--basis", "hamiltonian", "--mu", "1000", "--potential", "gaussian", "--refine", "none", "--json", "--quiet"])
    assert rc == 0, e.getvalue()
    cli = json.loads(o.getvalue())
    assert all(close(rows["hamiltonian"][m], cli[m]) for m in METRICS), (rows["hamiltonian"], cli)


def test_local_cluster_workers_environment():
    "The sweep's own worker processes run without Dask's MALLOC_TRIM_THRESHOLD_ (it halves a pair's speed) and keep one BLAS thread each."
    from fmhamil.batch import WORKER_UNSET, _open_client
    c, closing = _open_client(None, None, 1, 1, True)
    try:
        env = next(iter(c.run(lambda: {k: os.environ.get(k) for k in (*WORKER_UNSET, "OMP_NUM_THREADS")}).values()))
    finally:
        for x in closing: x.close()
    assert env == {**{k: None for k in WORKER_UNSET}, "OMP_NUM_THREADS": "1"}, env
    import dask
    assert dask.config.get("distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_") is not None   # the config is left as it was


def test_sweep_on_row_ground_truth_equals_cli(data_dir, tmp_path, client):
    "A FAUST_r pair with its .vts rows: the sweep row equals `fmhamil match --gt auto` (rows found beside the meshes)."
    spec = collection_pairs(data_dir / "faust_r", "all")[1]
    res = sweep([spec], [Setting("lbo")], tmp_path / "r.csv", options=OPTS, client=client)
    (row,) = res.rows
    assert row["status"] == "ok" and row["n_rows"] == 5000 and row["gt_used"].startswith("rows ") and len(row["curve"]) == 26
    rc, out, err = _main("match", spec.source, spec.target, "-o", tmp_path / "m.npz", "--gt", "auto", "--refine", "none", "--json", "--quiet")
    assert rc == 0, err
    cli = json.loads(out)
    assert cli["n_rows"] == 5000 and all(close(row[m], cli[m]) for m in METRICS), (row, cli)


def _main(*argv):
    o, e = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(o), contextlib.redirect_stderr(e):
        rc = main([str(a) for a in argv])
    return rc, o.getvalue(), e.getvalue()


# ---- resuming ----

def test_resume_after_truncation(wolf, tmp_path, client):
    "A file cut mid-row (as by a kill during a write): the rerun computes only the missing rows; no duplicates; same numbers."
    out = tmp_path / "r.csv"
    settings = settings_grid(["lbo", "hamiltonian"], [100, 1000], ["gaussian"])
    first = sweep([wolf], settings, out, options=OPTS, client=client)
    assert first.computed == 3 and first.failed == 0
    full = {row_key(r): r for r in first.rows}
    lines = out.read_text().splitlines(keepends=True)
    assert len(lines) == 4 and lines[0].rstrip("\n").split(",") == list(COLUMNS)
    out.write_text(lines[0] + lines[1] + lines[2][: len(lines[2]) // 2])       # one whole row, half of another
    again = sweep([wolf], settings, out, options=OPTS, client=client)
    assert (again.computed, again.skipped, again.failed) == (2, 1, 0)
    assert out.read_text().splitlines(keepends=True)[:2] == lines[:2]         # the finished row is untouched
    rows = read_results(out)
    assert len(rows) == 3 and len({row_key(r) for r in rows}) == 3 and set(full) == {row_key(r) for r in rows}
    for r in rows:
        assert all(r[m] == full[row_key(r)][m] for m in METRICS)              # deterministic: the same numbers again
    done = sweep([wolf], settings, out, options=OPTS, client=client)           # nothing left: no task runs
    assert (done.computed, done.skipped) == (0, 3) and len(read_results(out)) == 3


def test_cli_sweep_killed_then_resumed(data_dir, tmp_path):
    "`fmhamil sweep` (worker processes) killed with SIGKILL after its first row: the rerun completes the table without duplicates."
    pairs = tmp_path / "pairs.txt"
    pairs.write_text("tosca/wolf0.off tosca/wolf2.off\n")
    out = tmp_path / "r.csv"
    args = [EXE, "sweep", "--data", str(data_dir), "--pairs", str(pairs), "--basis", "lbo,hamiltonian", "--mu", "100,1000",
            "--refine", "none", "--out", str(out), "--workers", "2", "--quiet"]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    try:
        t0 = time.time()
        while time.time() - t0 < 120 and proc.poll() is None:
            if out.exists() and len(out.read_text().splitlines()) >= 2: break
            time.sleep(0.05)
        assert proc.poll() is None, proc.stderr.read().decode()
    finally:
        with contextlib.suppress(ProcessLookupError): os.killpg(proc.pid, signal.SIGKILL)   # the CLI and its worker processes
        proc.wait()
    kept = read_results(out)
    assert 1 <= len(kept) < 3 and all(r["status"] == "ok" for r in kept)
    r = subprocess.run(args[:-1] + ["--json"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["skipped"] == len(kept) and res["computed"] == 3 - len(kept) and res["failed"] == 0
    rows = read_results(out)
    assert len(rows) == 3 and len({row_key(x) for x in rows}) == 3 and all(x["status"] == "ok" for x in rows)
    assert {(x["basis"], x["mu"]) for x in rows} == {("lbo", None), ("hamiltonian", 100.0), ("hamiltonian", 1000.0)}


# ---- faults ----

def test_killed_worker_loses_no_rows(wolf, tmp_path):
    "A worker process killed (SIGKILL) mid-sweep: Dask reruns its tasks elsewhere, the finished rows stay, every row ends ok."
    import threading
    from distributed import Client, LocalCluster
    out = tmp_path / "r.csv"
    settings = settings_grid(["lbo", "hamiltonian"], [100, 1000], ["gaussian"])
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, Client(cluster) as c:
        box = {}
        th = threading.Thread(target=lambda: box.update(res=sweep([wolf], settings, out, options=OPTS, client=c)))
        th.start()
        t0 = time.time()
        while time.time() - t0 < 120 and th.is_alive() and not (out.exists() and len(out.read_text().splitlines()) >= 2):
            time.sleep(0.05)
        first = out.read_text().splitlines()[1]
        victim = next(iter(c.run(os.getpid).values()))             # one of the worker processes this test started
        os.kill(victim, signal.SIGKILL)
        th.join(180)
        assert not th.is_alive()
    res = box["res"]
    assert (res.computed, res.failed) == (3, 0) and out.read_text().splitlines()[1] == first
    rows = read_results(out)
    assert len(rows) == 3 and len({row_key(r) for r in rows}) == 3 and all(r["status"] == "ok" for r in rows)

def test_failed_rows_do_not_stop_the_sweep(data_dir, tmp_path, client):
    "A corrupt mesh, a missing file and an impossible identity ground truth give failed rows with their messages; the good pair succeeds."
    (tmp_path / "corrupt.off").write_text("OFF\n3 1 0\n0 0 0\n1 0\n")
    pairs = tmp_path / "pairs.txt"
    pairs.write_text(f"tosca/wolf0.off tosca/wolf2.off\n{tmp_path / 'corrupt.off'} tosca/wolf2.off\n"
                     f"tosca/wolf0.off {tmp_path / 'missing.off'}\ntosca/wolf0.off faust/tr_reg_000.off\n")
    res = sweep(pairs, [Setting("lbo")], tmp_path / "r.csv", options=OPTS, data_dir=data_dir, client=client)
    assert (res.computed, res.failed) == (4, 3)
    rows = {r["pair"]: r for r in read_results(tmp_path / "r.csv")}
    assert rows["wolf0->wolf2"]["status"] == "ok" and rows["wolf0->wolf2"]["error"] is None
    bad = rows["corrupt->wolf2"]
    assert bad["status"] == "failed" and "MeshFormatError" in bad["error"] and "corrupt.off" in bad["error"] and bad["mean"] is None
    assert rows["wolf0->missing"]["status"] == "failed" and "missing.off" in rows["wolf0->missing"]["error"]
    gt = rows["wolf0->tr_reg_000"]                                    # two triangulations, no row files: no ground truth
    assert gt["status"] == "failed" and "no ground truth" in gt["error"] and "not one triangulation" in gt["error"]
    again = sweep(pairs, [Setting("lbo")], tmp_path / "r.csv", options=OPTS, data_dir=data_dir, client=client)
    assert (again.computed, again.skipped) == (0, 4)                       # failed rows are finished: not retried


def test_results_file_rejects_another_table(tmp_path):
    (tmp_path / "x.csv").write_text("a,b,c\n1,2,3\n")
    with pytest.raises(OptionError, match="not a results table"): ResultsFile(tmp_path / "x.csv")
    assert len(read_results(ResultsFile(tmp_path / "x.csv", resume=False).path)) == 0


def test_cli_sweep_on_an_existing_cluster(wolf, data_dir, tmp_path):
    "`fmhamil sweep --scheduler ADDRESS` runs unchanged on a cluster started elsewhere (a scheduler + 2 worker processes here): same rows as the in-process sweep."
    from distributed import LocalCluster
    pairs = tmp_path / "pairs.txt"
    pairs.write_text("tosca/wolf0.off tosca/wolf2.off\n")
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        r = subprocess.run([EXE, "sweep", "--data", str(data_dir), "--pairs", str(pairs), "--basis", "lbo", "--refine", "none",
                            "--out", str(tmp_path / "remote.csv"), "--scheduler", cluster.scheduler_address, "--json", "--quiet"],
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        info = cluster.scheduler_info["workers"]
        workers = {str(w.get("name")) for w in info.values()} | set(info)
    res = json.loads(r.stdout)
    assert res["computed"] == 1 and res["failed"] == 0
    (row,) = read_results(tmp_path / "remote.csv")
    assert row["status"] == "ok" and row["worker"] in workers              # computed on that cluster's workers
    C = match(load_mesh(wolf.source), load_mesh(wolf.target), **OPTS)
    s = summary(geodesic_error(load_mesh(wolf.target), C.p2p, np.arange(C.p2p.size)))
    assert all(close(row[m], s[m]) for m in METRICS)
