"""Make the pictures of docs/viewer.md: the window of ``arap-gle view`` with its panel,
headless (polyscope's ``openGL3_egl``), driven through the same App methods a click calls.

    python docs/viewer_pictures.py          # writes docs/viewer_edit.png, docs/viewer_face.png
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import polyscope as ps
from PIL import Image

from arap_gle.scene.data import shipped_scene
from arap_gle.viewer import Session
from arap_gle.viewer.app import App

HERE = Path(__file__).resolve().parent
REPO = HERE.parent


def _shot(app, path, ticks=200):
    for _ in range(ticks):
        ps.frame_tick()
        if app.session.done:
            break
    ps.frame_tick()
    ps.screenshot(str(path), transparent_bg=False, include_UI=True)
    # a small PNG: 256 colours are plenty for flat shading and the panel
    Image.open(path).convert("RGB").quantize(256).save(path, optimize=True)
    print(f"wrote {path} ({path.stat().st_size // 1024} KB)")


def main():
    ps.set_allow_headless_backends(True)
    ps.set_use_prefs_file(False)
    ps.set_window_size(1024, 768)
    ps.init("openGL3_egl")
    ps.set_ground_plane_mode("none")
    ps.set_frame_tick_limit_fps_mode("ignore_limits")

    # the knight: a group made with a brush on the chest, moved; the ROI painted around it
    s = Session(shipped_scene("knight"), method={"name": "arap-gle", "iterations": 60, "tol": 1e-7})
    app = App(s).register()
    app.set_click_mode("new group")
    app.set_brush_radius(0.1)
    app.click_vertex(100)
    M = np.eye(4)
    M[2, 3] = 0.08
    s.set_group_transform(app.selected, M)
    app.set_click_mode("paint ROI")
    app.set_brush_radius(0.35)
    app.click_vertex(100)
    app.set_click_mode("add to group")
    _shot(app, HERE / "viewer_edit.png")
    app.unregister()

    # Max Planck from its [view] (the face), with the influence of a vertex on the nose
    s = Session(REPO / "scenes" / "max_planck.toml")
    app = App(s).register()
    app.show_influence(int(s.group("group2").ids[0]))
    _shot(app, HERE / "viewer_face.png", ticks=5)
    app.unregister()


if __name__ == "__main__":
    main()
