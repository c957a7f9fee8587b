"""The tutorial's page of the documentation site (fmhamil.docs.build_site: embedded widget state, widget JavaScript from npm
in a local folder) opened from file:// in headless Chromium with every non-local request blocked: the 3D views render
from the embedded state alone, and dragging one view of a row turns the row's linked cameras: the dragged view and its
neighbour both redraw."""
import time

import pytest

from test_site import offline_page
from test_lab import VIEWS, assert_drag_turns_row, check_views, drag_check

pytestmark = pytest.mark.browser


def test_static_export_renders_offline(site, browser, artifacts):
    page, log = offline_page(browser, site / "10_getting_started.html")
    page.wait_for_function(f"document.querySelectorAll('{VIEWS} canvas, {VIEWS} img').length >= 10", timeout=180_000, polling=1000)
    time.sleep(3)
    views = page.locator(VIEWS)
    stats = check_views(views, artifacts, "static")
    # drag the first view: the cameras of its row turn (each canvas has OrbitControls on every camera of the row; they run
    # in the page, no kernel needed); the dragged view and its neighbour must both redraw, and still show the mesh
    drag = drag_check(page, views, artifacts, "static")
    (artifacts / "static_result.txt").write_text(f"views: {len(stats)}\nstats: {stats}\nblocked requests: {log['blocked']}\n"
                                                f"drag: {drag}\npage errors: {log['errors']}\n")
    assert_drag_turns_row(drag, "static export")
    assert not log["errors"], f"the page raised: {log['errors']}"
    page.close()
