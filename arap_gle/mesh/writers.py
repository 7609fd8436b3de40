r"""Writing meshes as OBJ, OFF, PLY or STL: the vertex order kept, and what the file the
mesh was read from held beside its triangles.

:func:`write_mesh` writes a :class:`~arap_gle.mesh.Mesh` (or its deformed positions ``U``)
in the format of the path's extension:

- **OBJ** (text): ``v`` at full precision (Python's shortest repr, which reads back to the
  same double), ``vt`` and ``vn`` with their own per-corner indices as they were read,
  the ``mtllib`` lines and each ``usemtl`` before the first triangle it applied to (the
  ``.mtl`` file is named as the input named it, relative to the written file, as OBJ
  readers look for it), and the ``.mtl`` files and the textures they name (``map_Kd``,
  ``bump``, ...) copied from beside the input to the same relative place beside the
  written file (:func:`copy_materials`; a file already there is kept, never overwritten:
  a different one is logged as a warning);
- **PLY** (binary little-endian): ``x y z`` as doubles, and per vertex ``nx ny nz`` and
  ``u v`` (doubles) when the mesh has them. PLY holds one texture coordinate per vertex:
  an OBJ's per-corner coordinates are written when every corner of a vertex has the same
  one (no seam), and dropped with a warning otherwise;
- **OFF** (text): coordinates at full precision, triangles;
- **STL** (binary): 32-bit floats (the format's only precision), a face normal per
  triangle; shared vertices are lost (STL has none), so vertex order is not kept.

Polygons of the file are written as the triangles they were read as (fans), so a
written file reads back to the same ``V`` and ``F``: bit for bit for OBJ, PLY and OFF.

**Normals** (``normals=``): ``"auto"`` writes the file's normals when the mesh is written
undeformed (``U`` None) and normals recomputed for ``U`` otherwise (none when the file had
none); ``"recompute"`` always writes recomputed normals, ``"input"`` the file's as they
were, ``"none"`` none. Recomputed normals keep the file's normal indices (an OBJ's hard
edges stay hard): normal ``k`` becomes the normalised sum of the area-weighted face
normals :math:`(u_1 - u_0) \times (u_2 - u_0)` of the corners that use it, which for
per-vertex normals is libigl's ``per_vertex_normals`` with area weighting.

Every check (the extension, the positions, the output path) runs before anything is
written, and the file is written whole or not at all (a temporary file renamed over it).
"""
from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np

from ..errors import MeshError, OutputError

__all__ = ["write_mesh", "write_ply", "MESH_FORMATS", "vertex_normals", "copy_materials"]

#: the extensions :func:`write_mesh` writes
MESH_FORMATS = (".obj", ".off", ".ply", ".stl")
_NORMALS = ("auto", "recompute", "input", "none")


def vertex_normals(U, F, normal_faces=None, count=None, fallback=None):
    r"""Unit normals from area-weighted face normals, summed per vertex or per normal index.

    Parameters
    ----------
    U : (n, 3) float64    positions
    F : (m, 3) int        triangles
    normal_faces : (m, 3) int, optional   the normal index of each corner (an OBJ's
        ``f v//n``); default ``F`` (one normal per vertex)
    count : int, optional   number of normals (default ``n``, or ``normal_faces.max() + 1``)
    fallback : (count, 3) float64, optional   written where the sum vanishes (a normal used
        by no face, or only by degenerate ones); default zero vectors (never NaN)

    Returns
    -------
    N : (count, 3) float64

    Examples
    --------
    >>> import numpy as np
    >>> U = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]])
    >>> vertex_normals(U, np.array([[0, 1, 2]])).tolist()
    [[0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0]]
    """
    U = np.asarray(U, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    idx = F if normal_faces is None else np.asarray(normal_faces, dtype=np.int64)
    if count is None:
        count = U.shape[0] if normal_faces is None else int(idx.max()) + 1 if idx.size else 0
    fn = np.cross(U[F[:, 1]] - U[F[:, 0]], U[F[:, 2]] - U[F[:, 0]])
    N = np.zeros((count, 3))
    np.add.at(N, idx.ravel(), np.repeat(fn, 3, axis=0))
    length = np.linalg.norm(N, axis=1)
    ok = length > 0
    N[ok] /= length[ok, None]
    if fallback is not None:
        N[~ok] = np.asarray(fallback, dtype=np.float64)[~ok]
    return N


def _positions(mesh, U, path):
    V = np.asarray(mesh.V)
    if U is None:
        return np.asarray(V, dtype=np.float64)
    try:
        U = np.asarray(U, dtype=np.float64)
    except (TypeError, ValueError):
        raise MeshError(f"{path}: the positions U are not an array of numbers") from None
    if getattr(mesh, "input_dim", 3) == 2 and U.ndim == 2 and U.shape == (V.shape[0], 2):
        U = np.hstack([U, np.zeros((U.shape[0], 1))])  # a planar mesh's own (n, 2) result
    if U.shape != V.shape:
        raise MeshError(f"{path}: the positions U have shape {U.shape}; the mesh {mesh.name} "
                        f"needs {V.shape} (one row per vertex, x y z)")
    bad = np.flatnonzero(~np.isfinite(U).all(axis=1))
    if bad.size:
        raise MeshError(f"{path}: the positions of vertex {int(bad[0])} are not finite "
                        f"({U[bad[0]].tolist()}); {bad.size} vertex(es) in all")
    return U


def _normals(mode, data, U, F, deformed, path):
    """``(normals, per-corner indices or None)`` to write, or ``(None, None)``."""
    has = data is not None and data.normals is not None
    if mode == "none" or (mode == "auto" and not has):
        return None, None
    if mode == "input" or (mode == "auto" and not deformed):
        if not has:
            raise MeshError(f"{path}: normals='input', but the mesh was not read from a file "
                            "with normals")
        return np.asarray(data.normals, dtype=np.float64), data.normal_faces
    if has and data.normal_faces is not None:
        nf = data.normal_faces
        return vertex_normals(U, F, nf, count=data.normals.shape[0], fallback=data.normals), nf
    fallback = data.normals if has and data.normals.shape[0] == U.shape[0] else None
    return vertex_normals(U, F, fallback=fallback), None


def _texcoords(data):
    if data is None or data.texcoords is None:
        return None, None
    return np.asarray(data.texcoords, dtype=np.float64), data.texcoord_faces


def _per_vertex(values, corner_index, F, n, what, path):
    """Per-vertex rows of per-corner ``values[corner_index]``; None (with a warning) when a
    vertex has corners with different values (a seam)."""
    if corner_index is None:
        return values if values.shape[0] == n else None
    out = np.zeros((n, values.shape[1]))
    out[F.ravel()] = values[corner_index.ravel()]
    same = (out[F.ravel()] == values[corner_index.ravel()]).all(axis=1)
    if not same.all():
        v = int(F.ravel()[np.flatnonzero(~same)[0]])
        logging.getLogger("arap_gle").warning(
            "%s: PLY holds one %s per vertex, and vertex %d has corners with different ones "
            "(a seam); the %s are not written", path, what, v, what + "s")
        return None
    return out


def _floats_text(prefix, A):
    if A.shape[0] == 0:
        return ""
    row = prefix + " ".join(["%r"] * A.shape[1]) + "\n"
    return (row * A.shape[0]) % tuple(A.ravel().tolist())


def _obj_text(U, F, data, N, NF, T, TF):
    parts = ["# written by arap-gle\n"]
    if data is not None:
        parts += [f"mtllib {lib}\n" for lib in data.mtllib]
    parts.append(_floats_text("v ", U))
    cols = [F + 1]
    if T is not None:
        parts.append(_floats_text("vt ", T))
        cols.append((TF if TF is not None else F) + 1)
    if N is not None:
        parts.append(_floats_text("vn ", N))
        cols.append((NF if NF is not None else F) + 1)
    if T is not None and N is not None:
        corner = "%d/%d/%d"
    elif T is not None:
        corner = "%d/%d"
    elif N is not None:
        corner = "%d//%d"
    else:
        corner = "%d"
    # columns interleaved corner by corner: (v0, t0, n0, v1, t1, n1, v2, t2, n2)
    flat = np.stack(cols, axis=2).reshape(F.shape[0], -1)
    row = "f " + " ".join([corner] * 3) + "\n"
    marks = list(data.materials) if data is not None else []
    starts = [0] + [t for t, _ in marks] + [F.shape[0]]
    names = [None] + [name for _, name in marks]
    for (a, b), name in zip(zip(starts[:-1], starts[1:]), names):
        if name is not None:
            parts.append(f"usemtl {name}\n")
        if b > a:
            parts.append((row * (b - a)) % tuple(flat[a:b].ravel().tolist()))
    return "".join(parts)


#: .mtl statements whose last token is a file (a texture map); options come before it
_MTL_MAPS = ("map_ka", "map_kd", "map_ks", "map_ke", "map_ns", "map_d", "map_bump", "bump", "disp",
             "decal", "refl", "norm", "map_pr", "map_pm", "map_ps", "map_norm")


def _mtl_textures(text: str) -> list:
    """The relative file names an .mtl's texture statements name (in order, once each)."""
    out = []
    for line in text.splitlines():
        toks = line.split("#", 1)[0].split()
        if len(toks) >= 2 and toks[0].lower() in _MTL_MAPS and toks[-1] not in out:
            out.append(toks[-1])
    return out


#: warnings of copy_materials already given (a run writes many frames: say each once)
_WARNED = set()


def _warn_once(message, *args):
    key = message % args
    if key not in _WARNED:
        _WARNED.add(key)
        logging.getLogger("arap_gle").warning("%s", key)


def _copy_once(src: Path, dst: Path, copied: list):
    """Copy ``src`` to ``dst`` unless ``dst`` is ``src`` or exists already (a file there is
    the user's or an earlier copy: never overwritten; a different one is warned about)."""
    import filecmp
    import shutil

    if not src.is_file():
        _warn_once("%s: not copied beside the written mesh: the input names it but there is "
                   "no such file", src)
        return
    if dst.exists():
        if dst.resolve() != src.resolve() and not filecmp.cmp(src, dst, shallow=False):
            _warn_once("%s: kept as it is (not replaced by the input's %s, which differs)", dst, src)
        return
    dst.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(src, dst)
    copied.append(dst)


def copy_materials(mesh, path) -> list:
    """Copy the ``.mtl`` files an OBJ mesh was read with (``mesh.file_data.mtllib``,
    relative to the file it was loaded from) and the textures they name to the same
    relative places beside ``path``, so that the written OBJ shows as the input did.
    Absolute or parent-folder (``..``) names and files already in place are left alone;
    nothing is ever overwritten. Returns the files copied.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from arap_gle import load_mesh, write_mesh
    >>> d = Path(tempfile.mkdtemp())
    >>> (d / "in").mkdir()
    >>> _ = (d / "in" / "m.obj").write_text("mtllib m.mtl\\nv 0 0 0\\nv 1 0 0\\nv 0 1 0\\nusemtl a\\nf 1 2 3\\n")
    >>> _ = (d / "in" / "m.mtl").write_text("newmtl a\\nmap_Kd -s 1 1 1 tex.png\\n")
    >>> _ = (d / "in" / "tex.png").write_bytes(b"png")
    >>> (d / "out").mkdir()
    >>> _ = write_mesh(d / "out" / "f.obj", load_mesh(d / "in" / "m.obj"))
    >>> sorted(p.name for p in (d / "out").iterdir())
    ['f.obj', 'm.mtl', 'tex.png']
    """
    data = getattr(mesh, "file_data", None)
    source = getattr(data, "source", None)
    copied = []
    if data is None or not data.mtllib or source is None:
        return copied
    src_dir, dst_dir = Path(source).resolve().parent, Path(path).resolve().parent
    if src_dir == dst_dir:
        return copied

    def relative(name):
        p = Path(name.replace("\\", "/"))
        return None if p.is_absolute() or ".." in p.parts else p

    for lib in data.mtllib:
        rel = relative(lib)
        if rel is None:
            continue
        _copy_once(src_dir / rel, dst_dir / rel, copied)
        try:
            text = (src_dir / rel).read_text(errors="replace")
        except OSError:
            continue
        for tex in _mtl_textures(text):
            trel = relative(tex)
            if trel is not None:  # texture names are relative to the .mtl
                _copy_once((src_dir / rel).parent / trel, (dst_dir / rel).parent / trel, copied)
    return copied


def _off_text(U, F):
    return (f"OFF\n{U.shape[0]} {F.shape[0]} 0\n" + _floats_text("", U)
            + ("3 %d %d %d\n" * F.shape[0]) % tuple(F.ravel().tolist()))


def _ply_bytes(U, F, N=None, T=None):
    props = [("x", "<f8"), ("y", "<f8"), ("z", "<f8")]
    cols = [U]
    if N is not None:
        props += [("nx", "<f8"), ("ny", "<f8"), ("nz", "<f8")]
        cols.append(N)
    if T is not None:
        props += [("u", "<f8"), ("v", "<f8")]
        cols.append(T)
    header = ("ply\nformat binary_little_endian 1.0\ncomment written by arap-gle\n"
              f"element vertex {U.shape[0]}\n"
              + "".join(f"property double {name}\n" for name, _ in props)
              + f"element face {F.shape[0]}\nproperty list uchar int vertex_indices\nend_header\n")
    verts = np.ascontiguousarray(np.concatenate(cols, axis=1), dtype="<f8")
    faces = np.empty(F.shape[0], dtype=[("n", "u1"), ("v", "<i4", (3,))])
    faces["n"] = 3
    faces["v"] = F
    return header.encode("ascii") + verts.tobytes() + faces.tobytes()


def _stl_bytes(U, F):
    tri = U[F]  # (m, 3, 3)
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(fn, axis=1, keepdims=True)
    fn = np.divide(fn, length, out=np.zeros_like(fn), where=length > 0)
    rec = np.zeros(F.shape[0], dtype=[("n", "<f4", (3,)), ("v", "<f4", (3, 3)), ("a", "<u2")])
    rec["n"] = fn
    rec["v"] = tri
    header = b"binary STL written by arap-gle".ljust(80, b" ")
    return header + np.uint32(F.shape[0]).tobytes() + rec.tobytes()


def write_ply(path, U, F):
    """Binary little-endian PLY with double coordinates, vertices in the given order
    (positions and triangles only; :func:`write_mesh` writes a mesh with what its file held).

    Parameters
    ----------
    path : str or os.PathLike
    U : (n, 3) array of positions
    F : (m, 3) array of vertex indices

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> import numpy as np
    >>> from arap_gle.mesh import load_mesh, shapes, write_ply
    >>> mesh = shapes.icosphere(1)
    >>> U = mesh.V * [1.0, 2.0, 0.5]
    >>> with tempfile.TemporaryDirectory() as d:
    ...     write_ply(Path(d) / "egg.ply", U, mesh.F)
    ...     back = load_mesh(Path(d) / "egg.ply")
    >>> bool(np.array_equal(back.V, U)), bool(np.array_equal(back.F, mesh.F))
    (True, True)
    """
    U = np.asarray(U, dtype=np.float64)
    with open(path, "wb") as fh:
        fh.write(_ply_bytes(U, np.asarray(F)))


def write_mesh(path, mesh, U=None, *, normals: str = "auto") -> Path:
    """Write ``mesh`` (at positions ``U``, default its own) as OBJ, OFF, PLY or STL.

    The format is the extension of ``path``. The vertex order is kept (except for STL,
    which has no shared vertices), and for OBJ and PLY the texture coordinates, normals
    and (OBJ) materials of the file the mesh was loaded from (``mesh.file_data``, a
    :class:`~arap_gle.mesh.readers.MeshData`) are written too: a deformed mesh keeps its
    texture coordinates. See :mod:`arap_gle.mesh.writers` for each format.

    Parameters
    ----------
    path : str or os.PathLike   ending in .obj, .off, .ply or .stl (any case); for a
                                :class:`~arap_gle.mesh.tetmesh.TetMesh` also .mesh (MEDIT:
                                its tets; the surface formats get its boundary surface)
    mesh : Mesh or TetMesh      its triangles ``F`` (m, 3), and ``file_data`` when loaded
    U : (n, 3) float64, optional   the positions to write (e.g. ``result.U``)
    normals : {"auto", "recompute", "input", "none"}
        ``"auto"``: the file's normals when ``U`` is None, recomputed for ``U`` otherwise
        (written only when the file had normals); ``"recompute"``: always recomputed
        (:func:`vertex_normals`); ``"input"``: the file's as read; ``"none"``: none.
        OFF and STL files hold no normals (STL's face normals are always recomputed).

    Returns
    -------
    Path   ``path``

    Raises
    ------
    OutputError
        An unsupported extension, or a path that cannot be written (a folder, a missing
        or read-only folder); nothing is written.
    MeshError
        ``U`` of the wrong shape or not finite (naming the vertex), or ``normals="input"``
        for a mesh whose file had none; nothing is written.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> import numpy as np
    >>> from arap_gle import load_mesh, shapes, write_mesh
    >>> mesh = shapes.icosphere(1)
    >>> with tempfile.TemporaryDirectory() as d:
    ...     p = write_mesh(Path(d) / "egg.obj", mesh, mesh.V * [1.0, 2.0, 0.5])
    ...     back = load_mesh(p)
    >>> bool(np.array_equal(back.V, mesh.V * [1.0, 2.0, 0.5])), bool(np.array_equal(back.F, mesh.F))
    (True, True)
    """
    from ..outpaths import atomic_write, check_output_file

    from .tetmesh import is_tet_mesh, write_medit

    path = Path(os.fspath(path))
    ext = path.suffix.lower()
    tets = is_tet_mesh(mesh)
    if tets and ext == ".mesh":  # a tet mesh as MEDIT, tets and boundary (igl.writeMESH)
        check_output_file(path)
        return atomic_write(path, write_medit(path, mesh, _positions(mesh, U, path)))
    if ext not in MESH_FORMATS:
        kind = f"as {path.suffix!r}" if path.suffix else "without an extension"
        raise OutputError(f"{path}: cannot write a mesh {kind}: arap-gle writes "
                          f"{', '.join(MESH_FORMATS)}", path)
    if normals not in _NORMALS:
        raise ValueError(f"normals must be one of {', '.join(_NORMALS)}, got {normals!r}")
    check_output_file(path)
    P = _positions(mesh, U, path)
    # a tet mesh in a surface format: its boundary surface (every vertex, in order)
    F = np.asarray(mesh.boundary_faces if tets else mesh.F, dtype=np.int64)
    data = getattr(mesh, "file_data", None)
    if ext == ".off":
        blob = _off_text(P, F)
    elif ext == ".stl":
        blob = _stl_bytes(P, F)
    else:
        N, NF = _normals(normals, data, P, F, U is not None, path)
        T, TF = _texcoords(data)
        if ext == ".obj":
            blob = _obj_text(P, F, data, N, NF, T, TF)
        else:
            n = P.shape[0]
            N = None if N is None else _per_vertex(N, NF, F, n, "normal", path)
            T = None if T is None else _per_vertex(T, TF, F, n, "texture coordinate", path)
            blob = _ply_bytes(P, F, N, T)
    atomic_write(path, blob)
    if ext == ".obj":
        copy_materials(mesh, path)
    return path
