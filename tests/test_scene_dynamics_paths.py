"""A scene's ``[dynamics]`` table reaches every path from the scene to a solve (its frames are
time steps there too): a method given by a study or a sweep, the sweep's reference, the
viewer's method switch; a method that runs no dynamics is refused, never run static."""
import numpy as np
import pytest

from arap_gle.errors import SceneError
from arap_gle.scene.loader import load_scene
from arap_gle.scene.runner import run_scene
from arap_gle.scene.solve import scene_solver, solve_frames
from conftest import SCENES, diverge_solves


@pytest.fixture(scope="module")
def gravity():
    return load_scene(SCENES / "bar_gravity.toml")


@pytest.fixture(scope="module")
def frames(gravity):
    return run_scene(gravity, frames=3, progress=False).frames_U


def _solve(solver, scene, n=3):
    return [r.U for r, _ in solve_frames(solver, scene.solver_handles(),
                                         [scene.solver_targets(t) for t in scene.frame_times(n)])]


def test_a_method_table_without_dynamics_gets_the_scenes(gravity, frames):
    params = {k: v for k, v in gravity.method.items() if k != "dynamics"}
    U = _solve(scene_solver(gravity, params), gravity)
    # frames fall under gravity: not the static edit (which stays at rest)
    assert np.abs(frames[-1] - gravity.mesh.V).max() > 1e-2 * gravity.mesh.bbox_diagonal
    for a, b in zip(U, frames):
        assert np.abs(a - b).max() <= 1e-12 * gravity.mesh.bbox_diagonal


def test_a_method_without_dynamics_is_refused(gravity):
    with pytest.raises(SceneError, match=r"bar_gravity.toml: the scene has \[dynamics\].*naive-laplacian"):
        scene_solver(gravity, {"name": "naive-laplacian"})


def test_the_sweep_runs_the_time_steps_and_its_reference_too(gravity, frames, tmp_path):
    from arap_gle.study import sweep as sw

    scene = sw.prepare_scene("bar_gravity.toml", SCENES / "bar_gravity.toml", 3)
    assert scene.dynamics == gravity.dynamics
    got = sw.run_task(scene, {k: v for k, v in gravity.method.items() if k != "dynamics"}, None)
    assert all(r["error"] is None for r in got["rows"])
    assert np.abs(got["U"] - frames[-1]).max() <= 1e-12 * gravity.mesh.bbox_diagonal
    ref = sw.reference_task(scene)
    assert np.abs(np.asarray(ref["U"][-1]) - gravity.mesh.V).max() > 1e-2 * gravity.mesh.bbox_diagonal
    # saved and loaded (a report of the sweep draws it) with its dynamics
    sw.save_scene(tmp_path, scene)
    back = sw.load_scene_file(next((tmp_path / "scenes").glob("*.npz")))
    assert back.dynamics == scene.dynamics


def test_the_viewer_switch_keeps_the_time_steps(gravity):
    from arap_gle.viewer import Session

    s = Session(gravity)
    s.set_method({"name": "arap", "iterations": 50})
    assert s.solver.params["dynamics"] == gravity.dynamics
    with pytest.raises(SceneError, match=r"\[dynamics\]"):
        s.set_method({"name": "gle"})


def test_a_sweep_does_not_step_on_from_a_failed_time_step(gravity, monkeypatch):
    """A failed time step (diverged, handles missed) ends a sweep run of a scene with
    [dynamics]: the next step would integrate the velocity of a failed shape. The later
    frames are rows with an error saying so (a static scene's later frames still run: each is
    its own edit)."""
    from arap_gle.study import sweep as sw

    scene = sw.prepare_scene("bar_gravity.toml", SCENES / "bar_gravity.toml", 4)
    diverge_solves(monkeypatch, lambda k: k == 2)
    got = sw.run_task(scene, {k: v for k, v in gravity.method.items() if k != "dynamics"}, None)
    rows = got["rows"]
    assert [r["frame"] for r in rows] == [0, 1, 2, 3]
    assert rows[0]["error"] is None and rows[1]["stop"] == "diverging"
    for r in rows[2:]:
        assert r["error"].startswith("not run: time step 1 failed (diverging: made to diverge")
    # a static scene goes on after a failed frame (each frame is its own edit)
    static = sw.prepare_scene("knight.toml", SCENES / "knight.toml", 3)
    got = sw.run_task(static, {"name": "arap", "iterations": 5}, None)
    assert [r["error"] for r in got["rows"]] == [None, None, None]


def test_a_sweep_reference_that_fails_a_time_step_is_a_reference_error(monkeypatch):
    """The reference's time steps too: a failed one gives no reference (the runs are then
    recorded without distances) instead of later frames integrated from a failed shape."""
    from arap_gle.study import sweep as sw

    scene = sw.prepare_scene("bar_gravity.toml", SCENES / "bar_gravity.toml", 3)
    diverge_solves(monkeypatch, lambda k: True)
    ref = sw.reference_task(scene)
    assert ref["error"] == "reference failed: time step 0 failed (diverging: made to diverge by the test)"


def test_run_keep_going_stops_at_a_failed_time_step(tmp_path, monkeypatch, capsys):
    """`arap-gle run --keep-going` solves a static scene's frames after a failed one, but a
    failed time step of a [dynamics] scene ends the run (the next step would integrate a failed
    shape's velocity): the report and the error say so, and the exit status is 1."""
    from arap_gle.cli import main as cli_main
    import json

    diverge_solves(monkeypatch, lambda k: k == 2)
    out = tmp_path / "o"
    assert cli_main(["run", str(SCENES / "bar_gravity.toml"), "--frames", "4", "--out", str(out),
                     "--keep-going"]) == 1
    err = capsys.readouterr().err
    assert "frame 2/4" in err and "failed (diverging: made to diverge by the test)" in err
    assert "frames 3..4 were not solved (a dynamics scene's later time steps" in err
    rep = json.loads((out / "report.json").read_text())
    assert rep["frames_solved"] == 2 and rep["failed_frames"] == [1] and rep["stopped_at_failed_step"]
    assert sorted(p.name for p in out.glob("frame_*")) == ["frame_0000.ply"]
