"""Headless rendering with polyscope (EGL, no window), below scenes, studies and the viewer
(which all import it; it imports none of them):

- :mod:`~arap_gle.render.frames`: screenshots of deformed frames (``arap-gle run --screenshot``),
  the shared headless polyscope and the default camera;
- :mod:`~arap_gle.render.scalar`: meshes coloured by a per-vertex value on one colour scale,
  and its colour bar (the image grids of ``arap-gle report``).
"""
from .frames import (GROUP_COLORS, UP_DIRS, RenderError, default_camera, init_headless, render_frames,
                     save_screenshot)

__all__ = ["RenderError", "render_frames", "default_camera", "init_headless", "save_screenshot",
           "GROUP_COLORS", "UP_DIRS"]
