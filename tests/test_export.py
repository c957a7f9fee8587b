"""The notebooks are the source: exporting them again must reproduce fmhamil/ exactly."""
import filecmp
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _py_files(d: Path):
    return sorted(p.relative_to(d) for p in d.rglob("*.py") if "__pycache__" not in p.parts)


def test_package_matches_notebooks(tmp_path):
    shutil.copytree(ROOT / "nbs", tmp_path / "nbs", ignore=shutil.ignore_patterns(".ipynb_checkpoints", "_out"))
    shutil.copy(ROOT / "settings.ini", tmp_path / "settings.ini")
    exporter = Path(sys.executable).with_name("nbdev_export")
    res = subprocess.run([str(exporter)], cwd=tmp_path, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    fresh, ours = tmp_path / "fmhamil", ROOT / "fmhamil"
    assert _py_files(fresh) == _py_files(ours), "modules differ: run nbdev_export and commit fmhamil/"
    differ = [str(p) for p in _py_files(ours) if not filecmp.cmp(fresh / p, ours / p, shallow=False)]
    assert not differ, f"{differ} differ from what the notebooks export: edit nbs/, run nbdev_export, commit both"


def test_notebooks_are_clean():
    import json
    for nb in sorted((ROOT / "nbs").glob("*.ipynb")):
        d = json.loads(nb.read_text())
        for c in d["cells"]:
            if c["cell_type"] == "code":
                assert c.get("execution_count") is None, f"{nb.name}: run nbdev_clean (execution counts)"
                big = sum(len(json.dumps(o)) for o in c.get("outputs", []))
                assert big < 200_000, f"{nb.name}: a cell keeps {big} bytes of output; clear it (nbdev_clean)"


def test_readme_is_made_from_the_index_notebook():
    "README.md is nbs/index.ipynb rendered by fmhamil.docs (one source); regenerate it with `fmhamil-docs --readme`."
    from fmhamil.docs import readme_markdown
    assert (ROOT / "README.md").read_text(encoding="utf-8") == readme_markdown(ROOT / "nbs" / "index.ipynb"), \
        "README.md differs from nbs/index.ipynb: edit the notebook and run `.venv/bin/fmhamil-docs --readme`"
