"""From a polyscope pick to a mesh vertex: what a click in ``arap-gle view`` selects.

Polyscope's ``ps.pick(screen_coords=...)`` returns a ``PickResult`` naming the structure
under the pixel and, in ``structure_data``, the element: for a surface mesh its
``element_type`` (``"vertex"``, ``"face"``, ...), ``index`` and for a face its
``bary_coords``; for a point cloud the point's ``index``. :func:`vertex_of_pick` maps it to
the mesh's vertex id: a vertex directly, a face to the corner with the largest barycentric
coordinate (the corner nearest the click), a handle point to the vertex it is drawn at.
It needs only the fields it reads, so tests hand it synthetic picks (a
``types.SimpleNamespace``).

Examples
--------
>>> from types import SimpleNamespace as P
>>> import numpy as np
>>> F = np.array([[0, 1, 2], [2, 1, 3]])
>>> surfaces = {"mesh": (None, F)}
>>> vertex_of_pick(P(is_hit=True, structure_name="mesh",
...                  structure_data={"element_type": "vertex", "index": 3}), surfaces)
3
>>> vertex_of_pick(P(is_hit=True, structure_name="mesh", structure_data={
...     "element_type": "face", "index": 1, "bary_coords": np.array([0.2, 0.1, 0.7])}), surfaces)
3
>>> vertex_of_pick(P(is_hit=True, structure_name="handle 0: head",
...                  structure_data={"index": 1}), surfaces, {"handle 0: head": np.array([7, 9])})
9
>>> vertex_of_pick(P(is_hit=False, structure_name="", structure_data={}), surfaces) is None
True
"""
from __future__ import annotations

import numpy as np

__all__ = ["vertex_of_pick"]


def vertex_of_pick(pick, surfaces: dict, clouds: dict | None = None):
    """The mesh vertex a pick selects, or ``None`` (a miss, another structure, an edge).

    Parameters
    ----------
    pick : polyscope ``PickResult`` (``is_hit``, ``structure_name``, ``structure_data``)
    surfaces : dict
        structure name → ``(vertices, F)``: ``vertices`` (k,) the mesh ids of the
        structure's vertices (``None``: the identity), ``F`` (m, 3) its faces in its own
        vertex numbering (for face picks; ``None``: faces are not mapped).
    clouds : dict, optional
        point cloud name → (k,) the mesh ids its points are drawn at (the handle groups).

    Returns
    -------
    int or None
    """
    if not getattr(pick, "is_hit", False):
        return None
    name = getattr(pick, "structure_name", None)
    data = getattr(pick, "structure_data", None) or {}
    if "index" not in data:
        return None
    i = int(data["index"])
    if clouds and name in clouds:
        ids = clouds[name]
        return int(ids[i]) if 0 <= i < len(ids) else None
    if name not in surfaces:
        return None
    vertices, F = surfaces[name]
    kind = data.get("element_type")
    if kind == "vertex":
        local = i
    elif kind == "face" and F is not None and "bary_coords" in data and 0 <= i < len(F):
        local = int(F[i][int(np.argmax(np.asarray(data["bary_coords"], dtype=np.float64)))])
    else:
        return None
    if vertices is None:
        return local
    return int(vertices[local]) if 0 <= local < len(vertices) else None
