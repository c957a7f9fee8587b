"""The documentation site (fmhamil.docs.build_site) of a few chapters opened from file:// in headless Chromium with every
non-local request blocked: each page loads without errors or failed requests, every link of the sidebar and of the pager
leads to a page of the site (and following one opens it), the formulas are typeset, and the 3D views of the viz chapter and
of the tutorial render from the embedded widget state alone."""
import time
from pathlib import Path
from urllib.parse import unquote, urlparse

import pytest

from test_lab import VIEWS, check_views, shot

pytestmark = pytest.mark.browser


def offline_page(browser, path: Path):
    "A new page showing `path` with only file:, data: and blob: requests allowed; returns it and its lists of blocked and failed requests and page errors."
    page = browser.new_page()
    log = dict(blocked=[], failed=[], errors=[])
    def route(r):
        if r.request.url.startswith(("file://", "data:", "blob:")): r.continue_()
        else: log["blocked"].append(r.request.url); r.abort()
    page.route("**/*", route)
    page.on("requestfailed", lambda r: log["failed"].append(r.url))
    page.on("pageerror", lambda e: log["errors"].append(str(e)))
    page.goto(path.as_uri())
    return page, log


def links(page, selector: str) -> list:
    "The files the links matching `selector` point at."
    return [Path(unquote(urlparse(h).path)) for h in page.eval_on_selector_all(selector, "els => els.map(e => e.href)")]


def test_navigation(site, browser):
    pages = sorted((p.name for p in site.glob("*.html")), key=lambda n: n != "index.html")   # conftest.SITE_CHAPTERS and index.html
    assert len(pages) == 4 and {"01a_viz.html", "10_getting_started.html"} <= set(pages)
    for name in pages:
        page, log = offline_page(browser, site / name)
        nav, pager = links(page, ".fmhamil-nav a"), links(page, ".fmhamil-pager a")
        assert {p.name for p in nav} == set(pages), f"{name}: the sidebar links {sorted(p.name for p in nav)}, not the pages built"
        for p in nav + pager:
            assert p.parent == site and p.is_file(), f"{name}: the link to {p} leads to no page of the site"
        current = page.eval_on_selector_all(".fmhamil-nav li.current a", "els => els.map(e => e.getAttribute('href'))")
        assert current == ([] if name == "index.html" else [name]), f"{name}: the sidebar marks {current}"
        assert len(pager) == (1 if name in (pages[0], pages[-1]) else 2), f"{name}: pager links {pager}"
        time.sleep(1)
        assert not log["blocked"] and not log["failed"] and not log["errors"], f"{name}: {log}"
        page.close()
    # following links: from the table of contents to the viz chapter, and on from there with the pager
    page, log = offline_page(browser, site / "index.html")
    assert page.locator("main .jp-RenderedMarkdown li a").count() == len(pages) - 1     # the table of contents
    page.locator(".fmhamil-nav a", has_text="Interactive 3D views").click()
    page.wait_for_url("**/01a_viz.html")
    assert page.title().startswith("Interactive 3D views") and page.locator("h1").first.inner_text().startswith("Interactive 3D views")
    page.locator(".fmhamil-pager a.next").click()
    page.wait_for_url("**/10_getting_started.html")
    assert page.locator(".fmhamil-nav li.current").inner_text() == "Getting started"
    page.close()


@pytest.mark.parametrize("name, views", [("01a_viz", 3), ("10_getting_started", 10)])
def test_views_render_offline(site, browser, artifacts, name, views):
    page, log = offline_page(browser, site / f"{name}.html")
    page.wait_for_function(f"document.querySelectorAll('{VIEWS} canvas, {VIEWS} img').length >= {views}", timeout=180_000, polling=1000)
    page.wait_for_function("document.querySelectorAll('.MathJax_CHTML').length > 0", timeout=60_000, polling=500)   # the formulas
    time.sleep(3)
    if name == "01a_viz":
        # its first view ends its check cell painted plain red (set_colors) at twice the size (set_vertices): the state shown is
        # the last one, a canvas full of red; the next cell's row of two views shows coloured spheres
        cells = page.locator(".jp-Cell").filter(has=page.locator(VIEWS))
        img = shot(cells.nth(0).locator(VIEWS), artifacts / "docs_01a_viz_meshview.png")
        red = (img[..., 0] > 0.6) & (img[..., 1] < 0.2) & (img[..., 2] < 0.2)
        assert red.mean() > 0.3, f"the first view of 01a_viz should be red, {red.mean():.0%} of it is"
        stats = check_views(cells.nth(1).locator(VIEWS), artifacts, "docs_01a_viz_row", at_least=2)
    else:
        stats = check_views(page.locator(VIEWS), artifacts, "docs_tutorial", at_least=views)
    (artifacts / f"docs_{name}_result.txt").write_text(f"views: {len(stats)}\nstats: {stats}\nlog: {log}\n")
    shown = page.evaluate("document.body.innerText")
    assert "#| export" not in shown and "default_exp" not in shown and "nbdev.showdoc" not in shown
    assert not log["blocked"] and not log["failed"] and not log["errors"], f"{name}: {log}"
    page.close()
