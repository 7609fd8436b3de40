"""The API reference (docs/api, Sphinx + numpydoc + MyST) builds with warnings as errors:
a docstring that breaks the build fails the suite. Not skipped when the test extra is
installed (it brings the docs extra's packages)."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_api_reference_builds_without_warnings(tmp_path):
    for mod in ("sphinx", "numpydoc", "myst_parser"):
        pytest.importorskip(mod)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    r = subprocess.run([sys.executable, "-m", "sphinx", "-E", "-W", "--keep-going", "-q", "-b", "html",
                        str(ROOT / "docs" / "api"), str(tmp_path / "html")],
                       env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, (r.stdout + r.stderr)[-5000:]
    ref = (tmp_path / "html" / "reference.html").read_text()
    # the reference holds the docstrings of the public API, the pages their sources
    for name in ("mesh.writers.write_mesh", "mesh.io.load_mesh", "gle.gle_solve",
                 "kernels.spectral.SpectralKernel", "scene.runner.run_scene", "methods.editor.Editor"):
        assert f'id="arap_gle.{name}"' in ref, name
    assert "write_mesh" in (tmp_path / "html" / "genindex.html").read_text()
    for page in ("architecture", "scenes", "results"):
        assert (tmp_path / "html" / f"{page}.html").is_file()
    assert "elimination-tree solves" in (tmp_path / "html" / "architecture.html").read_text()
    assert "[[handle]]" in (tmp_path / "html" / "scenes.html").read_text()


def test_every_results_page_is_in_the_reference():
    """docs/api/results/<name>.md includes docs/results/<name>.md: a new results page needs
    its one-line stub (the build would not see it otherwise)."""
    pages = {p.stem for p in (ROOT / "docs" / "results").glob("*.md")} - {"README"}
    stubs = {p.stem for p in (ROOT / "docs" / "api" / "results").glob("*.md")}
    assert pages == stubs, sorted(pages ^ stubs)
    for name in stubs:
        assert f"../../results/{name}.md" in (ROOT / "docs" / "api" / "results" / f"{name}.md").read_text()
