"""The viewer's GUI-free session (arap_gle.viewer.Session), its scene writer and its action
scripts: the same positions as run_scene / Editor.solve, saved scenes that reproduce the
session, and bad actions that raise the loader's errors and change nothing."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from arap_gle.errors import HandleError, SceneError
from arap_gle.kernels.exact import ExactKernel
from arap_gle.methods.editor import Editor
from arap_gle.scene.data import shipped_scene
from arap_gle.scene.loader import load_scene
from arap_gle.scene.runner import run_scene
from arap_gle.viewer import Session
from arap_gle.viewer.script import load_script, replay

from conftest import REPO

ARAP = {"name": "arap", "iterations": 30}
EDITOR = {"name": "arap-gle", "iterations": 40, "tol": 1e-7}


@pytest.fixture(scope="module")
def knight():
    return load_scene(shipped_scene("knight"))


def _tol(scene):
    return 1e-9 * scene.mesh.bbox_diagonal


def _shift(dy):
    M = np.eye(4)
    M[1, 3] = dy
    return M


@pytest.mark.parametrize("params", [ARAP, EDITOR], ids=["arap", "arap-gle"])
def test_session_equals_run_scene(knight, params):
    s = Session(knight, method=params)
    res = s.step()  # no budget: to the method's limit or convergence, from the rest pose
    scene = load_scene(shipped_scene("knight"))
    scene.method = dict(params)
    run = run_scene(scene, frames=1, progress=False)
    assert res.iterations == run.results[0].iterations
    assert np.abs(s.U - run.frames_U[0]).max() <= _tol(knight)


@pytest.mark.parametrize("params", [
    {"name": "gle", "kernel": {"type": "spectral", "r": 30, "penalty": "bilaplacian"}, "gamma": 1e-3},
    {"name": "gle", "kernel": {"type": "exact", "penalty": "bilaplacian"}},
    {"name": "arap-gle", "iterations": 30, "tol": 0.0},
], ids=["gle-spectral", "gle-exact-bilaplacian", "arap-gle"])
def test_session_makes_the_scenes_roi(params):
    """paper_fig1's fixed south pole is the ROI's boundary in run_scene; the session makes
    the same ROI (so the same Dirichlet basis for a spectral kernel), and its saved scene
    reproduces it."""
    scene = load_scene(shipped_scene("paper_fig1"))
    assert scene.roi is not None
    s = Session(scene, method=params)
    assert np.array_equal(s.roi, scene.roi.vertices)
    res = s.step()
    ref = load_scene(shipped_scene("paper_fig1"))
    ref.method = dict(params)
    run = run_scene(ref, frames=1, progress=False)
    assert np.abs(res.U - run.frames_U[0]).max() <= _tol(scene)
    assert s.params["kernel"]["penalty"] == params.get("kernel", {"penalty": "gradient"})["penalty"]
    # giving the fixed pole a transform makes it a moving handle: no ROI any more
    s.set_group_transform("south pole", _shift(0.0))
    assert s.roi is None


def test_set_group_transform_equals_editor_solve(knight):
    s = Session(knight, method=EDITOR)
    M = _shift(0.1) @ s.group_transform("head")
    s.set_group_transform("head", M)
    res = s.step()
    H = knight.handles()
    C = knight.targets(1.0)
    head = knight.groups[0]
    C[:head.ids.size] = knight.mesh.V[head.ids] @ M[:3, :3].T + M[:3, 3]
    ref = Editor(knight.mesh, ExactKernel(knight.mesh, "gradient")).solve(H, C, iterations=40, tol=1e-7)
    assert res.iterations == ref.iterations
    assert np.abs(s.U - ref.U).max() <= _tol(knight)
    np.testing.assert_allclose(s.U[head.ids], C[:head.ids.size], atol=1e-12)


def test_step_budget_continues_the_run(knight, monkeypatch):
    import time

    s = Session(knight, method={"name": "arap", "iterations": 400, "tol": 0.0, "accelerate": "none"})
    with monkeypatch.context() as m:
        # a clock 1 ms further at every reading: the budget is spent after the first iteration
        # on any machine
        clock = [time.perf_counter()]

        def tick():
            clock[0] += 1e-3
            return clock[0]

        m.setattr(time, "perf_counter", tick)
        first = s.step(seconds=1e-4).iterations
    assert first == 1
    again = s.step(iterations=5).iterations
    assert again == first + 5  # the same run goes on, warm
    s.step()
    assert s.done and s.result.iterations == 400
    assert s.step(seconds=0.01).iterations == 400  # nothing left to do


def test_session_at_time_t(knight):
    s = Session(knight, method=ARAP)
    s.set_time(0.5)
    res = s.step()
    from arap_gle.methods.arap import arap
    ref = arap(knight.mesh, knight.handles(), knight.targets(0.5), iterations=30)
    assert np.abs(res.U - ref.U).max() <= _tol(knight)


@pytest.mark.parametrize("t", [1.0, 0.5])
def test_save_scene_then_run_scene_reproduces(knight, tmp_path, t):
    s = Session(knight, method=ARAP)
    s.set_time(t)
    s.set_group_transform("foot1", _shift(0.05) @ s.group_transform("foot1"))
    free = np.setdiff1d(np.arange(knight.mesh.n), knight.handles())
    s.add_group([int(free[3]), int(free[1])], name="extra")
    s.set_group_transform("extra", _shift(-0.02))
    s.set_roi(grow=6)
    res = s.step()
    path = s.save_scene(tmp_path / "sub" / "saved.toml")
    saved = load_scene(path)
    assert [g.name for g in saved.groups][:4] == ["head", "foot1", "foot2", "extra"]
    run = run_scene(saved, frames=1, progress=False)
    assert run.results[0].iterations == res.iterations
    assert np.abs(run.frames_U[0] - s.U).max() <= _tol(knight)
    # outside the ROI nothing moved
    out = np.setdiff1d(np.arange(knight.mesh.n), s.roi)
    assert out.size > 0 and np.array_equal(s.U[out], knight.mesh.V[out])


def test_save_scene_refuses_inputs_and_keeps_generators(knight, tmp_path):
    s = Session(knight, method=ARAP)
    for p in knight.input_paths:
        with pytest.raises(SceneError, match="input file"):
            s.save_scene(p)
    bar = Session(shipped_scene("bar_bend"), method={"name": "arap", "iterations": 3})
    doc = (bar.save_scene(tmp_path / "bar.toml")).read_text()
    assert 'generate = "bar"' in doc


def _state(s):
    return (s.params, [(g.name, g.ids.tolist()) for g in s.groups], sorted(s.overrides), s.t,
            None if s.roi is None else s.roi.tolist(), s.U.copy(), s.revision, s.solver)


def _same(a, b):
    assert a[:5] == b[:5] and np.array_equal(a[5], b[5]) and a[6] == b[6] and a[7] is b[7]


def test_bad_actions_raise_and_change_nothing(knight):
    s = Session(knight, method=ARAP)
    s.set_group_transform("head", _shift(0.1))
    s.set_roi(grow=10)
    s.step(iterations=3)
    before = _state(s)
    n = knight.mesh.n
    bad = [
        (SceneError, "did you mean 'head'", lambda: s.set_group_transform("haed", np.eye(4))),
        (SceneError, "last row", lambda: s.set_group_transform("head", [[1, 0, 0, 0]] * 4)),
        (SceneError, "4x4", lambda: s.set_group_transform("head", [[1, 0], [0, 1]])),
        (SceneError, "finite", lambda: s.set_group_transform("head", np.full((4, 4), np.nan))),
        (HandleError, "non-finite target", lambda: s.set_group_transform(
            "head", [[1e308] * 4, [1e308] * 4, [1e308] * 4, [0, 0, 0, 1]])),  # overflows
        (SceneError, "did you mean 'foot", lambda: s.reset_group("foot")),
        (SceneError, "unknown group", lambda: s.remove_group("nobody")),
        (HandleError, "out of range", lambda: s.add_group([0, n])),
        (HandleError, "twice", lambda: s.add_group([7, 7])),
        (HandleError, "already in group 'head'", lambda: s.add_group([int(knight.groups[0].ids[0])])),
        (SceneError, "already used", lambda: s.add_group([int(np.setdiff1d(np.arange(n), knight.handles())[0])], name="head")),
        (HandleError, "out of range", lambda: s.influence(n)),
        (HandleError, "integer", lambda: s.influence(1.5)),
        (SceneError, r"in \[0, 1\]", lambda: s.set_time(1.5)),
        (SceneError, "did you mean 'arap-gle'", lambda: s.set_method({"name": "arap-gel"})),
        (SceneError, "unknown key 'iteration'", lambda: s.set_method({"name": "arap", "iteration": 3})),
        (ValueError, "r must be", lambda: s.set_method({"name": "arap-gle", "kernel": {"type": "spectral", "r": 0}})),
        (ValueError, "iterations", lambda: s.set_method({"name": "arap", "iterations": -1})),
        (SceneError, "one ROI kind", lambda: s.set_roi(grow=1, distance=0.1)),
        (HandleError, "out of range", lambda: s.set_roi(vertices=[0, n + 3])),
        (SceneError, "distance", lambda: s.set_roi(distance=-1.0)),
        (SceneError, "seconds", lambda: s.step(seconds=0)),
    ]
    for cls, match, fn in bad:
        with pytest.raises(cls, match=match) as info:
            fn()
        assert str(knight.path) in str(info.value)  # names the scene and the action
        _same(before, _state(s))
    # and the session still works
    s.step(iterations=1)
    assert s.result.iterations == 4


def test_influence_is_the_kernel_column(knight):
    s = Session(knight, method={"name": "arap-gle", "kernel": {"type": "spectral", "r": 20}, "gamma": 1e-3,
                                "iterations": 2})
    w = s.influence(17)
    ker = s.solver.state["kernel"]
    np.testing.assert_allclose(w, ker.columns(np.array([17]))[:, 0], atol=1e-14)
    s.set_method(ARAP)
    w = s.influence(17)
    ref = ExactKernel(knight.mesh, "gradient").columns(np.array([17]))[:, 0]
    np.testing.assert_allclose(w, ref, atol=1e-12)
    s.set_method({"name": "naive-laplacian"})
    ref = ExactKernel(knight.mesh, "bilaplacian").columns(np.array([17]))[:, 0]
    np.testing.assert_allclose(s.influence(17), ref, atol=1e-12)


def test_method_switch_keeps_solvers(knight):
    s = Session(knight, method=ARAP)
    first = s.solver
    s.set_method({"name": "gradient"})
    s.step()
    assert s.result.converged
    s.set_method(ARAP)
    assert s.solver is first  # made once per parameters


def test_remove_and_discard(knight):
    s = Session(knight, method=ARAP)
    s.remove_group("foot2")
    assert [g.name for g in s.groups] == ["head", "foot1"]
    s2 = Session(knight, method=ARAP)
    s2.remove_group("head")
    s2.remove_group("foot1")
    with pytest.raises(SceneError, match="at least one"):
        s2.remove_group("foot2")
    s.set_group_transform("head", _shift(0.2))
    s.step(iterations=2)
    s.discard()
    assert [g.name for g in s.groups] == ["head", "foot1", "foot2"] and not s.overrides
    assert np.array_equal(s.U, knight.mesh.V)


def _write(tmp_path, text, name="actions.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_script_errors_name_the_file_and_the_action(tmp_path):
    cases = [
        ('[[action]]\ndo = "set_grup_transform"\n', "#1.*did you mean 'set_group_transform'"),
        ('[[action]]\ndo = "step"\n[[action]]\ndo = "step"\nsecond = 1\n', "#2.*unknown key 'second'.*did you mean 'seconds'"),
        ('[[action]]\ndo = "set_group_transform"\ngroup = "head"\n', "#1.*missing matrix"),
        ('[action]\ndo = "step"\n', r"\[\[action\]\]"),
        ('[[action]]\nstep = 1\n', "missing do"),
    ]
    for text, match in cases:
        p = _write(tmp_path, text)
        with pytest.raises(SceneError, match=match) as info:
            load_script(p)
        assert str(p) in str(info.value)


def test_script_replay_and_its_errors(knight, tmp_path):
    p = _write(tmp_path, """
[[action]]
do = "set_group_transform"
group = "head"
matrix = [[1, 0, 0, 0], [0, 1, 0, 0.1], [0, 0, 1, 0], [0, 0, 0, 1]]
[[action]]
do = "step"
iterations = 4
[[action]]
do = "set_group_transform"
group = "hed"
matrix = [[1, 0, 0, 0], [0, 1, 0, 0.1], [0, 0, 1, 0], [0, 0, 0, 1]]
""")
    s = Session(knight, method=ARAP)
    with pytest.raises(SceneError, match=r"actions.toml: \[\[action\]\] #3 .*did you mean 'head'"):
        replay(s, load_script(p), p)
    assert s.result.iterations == 4 and list(s.overrides) == ["head"]


def _cli(*args, cwd, env_drop=("DISPLAY", "WAYLAND_DISPLAY")):
    env = {k: v for k, v in os.environ.items() if k not in env_drop}
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    return subprocess.run([sys.executable, "-m", "arap_gle", "view", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


def test_cli_view_script_out(knight, tmp_path):
    p = _write(tmp_path, """
[[action]]
do = "set_method"
params = { name = "arap", iterations = 30, tol = 0.0 }  # 30 asked, no tolerance: exit 0
[[action]]
do = "set_group_transform"
group = "head"
matrix = [[1, 0, 0, 0], [0, 1, 0, 0.1], [0, 0, 1, 0], [0, 0, 0, 1]]
[[action]]
do = "step"
[[action]]
do = "save_scene"
path = "saved.toml"
""")
    r = _cli(str(shipped_scene("knight")), "--script", str(p), "--out", str(tmp_path / "out"), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    rep = json.loads((tmp_path / "out" / "report.json").read_text())
    assert rep["generator"] == "arap-gle" and rep["frames"][0]["iterations"] == 30
    from arap_gle.mesh.io import load_mesh
    # the input's format (the knight is an OFF file), at full precision
    assert rep["frames"][0]["file"] == "frame_0000.off"
    assert not (tmp_path / "out" / "frame_0000.ply").exists()
    U = load_mesh(tmp_path / "out" / "frame_0000.off").V
    s = Session(knight, method=ARAP)
    s.set_group_transform("head", _shift(0.1))
    s.step()
    assert np.abs(U - s.U).max() <= _tol(knight)
    assert (tmp_path / "saved.toml").is_file()  # relative to the script


def test_cli_view_without_display_says_how(tmp_path):
    r = _cli(str(shipped_scene("knight")), cwd=tmp_path)
    assert r.returncode == 1
    assert "no display" in r.stderr and "--script" in r.stderr
    assert "Traceback" not in r.stderr and "Exception ignored" not in r.stderr
    r = _cli("--out", str(tmp_path / "o"), cwd=tmp_path)
    assert r.returncode == 2 and "--script" in r.stderr


def test_cli_view_with_an_unusable_display(tmp_path):
    env_display = {"DISPLAY": ":99"}  # no X server there
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env.update(env_display, PYTHONPATH=str(REPO) + os.pathsep + env.get("PYTHONPATH", ""))
    r = subprocess.run([sys.executable, "-m", "arap_gle", "view"], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 1
    assert "cannot open a window" in r.stderr and "--script" in r.stderr
    assert "Traceback" not in r.stderr and "Exception ignored" not in r.stderr


# ---------------------------------------------------------------- new targets for the same run
def test_same_handles_new_transform_retargets_the_run(knight):
    """A transform or time change that moves only the targets of the same handles gives the
    editor's current run the new targets (EditRun.retarget) instead of a new run: the same
    positions as retargeting an editor run by hand; other changes and methods begin anew."""
    s = Session(knight, method=EDITOR)
    ed = s.solver.state["editor"]
    s.step(iterations=3)
    sets, run = ed.stats["handle_sets"], s._run
    M = _shift(0.1) @ s.group_transform("head")
    s.set_group_transform("head", M)
    assert s.stats["retargeted"] and s._run is run and run.retargets == 1
    assert ed.stats["handle_sets"] == sets
    res = s.step()
    assert res.iterations <= EDITOR["iterations"]  # counted from the new targets
    # by hand: the same run, the same targets
    H = knight.handles()
    C0, C1 = knight.targets(1.0), knight.targets(1.0)
    head = knight.groups[0]
    C1[:head.ids.size] = knight.mesh.V[head.ids] @ M[:3, :3].T + M[:3, 3]
    ref = Editor(knight.mesh).begin(H, C0, iterations=40, tol=1e-7)
    ref.step(3)
    ref.retarget(C1)
    out = ref.run()
    assert res.iterations == out.iterations
    assert np.abs(s.U - out.U).max() <= _tol(knight)
    np.testing.assert_allclose(s.U[head.ids], C1[:head.ids.size], atol=1e-12)
    # a converged run goes on with the time's targets too
    assert s.done
    s.set_time(0.5)
    assert s.stats["retargeted"] and not s.done and s._run is run
    # a new handle set, a method switch: new runs
    s.step(iterations=2)
    s.add_group([int(np.setdiff1d(np.arange(knight.mesh.n), H)[0])])
    assert not s.stats["retargeted"] and s._run is not run
    s.step(iterations=2)
    s.set_method({**EDITOR, "iterations": 41})
    assert not s.stats["retargeted"]


def test_methods_without_retarget_begin_anew(knight):
    for params in (ARAP, {"name": "gradient"}):
        s = Session(knight, method=params)
        s.step(iterations=2)
        run = s._run
        s.set_group_transform("head", _shift(0.05) @ s.group_transform("head"))
        assert not s.stats["retargeted"] and s._run is not run


def test_bad_targets_for_a_retarget_change_nothing(knight):
    s = Session(knight, method=EDITOR)
    s.step(iterations=3)
    before, it = _state(s), s._run.iterations
    with pytest.raises(HandleError, match="non-finite target") as info:
        s.set_group_transform("head", [[1e308] * 4, [1e308] * 4, [1e308] * 4, [0, 0, 0, 1]])
    assert str(knight.path) in str(info.value)
    _same(before, _state(s))
    assert s._run.iterations == it and s._run.retargets == 0
    assert s.step(iterations=1).iterations == 4  # the run goes on


def test_an_unchanged_roi_is_kept_across_target_changes():
    """Moving a group that already moves keeps the ROI object (the viewer then does not
    register its mesh again); a change of which groups move makes the ROI anew."""
    scene = load_scene(shipped_scene("paper_fig1"))
    s = Session(scene, method={"name": "arap-gle", "iterations": 10})
    roi = s.roi
    moving = [g.name for g in s.groups if g.moving]
    s.step(iterations=2)
    s.set_group_transform(moving[0], _shift(0.01) @ s.group_transform(moving[0]))
    assert s.roi is roi and s.stats["retargeted"]
    s.set_time(0.5)
    assert s.roi is roi
    fixed = [g.name for g in s.groups if not g.moving]
    s.set_group_transform(fixed[0], _shift(0.0))  # the fixed pole moves: no ROI any more
    assert s.roi is None and not s.stats["retargeted"]


def test_deferred_local_step_positions_and_final_result(knight):
    """step(defer_local=True) shows the iteration's positions before its local step (the
    same as a plain step's), makes the result when asked, and a run ended from deferred
    steps equals one ended from plain ones."""
    plain = {**EDITOR, "accelerate": "none"}  # Anderson's runs cannot defer (checked below)
    a = Session(knight, method=plain)
    b = Session(knight, method=plain)
    for k in range(4):
        ra = a.step(iterations=1)
        rb = b.step(iterations=1, defer_local=True)
        assert rb is None and ra.iterations == k + 1
        assert np.abs(a.U - b.U).max() <= _tol(knight)
    assert b.result.iterations == 4  # made when asked (the deferred local step with it)
    assert np.abs(b.result.U - a.U).max() <= _tol(knight)
    a.step(iterations=1)
    assert b.step(iterations=1, defer_local=True) is None  # left deferred: new targets come
    M = _shift(0.05) @ a.group_transform("head")
    a.set_group_transform("head", M)
    b.set_group_transform("head", M)
    ra, rb = a.step(), b.step()
    assert rb is not None and ra.iterations == rb.iterations
    assert np.abs(a.U - b.U).max() <= _tol(knight)
    # methods whose runs cannot defer step as usual
    c = Session(knight, method=ARAP)
    assert c.step(iterations=2, defer_local=True).iterations == 2
    with pytest.raises(SceneError, match="defer_local"):
        c.step(defer_local="yes")
