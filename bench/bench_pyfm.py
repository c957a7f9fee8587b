"""fmhamil against pyFM (PyPI `pyfmaps`), side by side on the same pairs: accuracy, time per stage, peak memory.

usage: .venv/bin/python bench/bench_pyfm.py [--pairs wolf,david,faust,synthetic5000,synthetic50000,synthetic200000]
                                            [--skip-pyfm] [--pyfm-settings readme,best] [--pyfm-max-n 100000]
                                            [--json OUT.json] [--timeout 3600] [--work /tmp/fmhamil_bench]

Needs the bench extra: `.venv/bin/pip install -e ".[bench]"` (pyfmaps). Pairs: 'wolf' (wolf0 -> wolf2), 'david'
(david0 -> david1), 'faust' (tr_reg_000 -> tr_reg_007), read from ../shared/data (or $FMHAMIL_DATA) with identity
ground truth, and 'syntheticN', fmhamil.data.synthetic_pair(n_vertices=N) (articulated, vertex-shuffled copy, exact
ground truth; generated once here and handed to the runs as an .npz under --work).

Every (library, setting, pair) runs in a fresh subprocess, so that its peak memory (ru_maxrss of that process: the
interpreter, the meshes and the run) is its own and no cache is shared. Libraries:

* fmhamil: `fmhamil.match(source, target, cache=False)`, the 'default' protocol (printed below). Its stages
  come from Correspondence.timings; 'operators' is the time to build the unit-area meshes' W and A of both shapes,
  measured once before match (match builds them again inside its bases stage, where the two shapes now run side
  by side, so the eigen-solve times of Basis.info no longer add up to the stage), 'bases' the bases stage less
  that, and 'select' the choice of the start (many starts scored by coverage: fmhamil.starts).
* pyFM, on the same vertex/face arrays (TriMesh(..., area_normalize=True, center=True)). pyFM's point map goes from
  its second mesh to its first, so a source -> target map is FunctionalMapping(target, source).get_p2p(FM) (checked
  on the synthetic pair: the other order scores like a random map). w_orient = 1 in both settings:
    readme  its README quick start: preprocess(descr_type='WKS', subsample_step=2) (200 eigenpairs, 100 WKS,
            every second kept), fit(K=30, w_descr=1, w_lap=0.1, w_dcomm=1, w_orient=1), zoomout_refine(nit=16, step=5)
            (30 -> 110), get_p2p.
    best    the best setting found for it: 150 eigenpairs, the same descriptors, fit(K=100, same weights),
            zoomout_refine(nit=50, step=1) (100 -> 150), get_p2p.
  pyFM is skipped on pairs above --pyfm-max-n vertices (its ZoomOut is a brute-force nearest-neighbour search over
  all vertices, quadratic in n; the skip is printed with an estimate from the largest pair it ran on).

Both maps are scored by fmhamil.evaluation.geodesic_error(target, p2p, gt) (pair geodesics on the strip graph,
normalised by sqrt(target area); pyFM's own evaluation needs a dense n x n geodesic matrix) and summary(). Printed:
per pair, one row per run (mean error, % of vertices within 0.1, seconds per stage, total = all stages but the
evaluation, peak RSS) and the ratio fmhamil / pyFM for every stage. The machine is shared and timings are noisy:
compare the ratios within one run. Threads: whatever the environment sets (OMP_NUM_THREADS etc.), for both.
"""
import argparse
import hashlib
import json
import os
import platform
import resource
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve()
ROOT = HERE.parent.parent
STAGES = ("operators", "bases", "descriptors", "fit", "select", "refine", "conversion")
DEFAULT_PAIRS = "wolf,faust,david,synthetic5000,synthetic50000,synthetic200000"
PYFM_SETTINGS = {
    "readme": dict(k_process=200, k_descr=128, n_descr=100, subsample_step=2, K=30,
                   weights=dict(w_descr=1e0, w_lap=1e-1, w_dcomm=1e0, w_orient=1e0), nit=16, step=5),
    "best": dict(k_process=150, k_descr=128, n_descr=100, subsample_step=2, K=100,
                 weights=dict(w_descr=1e0, w_lap=1e-1, w_dcomm=1e0, w_orient=1e0), nit=50, step=1),
}


def rss_mb() -> float:
    "Peak resident memory of this process so far (MB; ru_maxrss is in KiB on Linux)."
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def source_hash() -> str:
    "Hash of the fmhamil sources this process imports (other agents may edit them during a run)."
    h = hashlib.sha1()
    for p in sorted((ROOT / "fmhamil").glob("*.py")): h.update(p.read_bytes())
    return h.hexdigest()[:12]


def git_state() -> dict:
    def git(*a):
        try: return subprocess.run(["git", *a], cwd=ROOT, capture_output=True, text=True, timeout=30).stdout.strip()
        except Exception: return ""
    return dict(commit=git("rev-parse", "HEAD"), dirty_fmhamil=git("status", "--porcelain", "fmhamil") != "",
                fmhamil_sources=source_hash())


# --------------------------------------------------------------------------------------------- inputs
def load_input(pair: str, work: Path):
    "(source TriMesh, target TriMesh, gt) for a pair name."
    from fmhamil.data import load_pair
    from fmhamil.mesh import TriMesh
    if pair.startswith("synthetic"):
        with np.load(work / f"{pair}.npz") as z:
            return TriMesh(z["Vs"], z["Fs"]), TriMesh(z["Vt"], z["Ft"]), z["gt"]
    from fmhamil.mesh import prepare_mesh
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        p = load_pair(pair)
    # both libraries get the surface fmhamil computes on (david: its reversed patch reoriented; the numbering is kept)
    S, T = prepare_mesh(p.source), prepare_mesh(p.target)
    assert S.same_numbering and T.same_numbering
    return S.mesh, T.mesh, p.gt


def prepare_synthetic(pair: str, work: Path):
    "Write the synthetic pair's arrays to work/pair.npz (once)."
    path = work / f"{pair}.npz"
    if path.exists(): return
    from fmhamil.data import synthetic_pair
    n = int(pair[len("synthetic"):])
    p = synthetic_pair(n_vertices=n, seed=0, shuffle=True)
    work.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
    np.savez(tmp, Vs=p.source.vertices, Fs=p.source.faces, Vt=p.target.vertices, Ft=p.target.faces, gt=p.gt)
    os.replace(tmp, path)


def n_vertices(pair: str, work: Path) -> int:
    if pair.startswith("synthetic"):
        with np.load(work / f"{pair}.npz") as z: return int(z["Vs"].shape[0])
    return {"wolf": 4344, "faust": 6890, "david": 52565}.get(pair, 0)


# --------------------------------------------------------------------------------------------- workers
def evaluate(target, p2p, gt, out: dict):
    from fmhamil.evaluation import geodesic_error, summary
    t0 = time.perf_counter()
    err = geodesic_error(target, p2p, gt)
    out["evaluation"] = time.perf_counter() - t0
    out["accuracy"] = summary(err)


def run_fmhamil(source, target, gt) -> dict:
    from fmhamil.basis import unit_operators
    from fmhamil import match
    t0 = time.perf_counter()
    for m in (source, target): unit_operators(m)
    ops = time.perf_counter() - t0
    t0, c0 = time.perf_counter(), time.process_time()
    corr = match(source, target, cache=False)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    T = dict(corr.timings)
    st = dict(operators=ops, bases=max(T["bases"] - ops, 0.0), descriptors=T["descriptors"], fit=T["fit"],
              select=T.get("select", 0.0), refine=T["refine"], conversion=T["conversion"])
    out = dict(stages=st, total=sum(st.values()), cpu_total=cpu, wall_match=wall, peak_rss_match_mb=rss_mb(),
               info=dict(chosen=corr.info.get("chosen"), k_basis=corr.params.get("k_basis"),
                         solver_iterations=corr.info.get("solver", {}).get("iterations"),
                         eig_backend=corr.basis_source.info.get("backend")))
    evaluate(target, corr.p2p, gt, out)
    return out


def run_pyfm(source, target, gt, setting: str) -> dict:
    warnings.simplefilter("ignore")
    import pyFM
    from pyFM.functional import FunctionalMapping
    from pyFM.mesh import TriMesh as PTriMesh
    from pyFM.mesh import laplacian
    s = PYFM_SETTINGS[setting]
    st = {}
    c0 = time.process_time()
    t0 = time.perf_counter()
    # pyFM maps points from its mesh2 to its mesh1: mesh1 = target, mesh2 = source gives p2p source -> target
    model = FunctionalMapping(PTriMesh(target.vertices, target.faces, area_normalize=True, center=True),
                              PTriMesh(source.vertices, source.faces, area_normalize=True, center=True))
    for m in (model.mesh1, model.mesh2): m.compute_operators()
    st["operators"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    for m in (model.mesh1, model.mesh2):      # what TriMesh.process(k) does after compute_operators
        m.eigenvalues, m.eigenvectors = laplacian.laplacian_spectrum(m.stiffness, m.mass, spectrum_size=s["k_process"])
    st["bases"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    model.preprocess(n_descr=s["n_descr"], descr_type="WKS", subsample_step=s["subsample_step"],
                     k_process=s["k_process"], k_descr=s["k_descr"])   # spectra present: descriptors only
    st["descriptors"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    model.fit(K=s["K"], **s["weights"])
    st["fit"] = time.perf_counter() - t0
    st["select"] = 0.0                         # pyFM fits once, with the orientation term's sign as given (preserving)
    t0 = time.perf_counter()
    FM = model.zoomout_refine(nit=s["nit"], step=s["step"])
    st["refine"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    p2p = np.asarray(model.get_p2p(FM), np.int64)
    st["conversion"] = time.perf_counter() - t0
    out = dict(stages=st, total=sum(st.values()), cpu_total=time.process_time() - c0, peak_rss_match_mb=rss_mb(),
               info=dict(pyfm_version=getattr(pyFM, "__version__", "?"), setting=s, FM_shape=list(FM.shape)))
    evaluate(target, p2p, gt, out)
    return out


def worker(lib: str, setting: str, pair: str, work: Path, out_path: Path):
    t0 = time.perf_counter()
    source, target, gt = load_input(pair, work)
    base = rss_mb()
    t_load = time.perf_counter() - t0
    out = run_fmhamil(source, target, gt) if lib == "fmhamil" else run_pyfm(source, target, gt, setting)
    out.update(lib=lib, setting=setting, pair=pair, n_source=source.n_vertices, n_target=target.n_vertices,
               load=t_load, rss_after_load_mb=base, peak_rss_mb=rss_mb(), fmhamil_sources=source_hash(),
               threads={k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")})
    out_path.write_text(json.dumps(out, indent=1, default=float))


# --------------------------------------------------------------------------------------------- driver
def launch(lib, setting, pair, work: Path, timeout: float) -> dict:
    out_path = work / f"result-{lib}-{setting}-{pair}-{os.getpid()}.json"
    out_path.unlink(missing_ok=True)
    cmd = [sys.executable, str(HERE), "--worker", lib, setting, pair, "--work", str(work), "--out", str(out_path)]
    t0 = time.perf_counter()
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return dict(lib=lib, setting=setting, pair=pair, error=f"timed out after {timeout:.0f} s")
    wall = time.perf_counter() - t0
    if r.returncode != 0 or not out_path.exists():
        return dict(lib=lib, setting=setting, pair=pair, error=f"exit {r.returncode}: {r.stderr.strip()[-800:]}")
    res = json.loads(out_path.read_text()); out_path.unlink()
    res["wall_process"] = wall
    return res


def fmt_row(label, r):
    if "error" in r or "skipped" in r:
        return f"  {label:<14} {r.get('error') or r.get('skipped')}"
    a, s = r["accuracy"], r["stages"]
    cells = " ".join(f"{s[k]:8.2f}" for k in STAGES)
    return (f"  {label:<14} {a['mean']:7.4f} {100 * a['at_0.1']:6.1f}% {cells} {r['total']:8.2f} {r['cpu_total']:8.1f}"
            f" {r['evaluation']:7.2f} {r['peak_rss_mb']:7.0f}")


def ratio_row(label, f, p):
    if any(("error" in r or "skipped" in r) for r in (f, p)): return None
    def q(x, y): return f"{x / y:8.3f}" if y > 1e-9 else "       -"
    cells = " ".join(q(f["stages"][k], p["stages"][k]) for k in STAGES)
    return (f"  {label:<14} {f['accuracy']['mean'] / max(p['accuracy']['mean'], 1e-12):7.2f} "
            f"{100 * (f['accuracy']['at_0.1'] - p['accuracy']['at_0.1']):+6.1f}  {cells} {q(f['total'], p['total'])} {q(f['cpu_total'], p['cpu_total'])}"
            f" {q(f['evaluation'], p['evaluation'])[1:]} {q(f['peak_rss_mb'], p['peak_rss_mb'])[1:]}")


def save_json(path, env, results):
    path = Path(path); path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(dict(env=env, results=results), indent=1, default=float))
    os.replace(tmp, path)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", default=DEFAULT_PAIRS)
    ap.add_argument("--skip-pyfm", action="store_true")
    ap.add_argument("--pyfm-settings", default="readme,best")
    ap.add_argument("--pyfm-max-n", type=int, default=100_000, help="skip pyFM on pairs with more source vertices")
    ap.add_argument("--json", default=None, help="write every result (and the environment) to this file")
    ap.add_argument("--timeout", type=float, default=3600.0, help="seconds per run")
    ap.add_argument("--work", default="/tmp/fmhamil_bench")
    ap.add_argument("--worker", nargs=3, metavar=("LIB", "SETTING", "PAIR"), help=argparse.SUPPRESS)
    ap.add_argument("--out", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    if args.worker:
        return worker(*args.worker, work, Path(args.out))

    from fmhamil import PRESETS
    pairs = [p.strip() for p in args.pairs.split(",") if p.strip()]
    settings = [] if args.skip_pyfm else [s.strip() for s in args.pyfm_settings.split(",") if s.strip()]
    for s in settings:
        if s not in PYFM_SETTINGS: sys.exit(f"unknown pyFM setting {s!r}; use {sorted(PYFM_SETTINGS)}")
    try:
        import importlib.metadata as im
        pyfm_version = im.version("pyfmaps")
    except Exception:
        pyfm_version = None
        if settings: sys.exit("pyFM is not installed: .venv/bin/pip install -e '.[bench]' (or pass --skip-pyfm)")
    env = dict(git=git_state(), protocol_default=PRESETS["default"].to_dict(), pyfmaps=pyfm_version, python=platform.python_version(),
               numpy=np.__version__, cpus=os.cpu_count(), platform=platform.platform(),
               threads={k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")})
    print(f"fmhamil {env['git']['commit'][:10]}{' (fmhamil/ modified)' if env['git']['dirty_fmhamil'] else ''}, "
          f"sources {env['git']['fmhamil_sources']}; pyfmaps {pyfm_version}; numpy {np.__version__}; "
          f"{os.cpu_count()} CPUs; threads {env['threads']}")
    print(f"load average at start {os.getloadavg()[0]:.1f} (other jobs share the CPUs: compare ratios within one run)")
    print(f"fmhamil match.PRESETS['default'] = {PRESETS['default']}")
    for s in settings: print(f"pyFM {s}: {PYFM_SETTINGS[s]}")
    t_start = time.perf_counter()
    results, largest_pyfm = [], {}
    for pair in pairs:
        if pair.startswith("synthetic"):
            t0 = time.perf_counter(); prepare_synthetic(pair, work)
            print(f"\n[{pair}: generated in {time.perf_counter() - t0:.1f} s]" if time.perf_counter() - t0 > 0.5 else "", end="")
        n = n_vertices(pair, work)
        print(f"\n{pair} ({n} vertices)")
        print(f"  {'run':<14} {'mean':>7} {'<=0.1':>7} " + " ".join(f"{k[:8]:>8}" for k in STAGES)
              + f" {'total':>8} {'cpu':>8} {'eval':>7} {'peakMB':>7}", flush=True)
        rows = []
        def add(label, r):                     # print each run as it ends, and keep the JSON file current
            r["label"] = label; rows.append((label, r)); results.append(r)
            print(fmt_row(label, r), flush=True)
            if args.json: save_json(args.json, env, results)
        add("fmhamil", launch("fmhamil", "default", pair, work, args.timeout))
        for s in settings:
            if n > args.pyfm_max_n:
                est = ""
                if s in largest_pyfm:
                    n0, t0_ = largest_pyfm[s]
                    est = f"; its {n0}-vertex run took {t0_:.0f} s, x(n/n0)^2 ~ {t0_ * (n / n0) ** 2 / 60:.0f} min here"
                add(f"pyFM {s}", dict(lib="pyFM", setting=s, pair=pair,
                                      skipped=f"skipped: {n} vertices > --pyfm-max-n {args.pyfm_max_n}{est}"))
                continue
            r = launch("pyFM", s, pair, work, args.timeout)
            if "error" not in r and n >= largest_pyfm.get(s, (0, 0))[0]: largest_pyfm[s] = (n, r["total"])
            add(f"pyFM {s}", r)
        for label, r in rows[1:]:
            line = ratio_row(f"fm/{label[5:]}", rows[0][1], r)
            if line: print(line)
        sys.stdout.flush()
    print(f"\n(ratio rows: mean error fmhamil/pyFM, difference in % within 0.1, then time and memory fmhamil/pyFM; "
          f"total = wall seconds of all stages but the evaluation, cpu = CPU seconds of the same, all threads)\nbench wall time {time.perf_counter() - t_start:.0f} s, load average at end {os.getloadavg()[0]:.1f}")
    if args.json:
        save_json(args.json, env, results)
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
