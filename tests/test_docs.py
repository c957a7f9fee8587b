"""fmhamil.docs without a kernel or a browser: the README of a synthetic index notebook, and pages of real chapters
converted without running them (execute=False, assets=False): the pages, the table of contents and the sidebar, whose
links all lead to files of the site; hidden and default_exp cells left out, exported code shown."""
import html
import re
from html.parser import HTMLParser
from pathlib import Path

import nbformat
import pytest
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook, new_output

from fmhamil.docs import build_site, directives, main, readme_markdown, write_readme
from fmhamil.errors import OptionError

ROOT = Path(__file__).resolve().parents[1]


class Refs(HTMLParser):
    "Every <a href> of a page, and the src/href of its scripts and style sheets."
    def __init__(self):
        super().__init__()
        self.links, self.assets = [], []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "a" and a.get("href"): self.links.append(a["href"])
        if tag in ("script", "link") and (a.get("src") or a.get("href")): self.assets.append(a.get("src") or a.get("href"))


def refs(path: Path) -> Refs:
    r = Refs()
    r.feed(path.read_text(encoding="utf-8"))
    return r


def shown_text(path: Path) -> str:
    "The words of a page (the code is split into highlighted spans)."
    return html.unescape(re.sub(r"<[^>]+>", "", path.read_text(encoding="utf-8")))


def test_directives():
    assert directives("#| export\n# | eval: false\nx = 1") == ({"export": "", "eval": "false"}, "x = 1")
    assert directives("x = 1  #| not at the top") == ({}, "x = 1  #| not at the top")


def test_readme_markdown(tmp_path):
    md1 = "# toy\n\n> A toy package.\n\nProse with *emphasis*, $x^2$ and a list:\n\n- one\n- two"
    md2 = "## Install\n\n```bash\npip install toy\n```"
    nb = new_notebook(cells=[
        new_markdown_cell(md1),
        new_code_cell("#| default_exp core"),
        new_code_cell("#| hide\nfrom nbdev.showdoc import *"),
        new_code_cell("#| export\ndef hello(): return 'hi'"),
        new_code_cell("from toy.core import hello\nhello()", outputs=[new_output("execute_result", data={"text/plain": "'hi'"}, execution_count=1)]),
        new_code_cell("#| eval: false\nhello(loud=True)"),
        new_code_cell(""),
        new_markdown_cell(md2)])
    nbformat.write(nb, tmp_path / "index.ipynb")
    text = readme_markdown(tmp_path / "index.ipynb")
    assert text == (md1 + "\n\n```python\nfrom toy.core import hello\nhello()\n```\n\n```python\nhello(loud=True)\n```\n\n" + md2 + "\n")
    assert "'hi'" not in text and "nbdev.showdoc" not in text and "default_exp" not in text and "def hello" not in text
    out = write_readme(tmp_path / "index.ipynb", tmp_path / "README.md")
    assert out.read_text(encoding="utf-8") == text


def test_build_site_without_execution(tmp_path):
    site = tmp_path / "site"
    pages = build_site(site, ["00_errors", "09_cli.ipynb"], execute=False, nbs=ROOT / "nbs", assets=False, quiet=True)
    names = ["index.html", "00_errors.html", "09_cli.html"]
    assert [p.name for p in pages] == names and all(p.is_file() for p in pages)
    assert (site / "assets" / "site.css").is_file()
    for p in pages:
        r = refs(p)
        local = [l for l in r.links if not l.startswith(("http:", "https:", "mailto:", "#"))]
        assert set(names) <= set(local), f"{p.name}: the navigation misses pages: {local}"
        missing = [l for l in local if not (site / l.split("#")[0]).is_file()]
        assert not missing, f"{p.name}: links to files that are not in the site: {missing}"
        assert "assets/site.css" in r.assets and not [a for a in r.assets if a.startswith(("http:", "https:", "//"))], r.assets
    toc = (site / "index.html").read_text(encoding="utf-8")
    assert "Errors" in toc and "Command line" in toc and "One exception hierarchy" in toc   # titles and summaries
    text = shown_text(site / "00_errors.html")
    assert "class FmhamilError(Exception):" in text            # the exported code is the documentation
    assert "default_exp" not in text and "nbdev.showdoc" not in text and "#| export" not in text
    assert "require.js" not in (site / "00_errors.html").read_text(encoding="utf-8")   # no widgets: no widget scripts


def test_unknown_chapter(tmp_path, capsys):
    with pytest.raises(OptionError, match="no_such_chapter"):
        build_site(tmp_path, ["no_such_chapter"], execute=False, nbs=ROOT / "nbs", assets=False)
    assert main(["--out", str(tmp_path), "--only", "no_such_chapter", "--no-execute"]) == 2
    assert "no_such_chapter" in capsys.readouterr().err
