"""Mesh generators for scenes and tests: icosphere, longitude–latitude sphere, box bar (and
the same bar badly triangulated).

Every generator returns a validated, closed (watertight), consistently outward-oriented
:class:`~arap_gle.mesh.Mesh` with no duplicated vertices.

Examples
--------
>>> from arap_gle.mesh import shapes
>>> shapes.icosphere(2).n, shapes.uv_sphere(5, 8).n, shapes.bar((4, 1, 1), (4, 1, 1)).n
(162, 34, 20)
"""
from __future__ import annotations

import numpy as np

from ..errors import MeshError
from ..validate import check_number
from .mesh import Mesh

__all__ = ["icosphere", "uv_sphere", "bar", "jittered_bar", "GENERATORS"]


def _int(value, what, lo, hi=None):
    return check_number(value, what, lo=lo, hi=hi, integer=True, error=MeshError)


def _positive(value, what):
    return float(check_number(value, what, lo=0.0, lo_open=True, error=MeshError))


def _triple(value, what, kind):
    try:
        items = list(value)
    except TypeError:
        items = None
    if items is None or len(items) != 3:
        raise MeshError(f"{what} must be three numbers [x, y, z], got {value!r}")
    if kind == "int":
        return tuple(_int(v, what, 1, 1000) for v in items)
    return tuple(_positive(v, what) for v in items)


def icosphere(subdivisions: int = 3, radius: float = 1.0) -> Mesh:
    """Subdivided icosahedron on the sphere of ``radius`` (``trimesh.creation.icosphere``).

    ``10·4^s + 2`` vertices: 2 subdivisions → 162, 3 → 642, 4 → 2562, ..., 8 → 655362 (the
    largest allowed).
    """
    import trimesh

    s = _int(subdivisions, "icosphere subdivisions", 0, 8)
    r = _positive(radius, "icosphere radius")
    tm = trimesh.creation.icosphere(subdivisions=s, radius=r)
    return Mesh(np.asarray(tm.vertices), np.asarray(tm.faces), name=f"icosphere({s})")


def uv_sphere(rows: int = 21, cols: int = 32, radius: float = 1.0) -> Mesh:
    """Longitude–latitude sphere (the paper's non-uniformly sampled sphere, Fig. 3).

    ``rows`` latitude bands: the two poles ``(0, 0, ±radius)`` plus ``rows − 1`` rings of
    ``cols`` vertices each, ring ``i`` at polar angle ``π·i/rows`` and vertex ``j`` at
    azimuth ``2π·j/cols``. Vertex 0 is the north pole, the last vertex the south pole.
    ``2 + (rows − 1)·cols`` vertices (the defaults give 642, like ``icosphere(3)``) and
    ``2·(rows − 1)·cols`` triangles; the caps are fans around the poles, so no vertex is
    duplicated and no triangle is degenerate.
    """
    rows = _int(rows, "uv_sphere rows", 2, 2000)
    cols = _int(cols, "uv_sphere cols", 3, 2000)
    r = _positive(radius, "uv_sphere radius")
    theta = np.pi * np.arange(1, rows) / rows
    phi = 2 * np.pi * np.arange(cols) / cols
    st, ct = np.sin(theta)[:, None], np.cos(theta)[:, None]
    ring = np.stack([st * np.cos(phi), st * np.sin(phi), np.broadcast_to(ct, (rows - 1, cols))],
                    axis=-1).reshape(-1, 3)
    V = np.vstack([[0.0, 0.0, 1.0], ring, [0.0, 0.0, -1.0]]) * r
    north, south = 0, V.shape[0] - 1

    def idx(i, j):  # ring i in 0..rows-2, column j (wraps)
        return 1 + i * cols + (np.asarray(j) % cols)

    j = np.arange(cols)
    faces = [np.stack([np.full(cols, north), idx(0, j), idx(0, j + 1)], axis=1)]
    for i in range(rows - 2):
        a, b = idx(i, j), idx(i, j + 1)
        c, d = idx(i + 1, j), idx(i + 1, j + 1)
        faces.append(np.stack([a, c, d], axis=1))
        faces.append(np.stack([a, d, b], axis=1))
    faces.append(np.stack([np.full(cols, south), idx(rows - 2, j + 1), idx(rows - 2, j)], axis=1))
    F = np.vstack(faces).astype(np.int64)
    return Mesh(V, F, name=f"uv_sphere({rows}x{cols})")


def bar(size=(4.0, 1.0, 1.0), divisions=(40, 10, 10)) -> Mesh:
    """The closed surface of an axis-aligned box, triangulated on a regular grid.

    The box is centred at the origin with extents ``size = (lx, ly, lz)`` (the long axis
    along x by default) and ``divisions = (nx, ny, nz)`` grid cells per axis. Every grid
    point on the surface is one vertex (none duplicated along edges or corners); every
    grid square becomes two triangles with alternating diagonals. The defaults give 1,802
    vertices; ``divisions = (48, 12, 12)`` gives 2,594.
    """
    lx, ly, lz = _triple(size, "bar size", "float")
    nx, ny, nz = _triple(divisions, "bar divisions", "int")
    if (nx + 1) * (ny + 1) * (nz + 1) > 50_000_000:  # the grid below is dense
        raise ValueError(f"bar divisions {divisions} are too fine (the surface would come from a "
                         f"{nx + 1} x {ny + 1} x {nz + 1} grid); use at most ~50 million grid points")
    N = (nx, ny, nz)
    shape = (nx + 1, ny + 1, nz + 1)
    I, J, K = np.meshgrid(*(np.arange(s) for s in shape), indexing="ij")
    on_surface = (I == 0) | (I == nx) | (J == 0) | (J == ny) | (K == 0) | (K == nz)
    index = np.full(shape, -1, dtype=np.int64)
    index[on_surface] = np.arange(int(on_surface.sum()))
    grid = np.stack([I[on_surface], J[on_surface], K[on_surface]], axis=1).astype(np.float64)
    V = (grid / np.array(N, float) - 0.5) * np.array([lx, ly, lz])

    faces = []
    for axis in range(3):
        u, v = [a for a in range(3) if a != axis]
        # (u, v, axis) is a right-handed frame exactly when u follows axis cyclically.
        right_handed = (axis + 1) % 3 == u
        for side in (0, N[axis]):
            sl = [slice(None)] * 3
            sl[axis] = side
            face_idx = index[tuple(sl)]  # 2-D array over (u, v) grid points
            a = face_idx[:-1, :-1]
            b = face_idx[1:, :-1]
            c = face_idx[1:, 1:]
            d = face_idx[:-1, 1:]
            ii, jj = np.meshgrid(np.arange(N[u]), np.arange(N[v]), indexing="ij")
            alt = ((ii + jj) % 2 == 1)
            # counter-clockwise in (u, v): a -> b -> c -> d.
            t1 = np.where(alt[..., None], np.stack([a, b, c], -1), np.stack([a, b, d], -1))
            t2 = np.where(alt[..., None], np.stack([a, c, d], -1), np.stack([b, c, d], -1))
            tris = np.concatenate([t1.reshape(-1, 3), t2.reshape(-1, 3)])
            # The normal of a ccw (u, v) triangle is +axis if (u, v, axis) is right-handed.
            outward_positive = side == N[axis]
            if outward_positive != right_handed:
                tris = tris[:, ::-1]
            faces.append(tris)
    F = np.vstack(faces).astype(np.int64)
    return Mesh(V, F, name=f"bar({lx:g}x{ly:g}x{lz:g}, {nx}x{ny}x{nz})")


def jittered_bar(size=(4.0, 1.0, 1.0), divisions=(48, 6, 6), jitter=0.3, seed=0) -> Mesh:
    """:func:`bar` with every grid point moved within the box's face (or along its edge) by
    up to ``jitter`` grid cells per axis (uniform, ``numpy.random.default_rng(seed)``): the
    same surface and connectivity, badly triangulated, with many obtuse triangles and so
    negative cotangent weights (the defaults: 1,226 vertices, 712 negative weights, smallest
    angle 3.1 degrees), where the cotangent spokes ARAP energy is indefinite (issue 18).
    Corners stay; no face turns over (``jitter < 0.5`` keeps every triangle's orientation on
    this grid, checked).
    """
    jitter = float(check_number(jitter, "jitter", lo=0.0, hi=0.45, error=MeshError))
    seed = _int(seed, "seed", 0)
    b = bar(size, divisions)
    V = np.array(b.V)
    lo, hi = V.min(axis=0), V.max(axis=0)
    cell = (hi - lo) / np.array(_triple(divisions, "bar divisions", "int"), float)
    on_side = np.isclose(V, lo, rtol=0, atol=1e-12 * (hi - lo)) | np.isclose(V, hi, rtol=0, atol=1e-12 * (hi - lo))
    move = np.random.default_rng(seed).uniform(-jitter, jitter, V.shape) * cell
    V = V + np.where(on_side, 0.0, move)  # a coordinate on the box's side stays on it
    F = b.F
    before = np.cross(b.V[F[:, 1]] - b.V[F[:, 0]], b.V[F[:, 2]] - b.V[F[:, 0]])
    after = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    if not np.all(np.einsum("ij,ij->i", before, after) > 0):
        raise MeshError(f"jittered_bar: jitter = {jitter} turned a face over; use a smaller jitter")
    return Mesh(V, F, name=f"jittered_{b.name}")


#: Scene ``[mesh] generate = NAME`` → (function, accepted keyword arguments).
GENERATORS = {
    "icosphere": (icosphere, ("subdivisions", "radius")),
    "uv_sphere": (uv_sphere, ("rows", "cols", "radius")),
    "bar": (bar, ("size", "divisions")),
    "jittered_bar": (jittered_bar, ("size", "divisions", "jitter", "seed")),
}
