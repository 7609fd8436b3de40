"""``arap-gle study rotation`` on a tiny version: the knight, r = 20 and 100, few iterations."""
import json

import numpy as np
import pytest

from arap_gle.study.rotation import ROTATION_COLUMNS, rotation_study, rotation_table, write_rotation


@pytest.fixture(scope="module")
def knight_rows():
    return rotation_study(["knight"], ranks=(20, 100), iterations=25, tol=1e-7, wavelets=False,
                          progress=False, plain=False)


def test_rows_cover_kernels_and_steps(knight_rows):
    runs = {(r["kernel"], r["penalty"], r["r"], r["step"]) for r in knight_rows}
    for r in (20, 100):
        for pen in ("gradient", "bilaplacian"):
            for step in ("correction", "subspace"):
                assert ("spectral", pen, r, step) in runs
    ref = [r for r in knight_rows if r["kernel"].startswith("exact")]
    assert len(ref) == 1 and ref[0]["ratio"] == 1.0 and ref[0]["converged"]
    assert all(r["roi_basis"].startswith("n/a") for r in knight_rows)  # the knight has no ROI


def test_subspace_step_is_monotone_meets_handles_and_not_below_arap(knight_rows):
    sub = [r for r in knight_rows if r["step"] == "subspace"]
    assert len(sub) == 4
    for r in sub:
        trace = np.asarray(r["trace"])
        assert trace.size == r["iterations"] > 1
        assert np.all(np.diff(trace) <= 1e-12 * trace[:-1]), r  # the energy never increases
        assert r["handle"] <= 1e-10
        assert r["ratio"] >= 0.99  # classic ARAP's optimum (ARAP is nonconvex: only roughly)
        assert r["ratio"] == pytest.approx(trace[-1], rel=1e-9)
    # the penalties play no role in the subspace step
    by_r = {}
    for r in sub:
        by_r.setdefault(r["r"], []).append(r["ratio"])
    for ratios in by_r.values():
        assert ratios[0] == pytest.approx(ratios[1], rel=1e-9)


def test_table_and_outputs(knight_rows, tmp_path):
    table = rotation_table(knight_rows)
    header = table.splitlines()[0]
    for _, head, *_ in ROTATION_COLUMNS:
        assert f"| {head} |" in header or header.startswith(f"| {head} ")
    assert len(table.splitlines()) == 2 + len(knight_rows)
    paths = write_rotation(knight_rows, tmp_path / "rot")
    png = tmp_path / "rot" / "trace_knight.png"
    assert png in paths and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = json.loads((tmp_path / "rot" / "rotation.json").read_text())
    assert len(rows) == len(knight_rows) and "trace" in rows[0]
    assert (tmp_path / "rot" / "rotation.md").read_text().startswith("| scene |")


def test_cli_rotation_refuses_a_foreign_folder(tmp_path):
    from arap_gle.cli import main
    (tmp_path / "notes.txt").write_text("mine")
    assert main(["study", "rotation", "knight", "--out", str(tmp_path), "--iterations", "2"]) != 0
