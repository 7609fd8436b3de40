"""Tetrahedral mesh files: MEDIT ``.mesh`` (libigl's ``readMESH``) and TetGen ``.node`` /
``.ele`` pairs, vertices kept in file order.

TetGen's files (https://wias-berlin.de/software/tetgen/fformats.html): ``.node`` starts
with ``<points> <dimension = 3> <attributes> <boundary marker 0|1>``, then one line
``<index> <x> <y> <z> [attributes] [marker]`` per point; ``.ele`` with ``<tets> <nodes per
tet = 4|10> <attributes>``, then ``<index> <n1> … <n4> [n5 … n10] [attributes]``. The
first point's index (0 or 1) is the numbering of both files; ``#`` starts a comment. Of a
10-node (quadratic) tet the four corners are kept.
"""
from __future__ import annotations

import os

import numpy as np

from ..errors import MeshError

__all__ = ["read_medit", "read_tetgen", "TET_FORMATS"]

#: the file extensions :func:`~arap_gle.load_mesh` reads as tet meshes
TET_FORMATS = (".mesh", ".node", ".ele")


def read_medit(path):
    """``(V, T)`` of a MEDIT ``.mesh`` file through ``igl.readMESH`` (its triangles, if
    any, are not used: the boundary surface is recomputed from the tets)."""
    import igl

    try:
        V, T, _ = igl.readMESH(os.fspath(path))
    except Exception as exc:  # libigl raises RuntimeError with its own wording
        raise MeshError(f"{path}: could not read the MEDIT .mesh file: {exc}") from None
    V = np.asarray(V, dtype=np.float64)
    T = np.asarray(T, dtype=np.int64)
    if V.shape[0] == 0:
        raise MeshError(f"{path}: the file holds no vertices")
    if T.size == 0:
        raise MeshError(f"{path}: the file holds no tetrahedra")
    return V, T


def _lines(path):
    """Non-empty lines of a text file as ``(line number, tokens)``, comments dropped."""
    try:
        with open(path, "rb") as fh:
            raw = fh.read()
    except OSError as exc:
        raise MeshError(f"{path}: cannot read the file: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise MeshError(f"{path}: not a TetGen text file: binary data (byte 0x{raw[exc.start]:02x} "
                        f"at offset {exc.start})") from None
    out = []
    for i, line in enumerate(text.splitlines(), 1):
        toks = line.partition("#")[0].split()
        if toks:
            out.append((i, toks))
    if not out:
        raise MeshError(f"{path}: the file is empty")
    return out


def _ints(path, line, toks, what):
    try:
        return [int(t) for t in toks]
    except ValueError:
        raise MeshError(f"{path}: line {line}: {what} must be whole numbers, got "
                        f"{' '.join(toks)!r}") from None


def _read_node(path):
    lines = _lines(path)
    line, head = lines[0]
    if len(head) < 2:
        raise MeshError(f"{path}: line {line}: the header must be '<points> <dimension> "
                        f"[<attributes> <markers>]', got {' '.join(head)!r}")
    h = _ints(path, line, head[:4], "the header's counts")
    count, dim = h[0], h[1]
    attrs = h[2] if len(h) > 2 else 0
    marker = h[3] if len(h) > 3 else 0
    if dim != 3:
        raise MeshError(f"{path}: line {line}: dimension {dim}; tet meshes need 3")
    if count <= 0:
        raise MeshError(f"{path}: line {line}: the header declares {count} points")
    body = lines[1:]
    if len(body) < count:
        raise MeshError(f"{path}: the header (line {line}) declares {count} points, the file has "
                        f"{len(body)}")
    V = np.empty((count, 3))
    width = 4 + attrs + (1 if marker else 0)
    base = None
    for r, (ln, toks) in enumerate(body[:count]):
        if len(toks) < 4:
            raise MeshError(f"{path}: line {ln}: a point needs '<index> <x> <y> <z>', got "
                            f"{' '.join(toks)!r}")
        if len(toks) > width:
            raise MeshError(f"{path}: line {ln}: {len(toks)} values; the header (line {line}) "
                            f"declares {width}")
        idx = _ints(path, ln, toks[:1], "point indices")[0]
        if base is None:
            if idx not in (0, 1):
                raise MeshError(f"{path}: line {ln}: the first point's index is {idx}; TetGen "
                                "numbers points from 0 or 1")
            base = idx
        if idx != base + r:
            raise MeshError(f"{path}: line {ln}: point index {idx}, expected {base + r} (points "
                            "must be numbered consecutively in file order)")
        try:
            V[r] = [float(t) for t in toks[1:4]]
        except ValueError:
            raise MeshError(f"{path}: line {ln}: coordinates must be numbers, got "
                            f"{' '.join(toks[1:4])!r}") from None
        if not np.isfinite(V[r]).all():
            raise MeshError(f"{path}: line {ln}: non-finite coordinates at point {idx}")
    if len(body) > count:
        raise MeshError(f"{path}: line {body[count][0]}: more points than the {count} the header "
                        f"(line {line}) declares")
    return V, base


def _read_ele(path, n, base, node_path):
    lines = _lines(path)
    line, head = lines[0]
    h = _ints(path, line, head[:3], "the header's counts")
    if len(h) < 2:
        raise MeshError(f"{path}: line {line}: the header must be '<tets> <nodes per tet> "
                        f"[<attributes>]', got {' '.join(head)!r}")
    count, per = h[0], h[1]
    attrs = h[2] if len(h) > 2 else 0
    if per not in (4, 10):
        raise MeshError(f"{path}: line {line}: {per} nodes per tet; TetGen writes 4 or 10")
    if count <= 0:
        raise MeshError(f"{path}: line {line}: the header declares {count} tets")
    body = lines[1:]
    if len(body) != count:
        raise MeshError(f"{path}: the header (line {line}) declares {count} tets, the file has "
                        f"{len(body)}")
    T = np.empty((count, 4), np.int64)
    for r, (ln, toks) in enumerate(body):
        if len(toks) < 1 + per or len(toks) > 1 + per + attrs:
            raise MeshError(f"{path}: line {ln}: a tet needs '<index>' and {per} node indices"
                            f"{f' and {attrs} attributes' if attrs else ''}, got {len(toks)} values")
        nodes = _ints(path, ln, toks[1:5], "node indices")
        local = np.asarray(nodes, np.int64) - base
        bad = np.flatnonzero((local < 0) | (local >= n))
        if bad.size:
            raise MeshError(f"{path}: line {ln}: node {nodes[int(bad[0])]} is out of range "
                            f"({node_path} numbers its {n} points {base}..{base + n - 1})")
        T[r] = local
    return T


def read_tetgen(path):
    """``(V, T)`` of a TetGen pair: ``path`` is the ``.node`` or the ``.ele`` file, the other
    one has the same name beside it."""
    path = os.fspath(path)
    stem, ext = os.path.splitext(path)
    node, ele = stem + ".node", stem + ".ele"
    for p, what in ((node, "points"), (ele, "tets")):
        if not os.path.isfile(p):
            raise MeshError(f"{path}: a TetGen mesh needs {os.path.basename(p)} beside it (its "
                            f"{what}); no such file {p}")
    V, base = _read_node(node)
    T = _read_ele(ele, V.shape[0], base, os.path.basename(node))
    return V, T
