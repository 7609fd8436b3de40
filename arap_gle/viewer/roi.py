"""How a saved session scene reproduces the session's region of interest.

The session makes its ROI as a scene does (:func:`arap_gle.scene.roi.build_roi`: the
groups that do not move are its boundary unless ``fixed_groups = "handles"``, intersected
with a region), so a saved scene needs only the ROI's vertices as its region: the
complement of its unmoving groups intersected with them is the same ROI again.

Examples
--------
>>> import numpy as np
>>> roi_scene_tables(np.array([3, 4, 5]), "boundary")
{'roi': {'select': {'ids': [3, 4, 5]}}}
>>> roi_scene_tables(None, "handles")
{'roi': {'fixed_groups': 'handles'}}
>>> roi_scene_tables(None, "boundary")
{}
"""
from __future__ import annotations

__all__ = ["roi_scene_tables"]


def roi_scene_tables(roi_vertices, fixed_groups: str) -> dict:
    """The top-level tables (``{"roi": {...}}`` or ``{}``) that make a saved scene's ROI the
    session's: ``roi_vertices`` (sorted ids, or ``None`` for none) and what unmoving groups
    are (``"boundary"`` or ``"handles"``)."""
    tab = {}
    if roi_vertices is not None:
        tab["select"] = {"ids": [int(v) for v in roi_vertices]}
    if fixed_groups != "boundary":
        tab["fixed_groups"] = fixed_groups
    return {"roi": tab} if tab else {}
