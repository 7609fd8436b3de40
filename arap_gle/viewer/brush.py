"""The viewer's brush: the vertices within a radius of a clicked vertex or surface point,
measured on the surface.

The distance is the shortest path along the **rest** mesh's edges (Dijkstra on edge
lengths, :func:`scipy.sparse.csgraph.dijkstra` with a ``limit``, on
:func:`arap_gle.mesh.roi.edge_graph`): the metric of a scene's ``[roi] distance`` and of
:meth:`arap_gle.mesh.roi.ROI.within`, so a brush of radius ``r`` around a vertex takes
exactly the vertices ``distance = r`` takes around it. Why not exact geodesics: libigl's
``exact_geodesic`` (MMP) and the heat method cost work over the whole mesh per click (the
heat method a factorisation per mesh, seconds at 164k vertices), while the limited Dijkstra
visits only the brush's own vertices and edges. Measured (radius 0.1 diagonal, from one
vertex; edge path / exact geodesic over the vertices within the radius): the knight (502
vertices) median 1.000, max 1.07, brush 0.05 ms against 16 ms for ``exact_geodesic``; a
41k icosphere median 1.11, max 1.18 (the brush takes 1,005 vertices where the exact ball
holds 1,205), brush 0.21 ms against 242 s. A brush is the edge-path ball, drawn as it is
taken: the radius slider is what the user adjusts. On the rest mesh, not the current positions, so
that a scripted brush selects the same vertices whatever the solve has done (a vertex list,
which is what a saved scene holds).

A brush around a **point** (``point = [x, y, z]``, e.g. a pick on the surface) starts from
the closest point of the rest surface (``igl.point_mesh_squared_distance``): each corner of
the face it lies on at its straight distance within that face, then along edges. Such a
brush can be empty (a radius smaller than the nearest corner's distance), which is an error.

Examples
--------
>>> from arap_gle import shapes
>>> mesh = shapes.icosphere(1)
>>> brush_vertices(mesh, 1e-9, center=0).tolist()
[0]
>>> bool(brush_vertices(mesh, 0.7, center=0).size > 1)
True
"""
from __future__ import annotations

import numpy as np

from ..errors import HandleError

__all__ = ["brush_vertices", "check_brush", "BRUSH_KEYS"]

#: keys of a ``brush`` table: a radius and one of center / point
BRUSH_KEYS = ("radius", "center", "point")


def check_brush(brush, n: int) -> tuple:
    """``(radius, center, point)`` of a ``brush`` table (``{"radius": r, "center": v}`` or
    ``{"radius": r, "point": [x, y, z]}``), checked; raises :class:`ValueError` (the
    session adds the scene and the action) or :class:`HandleError` for a vertex out of range."""
    if not isinstance(brush, dict):
        raise ValueError(f"a brush is a table {{ radius = r, center = vertex }} or "
                         f"{{ radius = r, point = [x, y, z] }}, got {brush!r}")
    unknown = sorted(set(brush) - set(BRUSH_KEYS))
    if unknown:
        from ..validate import suggest

        raise ValueError(f"brush: unknown key '{unknown[0]}'{suggest(unknown[0], BRUSH_KEYS)} "
                         f"(keys: {', '.join(BRUSH_KEYS)})")
    if "radius" not in brush:
        raise ValueError("brush: missing radius = r (a distance along the surface, > 0)")
    r = brush["radius"]
    if isinstance(r, bool) or not isinstance(r, (int, float, np.integer, np.floating)) \
            or not np.isfinite(float(r)) or float(r) <= 0:
        raise ValueError(f"brush: radius must be a finite number > 0, got {r!r}")
    if ("center" in brush) == ("point" in brush):
        raise ValueError("brush: give one of center = vertex id or point = [x, y, z]")
    center = point = None
    if "center" in brush:
        c = brush["center"]
        if isinstance(c, bool) or not isinstance(c, (int, np.integer)) and not (
                isinstance(c, float) and c.is_integer()):
            raise ValueError(f"brush: center must be a vertex id (an integer), got {c!r}")
        center = int(c)
        if not 0 <= center < n:
            raise HandleError(f"brush: center vertex {center} out of range (the mesh has {n} "
                              f"vertices, ids 0..{n - 1})")
    else:
        p = brush["point"]
        ok = (isinstance(p, (list, tuple, np.ndarray)) and len(p) == 3
              and all(not isinstance(x, bool) and isinstance(x, (int, float, np.integer, np.floating))
                      and np.isfinite(float(x)) for x in p))
        if not ok:
            raise ValueError(f"brush: point must be three finite numbers [x, y, z], got {p!r}")
        point = np.asarray(p, dtype=np.float64)
    return float(r), center, point


def brush_vertices(mesh, radius: float, center=None, point=None) -> np.ndarray:
    """Sorted ids of the vertices within ``radius`` of vertex ``center`` or of the surface
    point closest to ``point`` (module docstring: edge paths on the rest mesh).

    Parameters
    ----------
    mesh : Mesh
    radius : float > 0
    center : int, optional      a vertex id
    point : (3,) float, optional   a point on (or near) the rest surface

    Returns
    -------
    (k,) int64 array, k >= 1

    Raises
    ------
    ValueError
        An empty brush (only possible around a point), naming the nearest vertex and its
        distance.
    """
    from scipy.sparse.csgraph import dijkstra

    from ..mesh.roi import edge_graph

    G = edge_graph(mesh)
    lim = radius * (1 + 1e-12)
    if center is not None:
        d = dijkstra(G, directed=True, indices=[int(center)], limit=lim, min_only=True)
        return np.flatnonzero(d <= radius).astype(np.int64)
    import igl

    V, F = mesh.V, mesh.F
    P = np.asarray(point, dtype=np.float64).reshape(1, 3)
    _, fi, C = igl.point_mesh_squared_distance(P, V, F)
    f = int(np.asarray(fi).ravel()[0])
    corners = F[f]
    start = np.linalg.norm(V[corners] - np.asarray(C).reshape(1, 3), axis=1)
    best = np.full(mesh.n, np.inf)
    for v, d0 in zip(corners.tolist(), start.tolist()):
        if d0 > radius:
            continue
        d = dijkstra(G, directed=True, indices=[v], limit=(radius - d0) * (1 + 1e-12), min_only=True)
        np.minimum(best, d + d0, out=best)
    ids = np.flatnonzero(best <= radius).astype(np.int64)
    if ids.size == 0:
        k = int(np.argmin(start))
        raise ValueError(f"empty brush: no vertex within radius {radius:g} of the point "
                         f"{np.round(P[0], 6).tolist()} (the nearest, vertex {int(corners[k])}, is "
                         f"{start[k]:.4g} away along the surface)")
    return ids
