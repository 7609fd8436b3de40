"""``arap-gle report`` (issue 14): a self-contained page whose images all load in headless
Chromium, the same content as markdown and JSON, and the numbers of ``study compare``."""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys

import pytest

from conftest import REPO, SCENES
from report_browser import check_page

from arap_gle.study.compare import COMPARE_COLUMNS, COMPARE_METHODS, compare, compare_table


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("report") / "rep"
    env = {**os.environ, "PYTHONPATH": str(REPO), "OPENBLAS_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
    r = subprocess.run([sys.executable, "-m", "arap_gle", "report", str(SCENES / "knight.toml"), "--out", str(out),
                        "--quiet"], capture_output=True, text=True, cwd=REPO, env=env, timeout=900)
    assert r.returncode == 0, r.stderr
    return out


def test_report_opens_in_headless_chromium_with_every_image(report):
    n = check_page(report)
    assert n == 1 + len(COMPARE_METHODS) + 2  # reference, methods, colour bar, traces


def test_report_is_self_contained(report):
    html = (report / "index.html").read_text()
    refs = re.findall(r'(?:src|href)="([^"]+)"', html)
    assert refs and not [u for u in refs if re.match(r"^[a-z]+:|^//", u) and not u.startswith("#")]
    for u in refs:
        if not u.startswith("#"):
            assert (report / u).is_file(), u
    assert "<link" not in html and "@import" not in html


def test_report_numbers_equal_study_compare(report):
    rows = compare([SCENES / "knight.toml"], progress=False)
    data = json.loads((report / "data.json").read_text())
    (scene,) = data["scenes"]
    got = scene["table"]["rows"]
    assert [r["method"] for r in got] == [label for label, _ in COMPARE_METHODS]
    for a, b in zip(got, rows):
        for key in ("scene", "method", "energy", "residual", "dist_arap", "iterations", "converged", "reason"):
            assert a[key] == b[key], (a["method"], key, a[key], b[key])
    # the markdown table is study compare's, but for the measured seconds
    seconds = [c[0] for c in COMPARE_COLUMNS].index("seconds")

    def cells(text):
        lines = [line for line in text.splitlines() if line.startswith("| knight")]
        return [[c for k, c in enumerate(line.split("|")[1:-1]) if k != seconds] for line in lines]

    md = (report / "report.md").read_text()
    assert cells(md) == cells(compare_table(rows))
    html = (report / "index.html").read_text()
    for r in rows:
        assert f"<td class=\"num\">{r['energy']:.4g}</td>" in html


def test_report_data_behind_every_figure(report):
    data = json.loads((report / "data.json").read_text())
    (scene,) = data["scenes"]
    assert data["generator"] == "arap-gle"
    scale = scene["colour_scale"]
    assert scale["min"] == 0.0 and scale["max"] > 0 and scale["reference_params"]["accelerate"] == "anderson"
    for m in scene["methods"]:
        assert len(m["distance"]) == 502 and m["energies"] and m["residuals"]
        assert abs(max(m["distance"]) - m["max_distance"]) < 1e-15
    assert all(g["image"] for g in scene["grid"])
    md = (report / "report.md").read_text()
    assert "![traces](knight/traces.png)" in md and "(data.json)" in md


def test_report_refuses_a_folder_of_user_files(tmp_path):
    (tmp_path / "notes.md").write_text("mine")
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    r = subprocess.run([sys.executable, "-m", "arap_gle", "report", str(SCENES / "knight.toml"), "--out",
                        str(tmp_path), "--methods", "naive-laplacian"], capture_output=True, text=True,
                       cwd=REPO, env=env, timeout=300)
    assert r.returncode == 2 and "did not write" in r.stderr and "Traceback" not in r.stderr
    assert (tmp_path / "notes.md").read_text() == "mine"


def test_methods_argument():
    from arap_gle.study.report import parse_method

    assert parse_method("arap:accelerate=anderson,iterations=50") == (
        "arap accelerate=anderson, iterations=50", {"name": "arap", "accelerate": "anderson", "iterations": 50})
    with pytest.raises(ValueError, match="did you mean 'arap-gle'"):
        parse_method("arap-gel")
    with pytest.raises(ValueError, match="expected key=value"):
        parse_method("arap:iterations")


# ---------------------------------------------------------------- --segment K (issue 22)
def test_report_segment_section(tmp_path):
    import numpy as np

    import arap_gle as ag
    from arap_gle.cli import main as cli_main
    from arap_gle.mesh.io import read_dmat
    from arap_gle.scene import load_scene

    pytest.importorskip("polyscope")
    out = tmp_path / "rep"
    rc = cli_main(["report", str(SCENES / "knight.toml"), "--methods", "arap", "naive-laplacian",
                   "arap-gle:kernel.type=spectral,kernel.r=30", "--segment", "3", "--out", str(out), "--quiet"])
    if rc == 1:
        pytest.skip("no EGL on this machine (the pictures)")
    assert rc == 0
    data = json.loads((out / "data.json").read_text())
    (scene,) = data["scenes"]
    seg = scene["segmentation"]
    assert seg["k"] == 3 and seg["seed"] == 0
    labels = [g["label"] for g in seg["kernels"]]
    # arap → the exact gradient kernel, naive-laplacian → the exact bi-Laplacian; no duplicates
    assert "exact gradient" in labels and "exact bilaplacian" in labels and "spectral r=30 bilaplacian" in labels
    assert len(labels) == len(set(labels))
    mesh = load_scene(SCENES / "knight.toml").mesh
    for g in seg["kernels"]:
        lab = read_dmat(out / g["labels"]).ravel().astype(np.int64)
        assert g["sizes"] == np.bincount(lab, minlength=3).tolist() and sum(g["sizes"]) == 502
        assert np.array_equal(lab, ag.segment(mesh, g["kernel"], 3, seed=0))
        assert (out / g["image"]).stat().st_size > 1000
    html = (out / "index.html").read_text()
    assert "Kernel segmentation (k = 3)" in html
    for g in seg["kernels"]:
        assert f'src="{g["image"]}"' in html
    md = (out / "report.md").read_text()
    assert "### Kernel segmentation (k = 3)" in md and "exact bilaplacian" in md
    assert check_page(out) == 1 + 3 + 2 + len(labels)  # and every picture loads


def test_report_segment_bad_k(tmp_path, capsys):
    from arap_gle.cli import main as cli_main
    rc = cli_main(["report", str(SCENES / "knight.toml"), "--methods", "arap", "--segment", "5000",
                   "--out", str(tmp_path / "r"), "--quiet"])
    assert rc == 2 and "knight.toml: --segment must be a whole number from 1 to 502" in capsys.readouterr().err
    rc = cli_main(["report", "--sweep", str(tmp_path), "--segment", "3"])
    assert rc == 2 and "--segment" in capsys.readouterr().err
