"""Mesh files: reading OBJ/OFF/PLY/STL (vertex order kept), writing PLY, libigl ``.dmat``."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import MeshError
from .mesh import Mesh

__all__ = ["load_mesh", "write_ply", "read_dmat"]


def load_mesh(path) -> Mesh:
    """Load an OBJ, OFF, PLY or STL file, keeping its vertex order exactly.

    Vertices are neither merged nor reordered, so selections by index and libigl
    ``.dmat`` files made for the file stay valid. (STL files have no shared vertices:
    their coincident corners are merged.)

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    Mesh

    Raises
    ------
    MeshError
        The file is missing, unreadable, holds no triangles, or fails validation.
    """
    import trimesh

    path = os.fspath(path)
    if not os.path.isfile(path):
        raise MeshError(f"{path}: no such mesh file")
    ext = os.path.splitext(path)[1].lower()
    if ext not in (".obj", ".off", ".ply", ".stl"):
        raise MeshError(f"{path}: unsupported mesh format {ext!r} (use .obj, .off, .ply or .stl)")
    try:
        tm = trimesh.load(path, process=False, maintain_order=True, force="mesh")
        if ext == ".stl":
            # STL stores three corners per face and no shared vertices: merge exact
            # duplicates (first occurrence order), or every face would be its own component.
            tm.merge_vertices(merge_tex=True, merge_norm=True)
    except Exception as exc:  # trimesh raises many types; the user needs the file name
        raise MeshError(f"{path}: could not read mesh: {exc}") from exc
    V = np.asarray(getattr(tm, "vertices", np.zeros((0, 3))))
    F = np.asarray(getattr(tm, "faces", np.zeros((0, 3))))
    if F.size == 0:
        raise MeshError(f"{path}: the file holds no triangles")
    return Mesh(V, F, name=os.path.basename(path))


def write_ply(path, U, F):
    """Binary little-endian PLY with double coordinates, vertices in the given order.

    Parameters
    ----------
    path : str or os.PathLike
    U : (n, 3) array of positions
    F : (m, 3) array of vertex indices
    """
    U = np.ascontiguousarray(U, dtype="<f8")
    F = np.asarray(F)
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment written by arap-gle\n"
        f"element vertex {U.shape[0]}\nproperty double x\nproperty double y\nproperty double z\n"
        f"element face {F.shape[0]}\nproperty list uchar int vertex_indices\nend_header\n")
    faces = np.empty(F.shape[0], dtype=[("n", "u1"), ("v", "<i4", (3,))])
    faces["n"] = 3
    faces["v"] = F
    with open(path, "wb") as fh:
        fh.write(header.encode("ascii"))
        fh.write(U.tobytes())
        fh.write(faces.tobytes())


def read_dmat(path) -> np.ndarray:
    """A libigl text ``.dmat`` file (header ``cols rows``, then the values column-major)
    as a (rows, cols) float64 array.

    Raises
    ------
    ValueError
        Not readable as text, binary ``.dmat``, a value that is not a finite number, or
        a header that does not match the number of values; the message names the file.
    """
    p = Path(path)
    try:
        with open(p, "r", encoding="ascii") as fh:
            tokens = fh.read().split()
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{p}: not a text .dmat file (header 'cols rows', then values): {exc}") from None
    if len(tokens) < 2:
        raise ValueError(f"{p}: not a text .dmat file: no 'cols rows' header")
    try:
        cols, rows = int(tokens[0]), int(tokens[1])
    except ValueError:
        raise ValueError(f"{p}: not a text .dmat file: the header {' '.join(tokens[:2])!r} is not "
                         "two whole numbers 'cols rows'") from None
    if cols == 0 and rows == 0:
        raise ValueError(f"{p}: binary .dmat files are not supported; write it as text")
    if cols < 0 or rows < 0:
        raise ValueError(f"{p}: the header says {cols} x {rows}: sizes must not be negative")
    try:
        vals = np.array([float(v) for v in tokens[2:]], dtype=np.float64)
    except ValueError as exc:
        raise ValueError(f"{p}: a value is not a number: {exc}") from None
    if vals.size != cols * rows:
        raise ValueError(f"{p}: header says {cols}x{rows} = {cols * rows} values, found {vals.size}")
    bad = np.flatnonzero(~np.isfinite(vals))
    if bad.size:
        raise ValueError(f"{p}: value #{int(bad[0])} is {vals[bad[0]]}, not a finite number")
    return vals.reshape(cols, rows).T
