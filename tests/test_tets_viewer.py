"""The viewer on a tet mesh (issue 24 step 1), headless: the boundary surface drawn (every
vertex registered, the boundary triangles), the session solving volumetric ARAP, a pick on
the surface naming a boundary vertex, a non-blank screenshot."""
from __future__ import annotations

import numpy as np
import pytest

from arap_gle.mesh.tetmesh import TetMesh
from arap_gle.scene.loader import load_scene
from arap_gle.viewer import Session
from conftest import SCENES

ps = pytest.importorskip("polyscope")


@pytest.fixture(scope="module")
def polyscope():
    from arap_gle.render.frames import RenderError
    from arap_gle.viewer.app import open_polyscope

    try:
        return open_polyscope(True, 800, 600)
    except (RenderError, RuntimeError) as exc:  # no EGL on this machine
        pytest.skip(f"headless polyscope (openGL3_egl) could not start: {exc}")


def test_viewer_draws_the_boundary_and_picks_on_it(polyscope, tmp_path):
    from arap_gle.viewer.app import App

    scene = load_scene(SCENES / "tet_bar_bend.toml")
    assert isinstance(scene.mesh, TetMesh)
    s = Session(scene, method={"name": "arap", "iterations": 100})
    a = App(s, budget=0.05).register()
    try:
        assert np.array_equal(a.view.F, scene.mesh.boundary_faces)
        for _ in range(200):
            ps.frame_tick()
            if s.done:
                break
        assert s.done and s.result.handle_residual < 1e-10
        ids = np.unique(scene.mesh.boundary_faces)
        np.testing.assert_allclose(a.view.drawn(ids), s.U[ids], atol=1e-5)
        # a pick on the drawn surface is a vertex of the boundary (an interior one is never hit)
        on = ids[np.argmin(np.abs(s.U[ids, 1] - s.U[:, 1].min()) + np.abs(s.U[ids, 0]))]
        xy = tuple(float(round(c)) for c in a._project(s.U[[on]])[0])
        v = a.pick_at(xy)
        assert v is not None and v in set(ids.tolist())
        img = ps.screenshot_to_buffer(transparent_bg=False)
        assert len(np.unique(img.reshape(-1, img.shape[-1]), axis=0)) > 10
    finally:
        a.unregister()
