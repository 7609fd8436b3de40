"""Outputs are true (issue 19, step 7): for every command that writes, an output path that
cannot be written, or an image format polyscope does not write, is exit status 2 with a
message naming the path, before the work starts; and "wrote X" is printed after X exists."""
from __future__ import annotations

import os

import pytest

from conftest import SCENES, run_command

from arap_gle.cli import main as cli_main

SCRIPT = '[[action]]\ndo = "step"\niterations = 2\n'


@pytest.fixture
def blocker(tmp_path):
    """A regular file where a folder is needed (refused for root too)."""
    f = tmp_path / "a_file"
    f.write_text("mine\n")
    return f


def _refused(capsys, argv, path, why, not_in_err=()):
    assert cli_main(argv) == 2, argv
    cap = capsys.readouterr()
    last = cap.err.strip().splitlines()[-1]
    assert last.startswith("arap-gle: error: ") and str(path) in last and why in last, cap.err
    assert "Traceback" not in cap.err and "wrote" not in cap.out, cap
    for s in not_in_err:
        assert s not in cap.err, cap.err
    return cap


@pytest.fixture
def script(tmp_path):
    p = tmp_path / "steps.toml"
    p.write_text(SCRIPT)
    return p


KNIGHT = str(SCENES / "knight.toml")


@pytest.mark.parametrize("name,why", [("view.tiff", "polyscope writes .png, .jpg, .jpeg"),
                                      ("view.bmp", "polyscope writes .png, .jpg, .jpeg"),
                                      ("view", "without an extension")])
def test_view_screenshot_in_a_format_polyscope_does_not_write(tmp_path, capsys, script, name, why):
    shot = tmp_path / name
    cap = _refused(capsys, ["view", KNIGHT, "--script", str(script), "--screenshot", str(shot)], shot, why)
    assert "replayed" not in cap.out and not shot.exists()


def test_view_screenshot_and_out_paths_that_cannot_be_written(tmp_path, capsys, script, blocker):
    for shot, why in ((blocker / "v.png", "is a file, not a folder"),
                      ("/proc/arap_gle_view.png", "does not accept new files"),
                      (tmp_path, "is a folder")):
        cap = _refused(capsys, ["view", KNIGHT, "--script", str(script), "--screenshot", str(shot)], shot, why)
        assert "replayed" not in cap.out
    cap = _refused(capsys, ["view", KNIGHT, "--script", str(script), "--out", str(blocker / "o")], blocker / "o",
                   "is a file, not a folder")
    assert "replayed" not in cap.out
    assert blocker.read_text() == "mine\n"


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_view_screenshot_into_a_read_only_folder(tmp_path, capsys, script):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        _refused(capsys, ["view", KNIGHT, "--script", str(script), "--screenshot", str(ro / "v.png")], ro / "v.png",
                 "not writable")
    finally:
        ro.chmod(0o755)


def test_view_screenshot_wrote_means_written(tmp_path, script):
    """In a subprocess (headless polyscope): a .jpg is written, and "wrote" comes after it."""
    shot = tmp_path / "shots" / "view.jpg"
    r = run_command("view", KNIGHT, "--script", str(script), "--screenshot", str(shot), timeout=600)
    if r.returncode == 1 and "EGL" in r.stderr:
        pytest.skip(f"no headless polyscope here: {r.stderr[-300:]}")
    assert r.returncode == 0, r.stderr
    assert f"wrote {shot}" in r.stdout and shot.read_bytes()[:2] == b"\xff\xd8"  # a JPEG


def test_run_out_that_is_a_file_is_2(tmp_path, capsys, blocker):
    _refused(capsys, ["run", KNIGHT, "--out", str(blocker)], blocker, "not a directory", ["frame 1/"])


def test_report_out_that_is_a_file_or_cannot_be_made_is_2(tmp_path, capsys, blocker):
    for out, why in ((blocker, "not a folder"), (blocker / "rep", "is a file, not a folder"),
                     ("/proc/arap_gle_rep", "does not accept new files")):
        _refused(capsys, ["report", KNIGHT, "--out", str(out)], out, why, ["[compare]"])


def test_study_compare_and_rotation_out_that_cannot_be_made_is_2(tmp_path, capsys, blocker):
    _refused(capsys, ["study", "compare", KNIGHT, "--out", str(blocker / "c")], blocker / "c",
             "is a file, not a folder", ["[compare]"])
    _refused(capsys, ["study", "rotation", "knight", "--out", str(blocker / "r"), "--iterations", "2"],
             blocker / "r", "is a file, not a folder")
    assert not (blocker.parent / "c").exists()


def test_study_compare_of_a_missing_scene_creates_no_folder(tmp_path, capsys):
    assert cli_main(["study", "compare", str(tmp_path / "none.toml"), "--out", str(tmp_path / "c")]) == 2
    assert "none.toml" in capsys.readouterr().err and not (tmp_path / "c").exists()


def test_sweep_out_that_cannot_be_made_is_2(tmp_path, capsys, blocker):
    pytest.importorskip("distributed")
    sweep = tmp_path / "SWEEP.toml"
    sweep.write_text(f'scenes = ["{KNIGHT}"]\nframes = 1\n[[method]]\nname = "naive-laplacian"\n')
    _refused(capsys, ["sweep", str(sweep), "--out", str(blocker / "s"), "--workers", "1"], blocker / "s",
             "is a file, not a folder")


def test_figure_out_that_is_a_file_is_2(tmp_path, capsys, blocker):
    _refused(capsys, ["figure", "fig1", "--out", str(blocker)], blocker, "not a folder")
