"""Scenes: the TOML format (loader, selections and the ``where`` language, transforms),
the scene model, the one way from a scene to a solve (:mod:`~arap_gle.scene.solve`), and
running scenes into PLY frames and ``report.json``."""
from .loader import DEFAULT_METHOD, load_scene
from .model import HandleGroup, Scene
from .runner import SceneRun, resolve_method, run_scene
from .solve import frame_status, scene_solver, solve_frames, solver_for
from .transforms import Key, rotation_matrix, trs_matrix

__all__ = ["Scene", "HandleGroup", "Key", "load_scene", "run_scene", "SceneRun", "resolve_method",
           "scene_solver", "solver_for", "solve_frames", "frame_status",
           "rotation_matrix", "trs_matrix", "DEFAULT_METHOD"]
