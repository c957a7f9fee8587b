"""The Getting-started tutorial in a real browser: JupyterLab runs it in headless Chromium (WebGL on SwiftShader);
every 3D view must have rendered (a non-blank canvas with varied colours), dragging the first view must turn it and
its neighbour in the row, and moving a slider in the page must change the picture. Screenshots go to build/browser/ (or $FMHAMIL_BROWSER_OUT)."""
import io
import shutil
import time

import numpy as np
import pytest
from matplotlib.image import imread

from pathlib import Path

REPO = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.browser
NOTEBOOK = REPO / "nbs" / "10_getting_started.ipynb"
VIEWS = ".jupyter-threejs"


def picture(png: bytes) -> np.ndarray:
    return imread(io.BytesIO(png), format="png")[..., :3]


def rendered(img: np.ndarray) -> dict:
    "Statistics of a view's screenshot: share of non-background pixels, colour spread, distinct colours."
    bg = img[0, 0]
    fg = np.abs(img - bg).max(-1) > 0.08
    q = (img[fg] * 31).round().astype(int) if fg.any() else np.zeros((0, 3), int)
    return dict(foreground=float(fg.mean()), std=float(img[fg].std()) if fg.any() else 0.0,
                colours=int(len(np.unique(q[:, 0] * 1024 + q[:, 1] * 32 + q[:, 2]))) if len(q) else 0)


def wait_all_run(page, timeout_ms: int):
    page.wait_for_function("""() => { const w = window.jupyterapp.shell.currentWidget;
        if (!w || !w.content || !w.sessionContext.session) return false;
        const cells = w.content.model.cells;
        for (let i = 0; i < cells.length; i++) { const c = cells.get(i); if (c.type === 'code' && c.executionCount == null) return false; }
        return w.sessionContext.session.kernel.status === 'idle'; }""", timeout=timeout_ms, polling=1000)


def shot(locator, path) -> np.ndarray:
    locator.scroll_into_view_if_needed()
    time.sleep(0.5)
    return picture(locator.screenshot(path=str(path)))


def check_views(views, artifacts, prefix: str, at_least: int = 10) -> list:
    "Screenshot every 3D view and assert each one rendered the mesh (non-blank, coloured); returns their statistics."
    n = views.count()
    assert n >= at_least, f"expected the tutorial's {at_least} 3D views, found {n}"
    stats = []
    for i in range(n):
        s = rendered(shot(views.nth(i), artifacts / f"{prefix}_view{i:02d}.png"))
        stats.append(s)
        assert s["foreground"] > 0.02 and s["std"] > 0.01 and s["colours"] >= 8, f"{prefix} view {i} looks blank: {s}"
    return stats


def drag_check(page, views, artifacts, prefix: str, i: int = 0, j: int = 1) -> dict:
    """Drag view `i` sideways and compare screenshots of it and of its row neighbour `j` (views 0 and 1 are the tutorial's
    first `ViewRow`, source and target, whose cameras turn together) before and after; returns the mean changes and the stats."""
    v0, v1 = views.nth(i), views.nth(j)
    before = shot(v0, artifacts / f"{prefix}_drag_before.png")
    other_before = shot(v1, artifacts / f"{prefix}_other_before.png")
    v0.scroll_into_view_if_needed()
    b = v0.bounding_box()
    x, y = b["x"] + b["width"] / 2, b["y"] + b["height"] / 2
    page.mouse.move(x, y); time.sleep(1.5)            # hovering a frozen view (an <img>) gives it a live renderer
    page.mouse.down(); page.mouse.move(x + 80, y + 10, steps=8); page.mouse.up()
    time.sleep(2)
    after = shot(v0, artifacts / f"{prefix}_drag_after.png")
    other_after = shot(v1, artifacts / f"{prefix}_other_after.png")
    return dict(dragged=float(np.abs(after - before).max(-1).mean()), neighbour=float(np.abs(other_after - other_before).max(-1).mean()),
                dragged_after=rendered(after), neighbour_after=rendered(other_after))


def assert_drag_turns_row(d: dict, where: str):
    "Both the dragged view and its neighbour must show the turned camera, and still show a mesh."
    for key in ("dragged", "neighbour"):
        assert d[key] > 0.005, f"{where}: after the drag the {key} view did not change (mean change {d[key]:.4f}): {d}"
        s = d[f"{key}_after"]
        assert s["foreground"] > 0.02 and s["std"] > 0.01 and s["colours"] >= 8, f"{where}: the {key} view looks blank after the drag: {s}"


def test_tutorial_in_jupyterlab(lab, browser, artifacts):
    shutil.copy(NOTEBOOK, lab["root"] / "tutorial.ipynb")
    page = browser.new_page()
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(f"{lab['url']}/lab/tree/tutorial.ipynb?token={lab['token']}")
    page.wait_for_function("window.jupyterapp && document.querySelector('.jp-Notebook')", timeout=120_000)
    page.wait_for_function("""() => { const w = window.jupyterapp.shell.currentWidget; return w && w.sessionContext &&
        w.sessionContext.session && w.sessionContext.session.kernel && w.sessionContext.session.kernel.status === 'idle'; }""",
                           timeout=120_000)
    t0 = time.time()
    page.evaluate("window.jupyterapp.commands.execute('notebook:run-all-cells')")
    wait_all_run(page, 400_000)
    run_s = time.time() - t0
    errs = page.evaluate("""() => { const w = window.jupyterapp.shell.currentWidget; const out = [];
        const cells = w.content.model.cells;
        for (let i = 0; i < cells.length; i++) { const c = cells.get(i); if (c.type !== 'code') continue;
          for (let j = 0; j < c.outputs.length; j++) { const o = c.outputs.get(j); if (o.type === 'error') out.push(i + ': ' + o.toJSON().ename + ' ' + o.toJSON().evalue); } }
        return out; }""")
    assert not errs, f"cells raised: {errs}"
    time.sleep(3)
    views = page.locator(VIEWS)
    stats = check_views(views, artifacts, "lab")
    # drag the first view of the first row: it and its neighbour must both turn
    drag = drag_check(page, views, artifacts, "lab")
    # move the basis explorer's index slider in the page; the Hamiltonian view must change
    box = page.locator(".widget-vbox", has=page.locator(".widget-slider", has_text="index i")).last
    ham = box.locator(VIEWS).nth(2)
    before = shot(ham, artifacts / "lab_slider_before.png")
    handle = box.locator(".widget-slider", has_text="index i").locator(".noUi-handle")
    handle.click()
    for _ in range(4): page.keyboard.press("ArrowRight")
    time.sleep(4)
    after = shot(ham, artifacts / "lab_slider_after.png")
    diff = float(np.abs(after - before).max(-1).mean())
    label = box.locator(".widget-slider", has_text="index i").locator(".widget-readout").inner_text()
    (artifacts / "lab_result.txt").write_text(f"run all: {run_s:.1f} s\nviews: {len(stats)}\nstats: {stats}\nslider readout after: {label}\n"
                                             f"mean abs change of the Hamiltonian view: {diff:.4f}\ndrag: {drag}\npage errors: {errors}\n")
    assert label.strip() != "3", "the slider did not move"
    assert diff > 0.005, f"moving the slider did not change the picture (mean change {diff:.4f})"
    assert_drag_turns_row(drag, "JupyterLab")
    page.close()
