"""The tutorials (docs/tutorials/*.ipynb) and the README's "Ten lines of Python" run, from a
folder that is not the repository (paths come from the package data)."""
from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "docs" / "tutorials").glob("*.ipynb"))


def _env():
    # the kernel and the snippet import this tree, wherever they run
    return dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
                MPLBACKEND="Agg", ARAP_GLE_QUIET="1")


def test_three_tutorials_are_there():
    assert [p.stem for p in NOTEBOOKS] == ["01_first_edit", "02_bases_and_regions", "03_experiments"]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_tutorial_runs(path, tmp_path, monkeypatch):
    nbformat = pytest.importorskip("nbformat")  # the test extra installs both
    nbclient = pytest.importorskip("nbclient")
    pytest.importorskip("ipykernel")
    for k, v in _env().items():
        monkeypatch.setenv(k, v)
    # the kernel's own inline backend (an Agg from the environment would show nothing)
    monkeypatch.setenv("MPLBACKEND", "module://matplotlib_inline.backend_inline")
    nb = nbformat.read(path, as_version=4)
    assert not any(c.get("outputs") for c in nb.cells if c.cell_type == "code"), \
        f"{path.name} is committed with outputs; clear them"
    client = nbclient.NotebookClient(nb, timeout=300, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path)}})
    client.execute()  # raises CellExecutionError naming the cell that failed
    images = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs
              if "image/png" in o.get("data", {})]
    if path.stem != "03_experiments":
        assert images, f"{path.name}: no picture inline"


def readme_snippet() -> str:
    text = (ROOT / "README.md").read_text()
    section = text.split("## Ten lines of Python", 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_readme_ten_lines_run_from_any_folder(tmp_path):
    code = readme_snippet()
    assert "../shared" not in code
    r = subprocess.run([sys.executable, "-c", code + "\nprint('converged', out.converged, out.handle_residual < 1e-9)\n"],
                       cwd=tmp_path, env=_env(), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "converged True True" in r.stdout, r.stdout
