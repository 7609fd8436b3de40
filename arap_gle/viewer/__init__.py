"""Polyscope: headless screenshots of frames (:mod:`arap_gle.viewer.render`)."""
