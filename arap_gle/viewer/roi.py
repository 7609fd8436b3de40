"""The region of interest of a viewer session: which vertices may move.

Vertices outside the ROI keep their rest positions. Until the methods take an ROI
themselves, the session imposes it the exact way every method understands: the outside
vertices become extra hard handles whose targets are their rest positions
(:func:`fixed_outside`). That is exact (a fixed vertex *is* a hard constraint at its rest
position) but slow for large fixed regions: every fixed vertex is a handle (with γ > 0 the
handles, and so the fixed vertices, are soft, as every handle of that method).

:data:`ROI_IN_SOLVER` says which of the two the session does; when it is true the
session passes the ROI to the solver (``arap_gle.viewer.session._make_solver``) and
adds no handles.

The specification is the one of a scene's ``[roi]`` table, exactly one of

- ``vertices = [ids]``: these vertices;
- ``select = { ... }``: any selection of a ``[[handle]]`` table (``ids``, ``dmat``,
  ``where``, ``nearest``, ``box``);
- ``grow = k``: the handle vertices and every vertex within ``k`` edges of one;
- ``distance = d``: every vertex within Euclidean distance ``d`` (rest pose) of a handle
  vertex.

The handle vertices always belong to the ROI (a handle outside it would be fixed twice).

Examples
--------
>>> import numpy as np
>>> from arap_gle.mesh.shapes import icosphere
>>> from arap_gle.scene.context import Where
>>> mesh = icosphere(2)
>>> roi = resolve_roi(mesh, np.array([0]), Where("x"), grow=1)
>>> int(roi.size), bool(0 in roi)
(6, True)
>>> int(fixed_outside(mesh.n, roi).size) == mesh.n - 6
True
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import scipy.sparse as sp

from ..errors import HandleError
from ..scene.context import Where
from ..scene.selection import select as select_vertices
from ..validate import check_number

__all__ = ["ROI_IN_SOLVER", "ROI_KINDS", "resolve_roi", "fixed_outside", "roi_scene_tables"]

#: True when the solvers take the ROI (``make_solver(..., roi)``); False: the session fixes
#: the outside vertices as extra hard handles at their rest positions (exact, slower).
ROI_IN_SOLVER = False

ROI_KINDS = ("vertices", "select", "grow", "distance")


def _rings(mesh, seeds, k):
    """Vertices within ``k`` edges of ``seeds`` (bool mask)."""
    F = np.asarray(mesh.F)
    i = np.concatenate([F[:, 0], F[:, 1], F[:, 2]])
    j = np.concatenate([F[:, 1], F[:, 2], F[:, 0]])
    adj = sp.coo_matrix((np.ones(i.size, dtype=np.int8), (i, j)), shape=(mesh.n, mesh.n)).tocsr()
    adj = adj + adj.T
    mask = np.zeros(mesh.n, dtype=bool)
    mask[seeds] = True
    front = mask.copy()
    for _ in range(k):
        reached = (adj @ front.astype(np.int8)) > 0
        front = reached & ~mask
        if not front.any():
            break
        mask |= front
    return mask


def resolve_roi(mesh, handles, ctx: Where, *, vertices=None, select=None, grow=None, distance=None,
                base=None):
    """The ROI's vertex ids (sorted int64, handle vertices included), or ``None`` (the whole
    mesh: no ROI) when no kind is given or the region covers every vertex.

    Parameters
    ----------
    mesh : Mesh
    handles : (l,) int array, the handle vertices (seeds of ``grow`` / ``distance``)
    ctx : Where, error context (file and action)
    vertices, select, grow, distance : at most one of them (module docstring)
    base : Path, folder that relative paths of ``select`` (``dmat``) are relative to

    Raises
    ------
    SceneError
        Two kinds at once, a bad ``select`` table, ``grow`` / ``distance`` not a number in
        range.
    HandleError
        ``vertices`` out of range or repeated.
    """
    given = {k: v for k, v in (("vertices", vertices), ("select", select), ("grow", grow),
                               ("distance", distance)) if v is not None}
    if not given:
        return None
    if len(given) > 1:
        raise ctx.error(f"give one ROI kind, not {' and '.join(given)} (kinds: {', '.join(ROI_KINDS)})")
    kind, value = next(iter(given.items()))
    n = mesh.n
    mask = np.zeros(n, dtype=bool)
    if kind == "vertices":
        ids = np.asarray(value)
        if ids.ndim != 1 or ids.size == 0:
            raise HandleError(f"{ctx.path}: {ctx.where}: vertices must be a non-empty list of vertex ids")
        try:
            ids = np.asarray([check_number(v, "every ROI vertex id", integer=True, error=HandleError)
                              for v in ids.tolist()], dtype=np.int64)
        except HandleError as exc:
            raise HandleError(f"{ctx.path}: {ctx.where}: {exc}") from None
        bad = ids[(ids < 0) | (ids >= n)]
        if bad.size:
            raise HandleError(f"{ctx.path}: {ctx.where}: vertex id {int(bad[0])} out of range (the mesh "
                              f"has {n} vertices, ids 0..{n - 1})")
        u, c = np.unique(ids, return_counts=True)
        if (c > 1).any():
            raise HandleError(f"{ctx.path}: {ctx.where}: vertex {int(u[c > 1][0])} is listed more than once")
        mask[ids] = True
    elif kind == "select":
        ids, _ = select_vertices(value, ctx, mesh, Path(base) if base else Path.cwd(), [])
        mask[ids] = True
    elif kind == "grow":
        k = ctx.integer(value, "grow (rings of edges around the handles)", 0, 100000)
        mask = _rings(mesh, handles, k)
    else:
        d = ctx.number(value, "distance", positive=True)
        from scipy.spatial import cKDTree

        dist, _ = cKDTree(mesh.V[handles]).query(mesh.V, k=1)
        mask = dist <= d
    mask[handles] = True
    if mask.all():
        return None
    return np.flatnonzero(mask).astype(np.int64)


def fixed_outside(n: int, roi) -> np.ndarray:
    """The vertices outside ``roi`` (sorted int64; empty when ``roi`` is ``None``): the extra
    hard handles, at their rest positions, that impose the ROI while :data:`ROI_IN_SOLVER`
    is false."""
    if roi is None:
        return np.zeros(0, dtype=np.int64)
    mask = np.ones(n, dtype=bool)
    mask[roi] = False
    return np.flatnonzero(mask).astype(np.int64)


def roi_scene_tables(n: int, roi, taken_names) -> tuple:
    """How a saved scene reproduces the ROI: ``(extra [[handle]] tables, top-level tables)``.

    While :data:`ROI_IN_SOLVER` is false the scene format has no ``[roi]`` table, so the
    outside vertices are written as one more handle group that never moves (exactly what
    the session solves); afterwards an ``[roi]`` table with the ROI's ids."""
    if roi is None:
        return [], {}
    if ROI_IN_SOLVER:
        return [], {"roi": {"select": {"ids": [int(v) for v in roi]}}}
    name, k = "fixed outside the ROI", 1
    while name in taken_names:
        k += 1
        name = f"fixed outside the ROI ({k})"
    out = fixed_outside(n, roi)
    return [{"name": name, "select": {"ids": [int(v) for v in out]}}], {}
