"""Polyscope: the interactive editor (``arap-gle view``) and its replayed scripts.

- :mod:`~arap_gle.viewer.session`: :class:`Session`, the GUI-free editing session;
- :mod:`~arap_gle.viewer.roi`: the session's region of interest;
- :mod:`~arap_gle.viewer.save`: a session written back as a scene;
- :mod:`~arap_gle.viewer.script`: action scripts, replayed headless;
- :mod:`~arap_gle.viewer.app`, :mod:`~arap_gle.viewer.panel`, :mod:`~arap_gle.viewer.meshview`:
  the polyscope window, its imgui panel and the drawn mesh (polyscope imported lazily).

Headless screenshots of frames are :mod:`arap_gle.render` (below scenes and the viewer).
"""
from .session import Session

__all__ = ["Session"]
