"""The polyscope editor driven headless (openGL3_egl) through several frame_ticks: a gizmo
moved through polyscope's API, the drawn mesh following the session, the method switched
by the dropdown's code, a click picking a vertex's kernel influence, the ROI split, and
non-blank screenshots; then render.py's screenshots in the same process."""
from __future__ import annotations

import numpy as np
import pytest

from arap_gle.scene.data import shipped_scene
from arap_gle.scene.loader import load_scene
from arap_gle.viewer import Session

ps = pytest.importorskip("polyscope")


@pytest.fixture(scope="module")
def polyscope():
    from arap_gle.viewer.app import open_polyscope
    from arap_gle.render.frames import RenderError

    try:
        return open_polyscope(True, 1024, 768)
    except (RenderError, RuntimeError) as exc:  # no EGL on this machine
        pytest.skip(f"headless polyscope (openGL3_egl) could not start: {exc}")


@pytest.fixture
def app(polyscope):
    from arap_gle.viewer.app import App

    s = Session(shipped_scene("knight"), method={"name": "arap-gle", "iterations": 60, "tol": 1e-7,
                                                 "accelerate": "none"})
    a = App(s, budget=0.02).register()
    yield a
    a.unregister()


def _ticks(n, app=None):
    for _ in range(n):
        ps.frame_tick()
        if app is not None and app.session.done:
            break


def _sample(app):
    return np.arange(0, app.session.mesh.n, 7)


def _assert_drawn(app, atol=1e-5):
    ids = _sample(app)
    np.testing.assert_allclose(app.view.drawn(ids), app.session.U[ids], atol=atol)


class TickClock:
    """A ``time.perf_counter`` that reads 1 ms more at every call: a time budget then runs
    out after a number of clock readings, whatever the machine's speed."""

    def __init__(self, real):
        self.t = real()

    def __call__(self):
        self.t += 1e-3
        return self.t


def _colours(img):
    return len(np.unique(img.reshape(-1, img.shape[-1]), axis=0))


def test_gizmo_drives_the_session_and_the_drawn_mesh(app, monkeypatch):
    import time

    s = app.session
    frames0 = app.frames
    _ticks(3)
    assert app.frames == frames0 + 3  # the callback ran every tick
    _ticks(400, app)
    assert s.done
    _assert_drawn(app)
    before = ps.screenshot_to_buffer(transparent_bg=False)
    # move the gizmo of the selected group ("head") through polyscope's API
    assert app.selected == "head"
    T = np.array(app.gizmo.get_transform(), dtype=np.float64)
    T[:3, 3] += [0.0, 0.08, 0.0]
    app.gizmo.set_transform(T)
    # a frame of the smallest budget, on a clock that passes it at its first reading after an
    # iteration: one iteration, not the 60 (with 20 ms of a real clock the whole solve of this
    # 500-vertex knight fits in one frame)
    app.set_budget(1e-4)
    with monkeypatch.context() as m:
        m.setattr(time, "perf_counter", TickClock(time.perf_counter))
        _ticks(1)
    assert "head" in s.overrides and not s.done and s.stats["iterations"] == 1
    app.set_budget(0.02)
    M = s.overrides["head"]
    head = s.group("head")
    expect = np.array(T, dtype=np.float32).astype(np.float64) @ np.block(
        [[np.eye(3), -head.center[:, None]], [np.zeros((1, 3)), np.ones((1, 1))]])
    np.testing.assert_allclose(M, expect, atol=1e-12)
    _ticks(400, app)
    assert s.done and s.result.iterations == 60
    np.testing.assert_allclose(s.U[head.ids], s.mesh.V[head.ids] @ M[:3, :3].T + M[:3, 3], atol=1e-9)
    _assert_drawn(app)
    after = ps.screenshot_to_buffer(transparent_bg=False)
    assert _colours(after) > 10
    assert (np.abs(after.astype(int) - before.astype(int)).max(axis=-1) > 0).sum() > 100  # it was redrawn


def test_method_dropdown_and_status(app):
    from arap_gle.viewer.panel import status_text

    s = app.session
    app.select_method("gradient")  # what the dropdown's change calls
    _ticks(3)
    assert s.params["name"] == "gradient" and s.done and s.result.converged
    assert "converged" in status_text(s)
    _assert_drawn(app)
    app.select_method("arap-gle")  # kept parameters come back (iterations, tol)
    assert s.params["iterations"] == 60
    with pytest.raises(ValueError, match="unknown method"):
        app.select_method("no-such-method")
    app.apply_method({"name": "arap-gle", "kernel": {"type": "spectral", "r": 0}})
    assert "r must be" in app.message and s.params["name"] == "arap-gle"  # shown, nothing changed


def test_click_shows_kernel_influence(app):
    import polyscope.imgui as psim

    _ticks(400, app)  # converged: the mesh stands still under the mouse
    xy = tuple(float(round(c)) for c in app._project(app.session.U[[100]])[0])  # on the chest
    expect = ps.pick(screen_coords=xy)
    assert expect.is_hit and expect.structure_name == "mesh"
    io = psim.GetIO()
    io.AddMousePosEvent(*xy)
    ps.frame_tick()
    io.AddMouseButtonEvent(0, True)
    ps.frame_tick()
    io.AddMouseButtonEvent(0, False)
    ps.frame_tick()
    v = expect.structure_data["index"]
    assert app.picked == v and app.color_mode == "influence"
    assert app.view.sm.bound_instance.has_quantity_buffer_type("kernel influence", "values")[0]
    np.testing.assert_allclose(app.view.quantities["kernel influence"][1], app.session.influence(v))


def test_compare_roi_discard_and_screenshot(app, tmp_path):
    s = app.session
    app.apply_method({"name": "arap", "iterations": 30})
    app.set_compare("gradient", "distance")
    _ticks(5)
    assert app.compare.result is not None and app.color_mode == "distance to compare"
    app.set_compare("gradient", "beside")
    _ticks(3)
    assert app.compare_view is not None
    ids = np.arange(0, s.mesh.n, 11)
    np.testing.assert_allclose(app.compare_view.drawn(ids), app.compare.U[ids], atol=1e-5)
    app.set_compare(None)
    app.set_roi(grow=4)
    assert s.roi is not None and app.color_mode == "ROI"
    _ticks(400, app)
    out = np.setdiff1d(np.arange(s.mesh.n), s.roi)
    np.testing.assert_allclose(s.U[out], s.mesh.V[out], atol=1e-12)  # fixed (hard handles)
    _assert_drawn(app)
    app.discard()
    assert s.roi is None and not s.overrides
    ps.frame_tick()
    _assert_drawn(app)
    p = app.screenshot(tmp_path / "view.png", include_ui=True)
    assert p.stat().st_size > 1000
    saved = app.save_scene(tmp_path / "saved.toml")
    assert saved is not None and "[view]" in saved.read_text()


def test_roi_split_draws_the_same_mesh(polyscope, monkeypatch):
    from arap_gle.viewer import meshview
    from arap_gle.viewer.app import App

    monkeypatch.setattr(meshview, "SPLIT_MIN_VERTICES", 0)  # the knight is small
    monkeypatch.setattr(meshview, "SPLIT_MAX_FRACTION", 1.0)
    s = Session(shipped_scene("knight"), method={"name": "arap", "iterations": 20})
    s.set_roi(grow=3)
    a = App(s, budget=0.05).register()
    try:
        assert a.view.split and a.view.dyn_v.size < s.mesh.n
        _ticks(30, a)
        assert s.done
        _assert_drawn(a)
        # a pick on either part maps back to the mesh's vertex
        r = ps.pick(screen_coords=tuple(a._project(s.U[[100]])[0]))
        v = a.view.vertex_of(r)
        assert v is not None and 0 <= v < s.mesh.n
        # new targets for a group that moves already: the same ROI, so the mesh is not
        # registered again (only the ROI part's positions are updated)
        sm, roi = a.view.sm, s.roi
        M = np.eye(4)
        M[1, 3] = 0.03
        s.set_group_transform("head", M @ s.group_transform("head"))
        _ticks(30, a)
        assert s.roi is roi and a.view.sm is sm and s.done
        _assert_drawn(a)
    finally:
        a.unregister()


def test_render_frames_after_the_viewer(polyscope, tmp_path):
    from arap_gle.mesh.shapes import icosphere
    from arap_gle.render.frames import render_frames

    mesh = icosphere(2)
    paths = render_frames(mesh, [mesh.V, 1.1 * mesh.V], tmp_path)
    assert all(p.stat().st_size > 1000 for p in paths)


def test_play_steps_through_the_frames(app):
    s = app.session
    app.set_time(0.0)
    app.play_seconds = 0.0  # next frame at every tick
    app.play(True)
    times = []
    for _ in range(40):
        ps.frame_tick()
        times.append(s.t)
        if not app.playing:
            break
    assert not app.playing and s.t == 1.0
    assert len(set(times)) == s.scene.frames - 1  # every frame after t = 0 was shown


def test_the_screenshot_button_says_wrote_only_when_the_file_is_there(app, tmp_path):
    from arap_gle.viewer.panel import take_screenshot

    assert take_screenshot(app, tmp_path / "v.png") == f"wrote {tmp_path / 'v.png'}"
    assert (tmp_path / "v.png").stat().st_size > 1000
    for bad, why in ((tmp_path / "v.tiff", "polyscope writes .png, .jpg, .jpeg"),
                     (tmp_path / "v.png" / "x.png", "is a file, not a folder"),
                     ("/proc/arap_gle_shot.png", "does not accept new files")):
        msg = take_screenshot(app, bad)
        assert msg.startswith("screenshot not written: ") and why in msg and str(bad) in msg, msg
    assert not (tmp_path / "v.tiff").exists()


def test_the_scripted_screenshot_frames_the_moved_positions(polyscope, tmp_path):
    """A group moved far: the default camera (a scene without [view]) frames the current
    positions, not the rest pose, so every vertex is in the picture."""
    from arap_gle.viewer.app import App

    s = Session(shipped_scene("knight"), method={"name": "arap", "iterations": 30})
    s.camera = None  # as a scene without a [view] table
    M = np.eye(4)
    M[0, 3] = 3.0 * s.mesh.bbox_diagonal  # the head far to the side
    s.set_group_transform("head", M)
    s.step()
    a = App(s, budget=0.05, live=False).register()
    try:
        ps.frame_tick()
        xy = a._project(s.U)
        w, h = ps.get_window_size()
        assert (xy[:, 0] >= 0).all() and (xy[:, 0] < w).all() and (xy[:, 1] >= 0).all() and (xy[:, 1] < h).all()
    finally:
        a.unregister()


def test_mouse_edits_groups_and_roi(app, tmp_path):
    """The click modes (issue 23 step 4): each click is a Session action; the handle points
    are drawn again after a group edit, the ROI colours after a paint; errors go to the
    status line."""
    s = app.session
    _ticks(400, app)  # converged: the mesh stands still under the mouse
    own = np.zeros(s.mesh.n, bool)
    for g in s.groups:
        own[g.ids] = True
    free = np.flatnonzero(~own)
    # a real click (polyscope's pick) in "new group" mode makes a group of the vertex under it
    app.set_click_mode("new group")
    v = int(free[60])
    xy = tuple(float(round(c)) for c in app._project(s.U[[v]])[0])
    hit = app.view.vertex_of(ps.pick(screen_coords=xy))
    assert hit is not None
    app.pick_at(xy)
    name = app.selected
    assert name == "#4" and s.group(name).ids.tolist() == [hit] and app.click_mode == "add to group"
    app.set_brush_radius(0.1)
    app.click_vertex(hit)
    assert np.array_equal(s.group(name).ids, s.brush(0.1, center=hit)) and s.group(name).ids.size > 2
    app.set_click_mode("remove from group")
    app.set_brush_radius(0.0)
    w = int(s.group(name).ids[-1])
    app.click_vertex(w)
    assert w not in s.group(name).ids
    n_before = s.group(name).ids.size
    app.grow_group(rings=1)
    assert s.group(name).ids.size > n_before
    ps.frame_tick()
    pc, cloud = app._clouds[3]
    assert pc.get_name() == "handle 3: no. 4" and np.array_equal(cloud, s.group(name).ids)
    # a click on a vertex of another group: the error is shown, nothing changes
    app.set_click_mode("add to group")
    head0 = int(s.group("head").ids[0])
    app.click_vertex(head0)
    assert "already in group 'head'" in app.message
    # paint the ROI, grow it, erase a vertex
    app.set_click_mode("paint ROI")
    app.set_brush_radius(0.2)
    app.click_vertex(head0)
    assert s.roi is not None and app.color_mode == "ROI"
    size = s.roi.size
    app.grow_roi(1)
    assert s.roi.size > size
    app.set_click_mode("erase ROI")
    app.set_brush_radius(0.0)
    far = int(np.setdiff1d(s.roi, np.concatenate([g.ids for g in s.groups]))[0])
    app.click_vertex(far)
    assert far not in s.roi
    app.remove_group(name)
    assert name not in [g.name for g in s.groups]
    _ticks(400, app)
    _assert_drawn(app)
    out = np.setdiff1d(np.arange(s.mesh.n), s.roi)
    np.testing.assert_allclose(s.U[out], s.mesh.V[out], atol=1e-12)
    with pytest.raises(ValueError, match="click mode"):
        app.set_click_mode("lasso")
    app.frame_view()
    saved = load_scene(app.save_scene(tmp_path / "mouse.toml"))
    assert np.array_equal(Session(saved, method={"name": "arap", "iterations": 1}).roi, s.roi)


def test_camera_frames_the_current_positions(polyscope):
    """A group moved far (two diagonals) stays in the picture: the default camera is made
    from the current positions, at registration and by "frame view"."""
    from arap_gle.viewer.app import App

    s = Session(shipped_scene("knight"), method={"name": "arap", "iterations": 10})
    s.camera = None  # the scene's [view] would win
    d = float(s.mesh.bbox_diagonal)
    M = np.eye(4)
    M[0, 3] = 2.0 * d
    s.set_group_transform("head", M @ s.group_transform("head"))
    s.step()
    a = App(s, live=False).register()
    try:
        w, h = ps.get_window_size()
        for _ in range(2):
            xy = a._project(s.U[s.group("head").ids])
            assert (xy[:, 0] > 0).all() and (xy[:, 0] < w).all() and (xy[:, 1] > 0).all() and (xy[:, 1] < h).all()
            # the rest pose's camera would not hold it: the moved head is beyond its frame
            ps.look_at((0.5, 0.5, 0.5 + 1.6 * d), (0.5, 0.5, 0.5))
            assert (a._project(s.U[s.group("head").ids])[:, 0] > w).any()
            a.frame_view()
    finally:
        a.unregister()
