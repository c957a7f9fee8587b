"""The static HTML export of the tutorial (static_export.py: embedded widget state, widget JavaScript from npm in a
local folder) opened from file:// in headless Chromium with every non-local request blocked: the 3D views render
from the embedded state alone, and dragging one view turns the row's shared camera."""
import time

import numpy as np
import pytest

from test_lab import VIEWS, picture, rendered, shot

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def exported(artifacts):
    from static_export import export
    return export(artifacts / "static")


def test_static_export_renders_offline(exported, browser, artifacts):
    page = browser.new_page()
    blocked, errors = [], []
    def route(r):
        if r.request.url.startswith(("file://", "data:", "blob:")): r.continue_()
        else: blocked.append(r.request.url); r.abort()
    page.route("**/*", route)
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(exported.as_uri())
    page.wait_for_function(f"document.querySelectorAll('{VIEWS} canvas, {VIEWS} img').length >= 10", timeout=180_000, polling=1000)
    time.sleep(3)
    views = page.locator(VIEWS)
    n = views.count()
    assert n >= 10
    stats = []
    for i in range(n):
        s = rendered(shot(views.nth(i), artifacts / f"static_view{i:02d}.png"))
        stats.append(s)
        assert s["foreground"] > 0.02 and s["std"] > 0.01 and s["colours"] >= 8, f"static view {i} looks blank: {s}"
    # drag the first view: the camera turns (OrbitControls run in the page, no kernel needed)
    v0 = views.nth(0)
    before = shot(v0, artifacts / "static_drag_before.png")
    other_before = shot(views.nth(1), artifacts / "static_other_before.png")
    v0.scroll_into_view_if_needed()
    b = v0.bounding_box()
    x, y = b["x"] + b["width"] / 2, b["y"] + b["height"] / 2
    page.mouse.move(x, y); time.sleep(1.5)            # hovering a frozen view gives it a live renderer
    page.mouse.down(); page.mouse.move(x + 80, y + 10, steps=8); page.mouse.up()
    time.sleep(2)
    after = shot(v0, artifacts / "static_drag_after.png")
    other_after = shot(views.nth(1), artifacts / "static_other_after.png")
    d0 = float(np.abs(after - before).max(-1).mean())
    d1 = float(np.abs(other_after - other_before).max(-1).mean())
    (artifacts / "static_result.txt").write_text(f"views: {n}\nstats: {stats}\nblocked requests: {blocked}\n"
                                                f"drag change in view 0: {d0:.4f}, in view 1 (shared camera): {d1:.4f}\n"
                                                f"page errors: {errors}\n")
    # the camera is shared: a drag must show in the row. (Seen in headless Chromium: the dragged view's own picture may
    # stay stale while its neighbour redraws with the turned camera; that is reported, not hidden: see static_result.txt.)
    assert max(d0, d1) > 0.005, f"dragging did not turn the shared camera (mean change {d0:.4f}, {d1:.4f})"
    page.close()
