"""Static HTML export of the Getting-started tutorial with its widget state embedded, rendering offline.

    .venv/bin/python tests/browser/static_export.py [OUT_DIR]     (default build/static)

1. the widget JavaScript comes from npm, not a CDN: @jupyter-widgets/html-manager (the embedder), jupyter-threejs
   (pythreejs' views) and requirejs, installed with pinned versions into build/widgets-js (gitignored);
2. the tutorial is executed (nbclient, widget state stored) in a scratch copy, never over the committed notebook;
3. nbconvert writes OUT_DIR/getting_started.html whose scripts point at OUT_DIR/widgets-js/ (copied there), with a
   requirejs path for jupyter-threejs, so the page and its folder work from file:// with no network.
"""
import os
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
NPM_DIR = REPO / "build" / "widgets-js"
PACKAGES = {"@jupyter-widgets/html-manager": "1.0.15", "jupyter-threejs": "2.4.1", "requirejs": "2.3.7"}
NOTEBOOK = REPO / "nbs" / "10_getting_started.ipynb"


def npm_install(folder: Path = NPM_DIR) -> Path:
    "node_modules with the pinned widget packages (skipped when already there)."
    mods = folder / "node_modules"
    if all((mods / name / "package.json").is_file() for name in PACKAGES): return mods
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "package.json").write_text('{"name": "fmhamil-widgets-js", "private": true}\n')
    subprocess.run(["npm", "install", "--no-audit", "--no-fund", "--ignore-scripts", "--prefix", str(folder),
                    *[f"{n}@{v}" for n, v in PACKAGES.items()]], check=True, stdout=subprocess.DEVNULL)
    return mods


def copy_js(out: Path, mods: Path) -> None:
    js = out / "widgets-js"
    if js.exists(): shutil.rmtree(js)
    shutil.copytree(mods / "@jupyter-widgets" / "html-manager" / "dist", js / "html-manager",
                    ignore=shutil.ignore_patterns("*.map"))
    (js / "jupyter-threejs").mkdir(parents=True)
    shutil.copy(mods / "jupyter-threejs" / "dist" / "index.js", js / "jupyter-threejs" / "index.js")
    shutil.copy(mods / "requirejs" / "require.js", js / "require.js")


def execute(out: Path, notebook: Path = NOTEBOOK, timeout: int = 600):
    "The executed notebook (a copy in `out`), with the widget state stored in its metadata."
    import nbformat
    from nbclient import NotebookClient
    from fmhamil.mesh import find_data_dir
    nb = nbformat.read(notebook, as_version=4)
    d = find_data_dir(required=False)
    if d is not None: os.environ.setdefault("FMHAMIL_DATA", str(d.resolve()))
    NotebookClient(nb, timeout=timeout, kernel_name="python3", store_widget_state=True,
                   resources={"metadata": {"path": str(out)}}).execute()
    return nb


def export(out: Path = REPO / "build" / "static", notebook: Path = NOTEBOOK) -> Path:
    "Write out/getting_started.html (+ out/widgets-js/); returns the HTML path."
    from nbconvert import HTMLExporter
    out = Path(out); out.mkdir(parents=True, exist_ok=True)
    copy_js(out, npm_install())
    nb = execute(out, notebook)
    ex = HTMLExporter(template_name="lab", require_js_url="widgets-js/require.js",
                      widget_renderer_url="widgets-js/html-manager/embed-amd.js", mathjax_url="")
    body, _ = ex.from_notebook_node(nb)
    conf = ('<script>require.config({paths: {"jupyter-threejs": "widgets-js/jupyter-threejs/index"}});</script>')
    tag = '<script src="widgets-js/require.js"></script>'
    assert tag in body, "nbconvert's template changed: no require.js script tag to hook the local paths onto"
    body = body.replace(tag, tag + "\n" + conf, 1)
    path = out / "getting_started.html"
    path.write_text(body, encoding="utf-8")
    return path


if __name__ == "__main__":
    p = export(Path(sys.argv[1]) if len(sys.argv) > 1 else REPO / "build" / "static")
    print(f"wrote {p} ({p.stat().st_size / 1e6:.1f} MB)")
