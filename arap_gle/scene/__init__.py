"""Scenes: the TOML format (loader, selections and the ``where`` language, transforms),
the scene model, and running scenes into PLY frames and ``report.json``."""
from .loader import DEFAULT_METHOD, load_scene
from .model import HandleGroup, Scene
from .runner import SceneRun, resolve_method, run_scene
from .transforms import Key, rotation_matrix, trs_matrix

__all__ = ["Scene", "HandleGroup", "Key", "load_scene", "run_scene", "SceneRun", "resolve_method",
           "rotation_matrix", "trs_matrix", "DEFAULT_METHOD"]
