"""The viewer on a planar mesh (issue 24), headless: the 2-D view (planar navigation, the
camera looking down z), the session solving 2-D ARAP with the result staying at z = 0, a pick
naming the vertex under the cursor, a non-blank screenshot; and ``arap-gle view`` of the
shipped 2-D scene writing one."""
from __future__ import annotations

import numpy as np
import pytest

from arap_gle.scene.loader import load_scene
from arap_gle.viewer import Session
from conftest import SCENES, run_command

ps = pytest.importorskip("polyscope")

L_SCENE = SCENES / "letter_l_bend.toml"


@pytest.fixture(scope="module")
def polyscope():
    from arap_gle.render.frames import RenderError
    from arap_gle.viewer.app import open_polyscope

    try:
        return open_polyscope(True, 800, 600)
    except (RenderError, RuntimeError) as exc:  # no EGL on this machine
        pytest.skip(f"headless polyscope (openGL3_egl) could not start: {exc}")


def test_viewer_2d_view_solves_and_picks(polyscope):
    from arap_gle.viewer.app import App

    scene = load_scene(L_SCENE)
    assert scene.mesh.dim == 2
    s = Session(scene, method={"name": "arap", "iterations": 100})
    a = App(s, budget=0.05).register()
    try:
        assert ps.get_navigation_style() == "planar"
        for _ in range(300):
            ps.frame_tick()
            if s.done:
                break
        assert s.done and s.result.handle_residual < 1e-10
        assert not np.any(s.U[:, 2])                  # 2 x 2 rotations: z stays 0 exactly
        np.testing.assert_allclose(a.view.drawn(np.arange(scene.mesh.n)), s.U, atol=1e-5)
        # looking down z: the projections of the vertices keep their x order where y agrees
        P = a._project(s.U)
        row = np.flatnonzero(np.abs(s.U[:, 1] - np.median(s.U[:, 1])) < 1e-3)
        if row.size > 1:
            assert np.all(np.diff(P[row[np.argsort(s.U[row, 0])], 0]) > 0)
        # the vertex deepest inside the deformed L (a boundary vertex's pixel may miss it)
        import igl
        rim = np.asarray(igl.boundary_loop(scene.mesh.F))
        depth = np.linalg.norm(s.U[:, None, :2] - s.U[None, rim, :2], axis=2).min(axis=1)
        v0 = int(np.argmax(depth))
        xy = tuple(float(round(c)) for c in a._project(s.U[[v0]])[0])
        v = a.pick_at(xy)
        assert v == v0
        img = ps.screenshot_to_buffer(transparent_bg=False)
        assert len(np.unique(img.reshape(-1, img.shape[-1]), axis=0)) > 10
    finally:
        a.unregister()


def test_view_cli_screenshot_of_the_2d_scene(tmp_path):
    script = tmp_path / "steps.toml"
    script.write_text('[[action]]\ndo = "step"\niterations = 20\n')
    shot = tmp_path / "l.png"
    r = run_command("view", str(L_SCENE), "--script", str(script), "--screenshot", str(shot), timeout=600)
    if r.returncode == 1 and "EGL" in r.stderr:
        pytest.skip(f"no headless polyscope here: {r.stderr[-300:]}")
    assert r.returncode == 0, r.stderr
    assert f"wrote {shot}" in r.stdout and shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
