"""Mesh files: reading and writing OBJ/OFF/PLY/STL (vertex order kept), libigl ``.dmat``."""
from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np

from ..errors import MeshError
from .mesh import Mesh
from .tetmesh import TetMesh
from .tetreaders import TET_FORMATS, read_medit, read_tetgen
from .readers import MeshData, read_obj, read_off, read_ply
from .writers import write_mesh, write_ply

__all__ = ["load_mesh", "load_tet_mesh", "read_mesh", "write_mesh", "write_ply", "read_dmat"]


def load_mesh(path, *, strict: bool = False, laplacian: str = "auto") -> "Mesh | TetMesh":
    r"""Load an OBJ, OFF, PLY or STL file, keeping its vertex order exactly; or a
    tetrahedral mesh (MEDIT ``.mesh``, TetGen ``.node`` / ``.ele``) as a
    :class:`~arap_gle.mesh.tetmesh.TetMesh` (:mod:`arap_gle.mesh.tetreaders`, vertex order
    kept; ``strict`` and ``laplacian`` do not apply: tets are always validated strictly).

    Vertices are neither merged nor reordered, so selections by index and libigl
    ``.dmat`` files made for the file stay valid. (STL files have no shared vertices:
    their coincident corners are merged.) Polygons are triangulated as fans from their
    first corner, ``c0 c1 … c(k-1)`` → ``(c0, c(j+1), c(j+2))`` for ``j = 0 … k-3`` in file
    order, as libigl's ``read_triangle_mesh`` does; PLY triangle strips are unrolled
    (:mod:`arap_gle.mesh.readers`). Texture coordinates and normals are not used; they are
    kept on ``mesh.file_data`` (a :class:`~arap_gle.mesh.readers.MeshData`).

    When the mesh has findings (non-manifold or degenerate elements, unreferenced
    vertices, …: ``mesh.diagnosis``), their one-line ``warning()`` is logged once at
    WARNING through ``logging.getLogger("arap_gle")`` (the command line prints it as
    ``arap-gle: warning: ...``).

    Parameters
    ----------
    path : str or os.PathLike
    strict : bool
        Passed to :class:`Mesh`: refuse non-manifold, degenerate and unreferenced
        elements instead of recording them.
    laplacian : {"auto", "cotan", "intrinsic"}
        Passed to :class:`Mesh`: the Laplacian the operators use.

    Returns
    -------
    Mesh, or TetMesh for ``.mesh``, ``.node`` and ``.ele``

    Raises
    ------
    MeshError
        The file is missing, empty, not a mesh of its format (binary garbage, text that is
        no mesh), holds data that does not match what it declares (counts, truncated
        lines, indices out of range), holds no triangles, has coordinates beyond
        ±:data:`COORDINATE_LIMIT` (the ARAP energy, a sum of squared edge lengths, would
        overflow float64: the range is stated), or fails validation; the message names the
        file and, for text formats, the line.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from arap_gle.mesh import load_mesh
    >>> with tempfile.TemporaryDirectory() as d:
    ...     p = Path(d) / "tet.off"
    ...     _ = p.write_text("OFF\n4 4 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n"
    ...                      "3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n")
    ...     mesh = load_mesh(p)
    >>> mesh.n, mesh.m, mesh.name, mesh.F[0].tolist()
    (4, 4, 'tet.off', [0, 2, 1])
    """
    path = os.fspath(path)
    if os.path.splitext(path)[1].lower() in TET_FORMATS:
        if laplacian not in ("auto", "cotan"):
            raise MeshError(f"{path}: a tet mesh has the cotangent Laplacian only (libigl's "
                            f"volumetric one); laplacian={laplacian!r} is for triangle meshes")
        return load_tet_mesh(path)
    data = read_mesh(path)
    _check_range(path, data.V)
    mesh = Mesh(data.V, data.F, os.path.basename(path), strict=strict, laplacian=laplacian)
    data.V, data.F = mesh.V, mesh.F  # one copy of each (the mesh's, read-only)
    data.source = os.path.abspath(path)  # where an OBJ's .mtl and textures are (write_mesh copies them)
    mesh.file_data = data
    warning = mesh.diagnosis.warning()
    if warning:
        logging.getLogger("arap_gle").warning("%s", warning)
    return mesh


def load_tet_mesh(path) -> TetMesh:
    """A :class:`~arap_gle.mesh.tetmesh.TetMesh` from a ``.mesh`` (MEDIT, through
    ``igl.readMESH``) or a TetGen ``.node`` / ``.ele`` pair; errors name the file (and the
    line for TetGen files, the tet for bad tets)."""
    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lower()
    if ext == ".mesh":
        if not os.path.isfile(path):
            raise MeshError(f"{path}: no such mesh file")
        V, T = read_medit(path)
    else:
        V, T = read_tetgen(path)
    _check_range(path, V)
    return TetMesh(V, T, os.path.basename(path))


#: Largest |coordinate| a mesh file may hold: the energies are sums of n·(edge length)²
#: terms, which overflow float64 (~1.8e308) from coordinates near 1e154; below 1e150 they hold
#: for any mesh of up to 1e8 vertices. (``Mesh(V, F)`` itself is scale free: its operators are
#: built in a frame scaled by a power of two, and a solve that overflows stops as
#: "non-finite" without writing anything.)
COORDINATE_LIMIT = 1e150


def _check_range(path, V):
    """MeshError naming the first vertex whose coordinates the numerics cannot hold."""
    V = np.asarray(V, dtype=np.float64)
    if V.size == 0:
        return
    with np.errstate(invalid="ignore"):
        big = np.flatnonzero(np.abs(V).max(axis=1) > COORDINATE_LIMIT)
    if big.size:
        v = int(big[0])
        raise MeshError(
            f"{path}: coordinates beyond ±{COORDINATE_LIMIT:g} at vertex {v} ({V[v].tolist()}; "
            f"{big.size} vertices in all): the squared edge lengths of the ARAP energy would "
            f"overflow float64; rescale the mesh to coordinates within ±{COORDINATE_LIMIT:g}")


def read_mesh(path) -> MeshData:
    """The triangles, vertices (file order) and texture coordinates / normals of a mesh
    file, checked against what the file declares but not validated as a mesh.

    Parameters
    ----------
    path : str or os.PathLike   .obj, .off, .ply or .stl

    Returns
    -------
    MeshData

    Raises
    ------
    MeshError
        As :func:`load_mesh`, except for the mesh's own validation.
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise MeshError(f"{path}: no such mesh file")
    ext = os.path.splitext(path)[1].lower()
    if ext not in (".obj", ".off", ".ply", ".stl"):
        raise MeshError(f"{path}: unsupported mesh format {ext!r} (use .obj, .off, .ply or .stl; tet meshes: .mesh, .node or .ele)")
    raw = _check_readable(path, ext)
    if ext == ".off":
        data = read_off(_text(raw), path)
    elif ext == ".obj":
        text = _text(raw)
        data = read_obj(text, path)
        if "mtllib" in text or "usemtl" in text:
            data.mtllib, data.materials = _obj_materials(text, data)
    elif ext == ".ply":
        data = read_ply(raw, path)
    else:
        data = _read_stl(path)
    if data.F.size == 0:
        raise MeshError(f"{path}: the file holds no triangles")
    return data


def _obj_materials(text, data):
    """``(mtllib names, ((first triangle, material), ...))`` of an OBJ's ``mtllib`` and
    ``usemtl`` statements, so that a written OBJ names the same materials for the same
    triangles (the faces of the file are counted; polygons map to their first triangle)."""
    libs, marks, faces = [], [], 0
    for line in text.splitlines():
        toks = line.partition("#")[0].split(None, 1)
        if not toks:
            continue
        key = toks[0]
        if key == "f":
            faces += 1
        elif key == "mtllib" and len(toks) > 1:
            libs.append(toks[1].strip())
        elif key == "usemtl" and len(toks) > 1:
            marks.append((faces, toks[1].strip()))
    src = data.face_source
    out = []
    for face, name in marks:
        tri = face if src is None else int(np.searchsorted(src, face))
        if out and out[-1][0] == tri:
            out[-1] = (tri, name)  # two usemtl before the same face: the last one holds
        else:
            out.append((tri, name))
    return tuple(libs), tuple(out)


def _read_stl(path) -> MeshData:
    import trimesh

    try:
        tm = trimesh.load(path, process=False, maintain_order=True, force="mesh")
        # STL stores three corners per face and no shared vertices: merge exact
        # duplicates (first occurrence order), or every face would be its own component.
        tm.merge_vertices(merge_tex=True, merge_norm=True)
    except Exception as exc:  # trimesh raises many types; the user needs the file name
        raise MeshError(f"{path}: could not read mesh: {exc}") from exc
    V = np.asarray(getattr(tm, "vertices", np.zeros((0, 3))), dtype=np.float64)
    F = np.asarray(getattr(tm, "faces", np.zeros((0, 3))), dtype=np.int64).reshape(-1, 3)
    return MeshData(V, F)


_TEXT_FORMATS = {".obj": "OBJ", ".off": "OFF"}


def _check_readable(path, ext):
    """MeshError for a file that cannot hold a mesh of its format: empty, binary data in
    a text format, or an STL that is neither binary STL (its size fixed by the face count
    in its header) nor text. (trimesh would report these with an unrelated message, such
    as a missing text-encoding module, or read an empty mesh.)"""
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError as exc:
        raise MeshError(f"{path}: cannot read the file: {exc.strerror or exc}") from None
    if not data.strip():
        raise MeshError(f"{path}: the file is empty" + (" (only white space)" if data else ""))
    if ext == ".stl":
        if len(data) >= 84:
            count = int.from_bytes(data[80:84], "little")
            if len(data) == 84 + 50 * count:
                return data  # binary STL
        if not data.lstrip().startswith(b"solid"):
            raise MeshError(
                f"{path}: not an STL file: neither text STL (starting with 'solid') nor binary "
                f"STL (84 bytes + 50 per face; {len(data)} bytes, header count "
                f"{int.from_bytes(data[80:84], 'little') if len(data) >= 84 else 'missing'})")
        what = "text STL"
    elif ext in _TEXT_FORMATS:
        what = f"text {_TEXT_FORMATS[ext]}"
    else:
        return data  # PLY: text or binary, its header says which
    # text is UTF-8 or, failing that, Latin-1 (accents in comments, as old exporters write
    # them); a NUL byte, or mostly undecodable bytes, make it binary data
    nul = data.find(b"\0")
    bad = nul
    if nul < 0:
        try:
            data.decode("utf-8")
        except UnicodeDecodeError as exc:
            high = sum(1 for b in data[:4096] if b >= 0x80)
            if high > 0.1 * min(len(data), 4096):
                bad = exc.start
    if bad >= 0:
        raise MeshError(f"{path}: not a {what} file: binary data (byte 0x{data[bad]:02x} at "
                        f"offset {bad})")
    return data


def _text(raw: bytes) -> str:
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        return raw.decode("latin-1")


def _is_float(token) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def read_dmat(path) -> np.ndarray:
    r"""A libigl text ``.dmat`` file (header ``cols rows``, then the values column-major)
    as a (rows, cols) float64 array.

    Raises
    ------
    ValueError
        Not readable as text, binary ``.dmat``, a value that is not a finite number, or
        a header that does not match the number of values; the message names the file.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from arap_gle.mesh import read_dmat
    >>> with tempfile.TemporaryDirectory() as d:
    ...     p = Path(d) / "groups.dmat"
    ...     _ = p.write_text("1 4\n-1\n0\n0\n2\n")    # one column, four rows
    ...     read_dmat(p).ravel().tolist()
    [-1.0, 0.0, 0.0, 2.0]
    """
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise ValueError(f"{p}: cannot read the .dmat file: {exc.strerror or exc}") from None
    header = data.partition(b"\n")[0].split()
    if header == [b"0", b"0"]:  # libigl's binary .dmat: "0 0", then "cols rows" and raw doubles
        raise ValueError(f"{p}: binary .dmat files are not supported; write it as text")
    try:
        tokens = data.decode("ascii").split()
    except UnicodeDecodeError as exc:
        raise ValueError(f"{p}: not a text .dmat file (header 'cols rows', then values): binary "
                         f"data (byte 0x{data[exc.start]:02x} at offset {exc.start})") from None
    if len(tokens) < 2:
        raise ValueError(f"{p}: not a text .dmat file: no 'cols rows' header")
    try:
        cols, rows = int(tokens[0]), int(tokens[1])
    except ValueError:
        raise ValueError(f"{p}: not a text .dmat file: the header {' '.join(tokens[:2])!r} is not "
                         "two whole numbers 'cols rows'") from None
    if cols < 0 or rows < 0:
        raise ValueError(f"{p}: the header says {cols} x {rows}: sizes must not be negative")
    try:
        vals = np.array(tokens[2:], dtype=np.float64)
    except ValueError:
        k = next(i for i, t in enumerate(tokens[2:]) if not _is_float(t))
        raise ValueError(f"{p}: value #{k} ({tokens[2 + k]!r}) is not a number") from None
    if vals.size != cols * rows:
        raise ValueError(f"{p}: header says {cols}x{rows} = {cols * rows} values, found {vals.size}")
    bad = np.flatnonzero(~np.isfinite(vals))
    if bad.size:
        raise ValueError(f"{p}: value #{int(bad[0])} is {vals[bad[0]]}, not a finite number")
    return vals.reshape(cols, rows).T
