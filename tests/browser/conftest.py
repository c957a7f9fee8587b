"""Real-browser tests (marker `browser`): JupyterLab served on 127.0.0.1 and Debian's headless Chromium driven by
playwright. They are collected only where /usr/bin/chromium (or $FMHAMIL_CHROMIUM) and the playwright package
exist, and run only when asked for with `-m browser` (.ci/run does: `pytest -m browser tests/browser`)."""
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import pytest

CHROMIUM = os.environ.get("FMHAMIL_CHROMIUM", "/usr/bin/chromium")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
         "--disable-component-update", "--disable-sync"]
REPO = Path(__file__).resolve().parents[2]
ARTIFACTS = Path(os.environ.get("FMHAMIL_BROWSER_OUT", REPO / "build" / "browser"))

try:
    import playwright  # noqa: F401
    _HAVE = Path(CHROMIUM).is_file()
except ImportError:
    _HAVE = False
collect_ignore_glob = [] if _HAVE else ["test_*.py"]


def pytest_configure(config):
    config.addinivalue_line("markers", "browser: runs JupyterLab and a headless Chromium (run with -m browser)")


def pytest_collection_modifyitems(config, items):
    if "browser" in (config.option.markexpr or ""): return
    skip = pytest.mark.skip(reason="browser test: run it with `pytest -m browser tests/browser`")
    for it in items:
        if "browser" in it.keywords: it.add_marker(skip)


def free_port() -> int:
    s = socket.socket(); s.bind(("127.0.0.1", 0)); port = s.getsockname()[1]; s.close()
    return port


def wait_http(url: str, timeout: float = 120.0):
    t0 = time.time()
    while time.time() - t0 < timeout:
        try:
            urllib.request.urlopen(url, timeout=2); return
        except Exception:
            time.sleep(0.5)
    raise TimeoutError(f"nothing answered at {url} within {timeout:.0f} s")


@pytest.fixture(scope="session")
def artifacts():
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    return ARTIFACTS


@pytest.fixture(scope="session")
def browser():
    "A fresh headless Chromium (Debian's, never a downloaded one), with a throw-away profile."
    from playwright.sync_api import sync_playwright
    profile = tempfile.mkdtemp(prefix="fmhamil-chromium-")
    with sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(profile, executable_path=CHROMIUM, headless=True, args=FLAGS,
                                                    viewport={"width": 1400, "height": 1000})
        try: yield ctx
        finally: ctx.close()
    shutil.rmtree(profile, ignore_errors=True)


@pytest.fixture(scope="session")
def lab(tmp_path_factory):
    "JupyterLab on a free port of 127.0.0.1 with a token, serving a scratch folder (the committed notebooks are never saved over)."
    import secrets
    from fmhamil.mesh import find_data_dir
    root = tmp_path_factory.mktemp("lab")
    port, token = free_port(), secrets.token_hex(16)
    cmd = [sys.executable, "-m", "jupyterlab", "--no-browser", "--ip=127.0.0.1", f"--port={port}",
           f"--IdentityProvider.token={token}", f"--ServerApp.root_dir={root}", "--LabApp.expose_app_in_browser=True",
           "--LabApp.news_url=", "--ServerApp.open_browser=False"]
    if hasattr(os, "geteuid") and os.geteuid() == 0: cmd.append("--allow-root")
    env = dict(os.environ, OMP_NUM_THREADS="1", JUPYTER_CONFIG_DIR=str(root / ".jupyter"))
    d = find_data_dir(required=False)
    if d is not None: env["FMHAMIL_DATA"] = str(d.resolve())
    log = open(root / "lab.log", "w")
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env, cwd=root)
    try:
        wait_http(f"http://127.0.0.1:{port}/api/status?token={token}")
        yield dict(root=root, url=f"http://127.0.0.1:{port}", token=token, log=root / "lab.log")
    finally:
        proc.terminate()
        try: proc.wait(20)
        except subprocess.TimeoutExpired: proc.kill()
        log.close()


SITE_CHAPTERS = ["00_errors", "01a_viz", "10_getting_started"]   # a plain chapter, one with a few 3D views, the tutorial


@pytest.fixture(scope="session")
def site(tmp_path_factory):
    "The documentation site of SITE_CHAPTERS (fmhamil.docs.build_site: executed in scratch copies, widget JavaScript from npm, local)."
    from fmhamil.docs import build_site
    out = tmp_path_factory.mktemp("site")
    build_site(out, SITE_CHAPTERS, nbs=REPO / "nbs")
    return out
