r"""Mesh file readers: OBJ, OFF and PLY read here, vertex order kept, every bad file an error.

libigl's ``read_triangle_mesh`` is the reference for what is read and how:

- **Polygons** become triangle fans from their first corner, in file order: the face
  ``c0 c1 … c(k-1)`` becomes ``(c0, c1, c2), (c0, c2, c3), …, (c0, c(k-2), c(k-1))``,
  exactly libigl's triangulation of OFF and OBJ polygons (its PLY reader returns quads
  and pentagons untriangulated, and aborts the process on a PLY that mixes face sizes;
  here PLY polygons are fanned the same way).
- **PLY triangle strips** (``element tristrips`` with ``property list int int
  vertex_indices``, ``-1`` restarting a strip) are unrolled with alternating orientation,
  the orientation restarting with each strip: ``s0 s1 s2 s3`` gives ``(s0, s1, s2),
  (s1, s3, s2)``. Triangles with a repeated corner, which strips use to join pieces, are
  zero-area by construction and are dropped (libigl keeps them as faces).
- **Texture coordinates and normals** are not used by the meshes, but are kept on the
  :class:`MeshData` (and ``mesh.file_data``): per corner for OBJ (``vt``/``vn`` with their
  own indices), per vertex for PLY (``u v``/``s t``, ``nx ny nz``) and NOFF/STOFF.

Files that are not what they say are :class:`~arap_gle.errors.MeshError` naming the file,
the line (text formats) or byte offset (binary PLY), and what was expected: OFF counts that
do not match the data, truncated vertex or face lines, a face whose count disagrees with
its indices, OBJ indices that are 0 or out of range, PLY element counts that exceed the
data, data left over after what the header declares, text that is not a mesh.

The text readers are vectorised (the lines are split once, the numbers converted by numpy
in one call); when a block does not convert, the offending line is found by reading that
block line by line, so errors cost time only when there is one.
"""
from __future__ import annotations

import re
import warnings
from dataclasses import dataclass, field
from itertools import chain

import numpy as np

from ..errors import MeshError

__all__ = ["MeshData", "read_off", "read_obj", "read_ply", "fan_triangulate", "unroll_strips"]


@dataclass
class MeshData:
    """What a mesh file holds, triangulated.

    Attributes
    ----------
    V : (n, 3) float64      vertex positions, in file order
    F : (m, 3) int64        triangles (polygons fanned, strips unrolled)
    texcoords : (t, 2) float64 or None
    texcoord_faces : (m, 3) int64 or None   per-corner indices into ``texcoords``
        (OBJ); None with ``texcoords`` given means one texture coordinate per vertex
    normals : (k, 3) float64 or None
    normal_faces : (m, 3) int64 or None      like ``texcoord_faces``, for ``normals``
    polygons : int          faces of the file with more than three corners
    strips : int            triangle strips read (PLY)
    face_source : (m,) int64 or None   for each triangle, the face (or strip) of the file
        it came from, when that differs from the triangle's own index
    mtllib : tuple of str   the material libraries an OBJ names (``mtllib`` lines)
    materials : tuple of (int, str)   OBJ ``usemtl`` statements: the first triangle each
        applies to, and the material's name (filled by :func:`arap_gle.mesh.io.read_mesh`)
    """

    V: np.ndarray
    F: np.ndarray
    texcoords: np.ndarray | None = None
    texcoord_faces: np.ndarray | None = None
    normals: np.ndarray | None = None
    normal_faces: np.ndarray | None = None
    polygons: int = 0
    strips: int = 0
    face_source: np.ndarray | None = field(default=None, repr=False)
    mtllib: tuple = ()
    materials: tuple = ()


def fan_triangulate(flat, counts):
    """Triangle fans of polygons given as one flat index list.

    Parameters
    ----------
    flat : (sum(counts),) int array   the polygons' corners, one polygon after the other
    counts : (p,) int array           corners per polygon, each at least 3

    Returns
    -------
    T : (sum(counts) - 2 p, 3) int64   polygon ``c0 … c(k-1)`` as ``(c0, c(j+1), c(j+2))``
    source : (len(T),) int64           the polygon of each triangle

    Examples
    --------
    >>> T, src = fan_triangulate([0, 1, 2, 3, 4, 5, 6], [4, 3])
    >>> T.tolist(), src.tolist()
    ([[0, 1, 2], [0, 2, 3], [4, 5, 6]], [0, 0, 1])
    """
    flat = np.asarray(flat, dtype=np.int64)
    counts = np.asarray(counts, dtype=np.int64)
    starts = np.cumsum(counts) - counts
    ntri = counts - 2
    source = np.repeat(np.arange(counts.size), ntri)
    j = np.arange(source.size) - np.repeat(np.cumsum(ntri) - ntri, ntri)
    first = starts[source]
    T = np.stack([flat[first], flat[first + 1 + j], flat[first + 2 + j]], axis=1)
    return T, source


def unroll_strips(strips):
    """Triangles of triangle strips (``-1`` restarts a strip), orientation alternating.

    Parameters
    ----------
    strips : sequence of (k,) int arrays

    Returns
    -------
    T : (t, 3) int64        triangles without a repeated corner (the joins of strips)
    source : (t,) int64     the strip of each triangle

    Examples
    --------
    >>> T, _ = unroll_strips([[0, 1, 2, 3, -1, 4, 5, 6, 6, 7, 8]])
    >>> T.tolist()
    [[0, 1, 2], [1, 3, 2], [4, 5, 6], [6, 8, 7]]
    """
    out, src = [], []
    for k, s in enumerate(strips):
        s = np.asarray(s, dtype=np.int64)
        cuts = np.flatnonzero(s == -1)
        for seg in np.split(s, cuts):
            seg = seg[seg != -1] if seg.size and seg[0] == -1 else seg
            if seg.size < 3:
                continue
            a, b, c = seg[:-2], seg[1:-1], seg[2:]
            odd = (np.arange(a.size) % 2) == 1
            T = np.stack([a, np.where(odd, c, b), np.where(odd, b, c)], axis=1)
            keep = (T[:, 0] != T[:, 1]) & (T[:, 1] != T[:, 2]) & (T[:, 0] != T[:, 2])
            out.append(T[keep])
            src.append(np.full(int(keep.sum()), k, dtype=np.int64))
    if not out:
        return np.zeros((0, 3), dtype=np.int64), np.zeros(0, dtype=np.int64)
    return np.concatenate(out), np.concatenate(src)


# ----------------------------------------------------------------------------- helpers
def _content_lines(text, comment="#"):
    """``(line numbers from 1, stripped lines)`` of the lines that hold something once a
    comment is cut off."""
    nums, lines = [], []
    has_comment = comment in text
    for i, line in enumerate(text.splitlines(), start=1):
        if has_comment:
            line = line.partition(comment)[0]
        line = line.strip()
        if line:
            nums.append(i)
            lines.append(line)
    return nums, lines


def _is_number(token) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _show(line, limit=60) -> str:
    return repr(line if len(line) <= limit else line[:limit] + "...")


def _floats(rows, width, path, nums, what):
    """(len(rows), width) float64 of the first ``width`` tokens of each split row; a row
    with fewer tokens or a token that is not a number is an error naming its line."""
    lens = np.fromiter(map(len, rows), dtype=np.int64, count=len(rows))
    short = np.flatnonzero(lens < width)
    if short.size:
        i = int(short[0])
        raise MeshError(f"{path}: line {nums[i]}: {what(i)}: expected {width} numbers, found "
                        f"{lens[i]} ({_show(' '.join(rows[i]))})")
    cut = rows if (lens == width).all() else [r[:width] for r in rows]
    try:
        return np.array(list(chain.from_iterable(cut)), dtype=np.float64).reshape(-1, width)
    except ValueError:
        for i, r in enumerate(cut):
            for t in r:
                try:
                    float(t)
                except ValueError:
                    raise MeshError(f"{path}: line {nums[i]}: {what(i)}: {t!r} is not a number "
                                    f"({_show(' '.join(rows[i]))})") from None
        raise  # pragma: no cover - numpy refused what float() accepts


def _ints(tokens, path, where):
    """int64 array of string tokens; a token that is not a whole number is an error
    naming the line ``where(k)`` gives for token ``k``."""
    try:
        return np.array(tokens, dtype=np.int64)
    except (ValueError, OverflowError):
        for k, t in enumerate(tokens):
            try:
                v = int(t)
            except ValueError:
                raise MeshError(f"{path}: {where(k)}: {t!r} is not a whole number") from None
            if not -2**63 <= v < 2**63:
                raise MeshError(f"{path}: {where(k)}: {t} is out of any index range") from None
        raise  # pragma: no cover


# ----------------------------------------------------------------------------- OFF
_OFF_KEYWORD = re.compile(r"^(ST)?(C)?(N)?(4)?(n)?OFF$")


def read_off(text: str, path: str) -> MeshData:
    """An OFF file (``OFF``, ``COFF``, ``NOFF``, ``STOFF`` and their combinations) read
    exactly as its header declares: ``nv nf ne`` counts, ``nv`` vertex lines of at least
    three numbers, ``nf`` face lines ``k i1 … ik`` with an optional colour (1, 3 or 4
    values), ``#`` comments and blank lines anywhere, nothing after the last face.

    Examples
    --------
    >>> d = read_off("OFF\\n4 1 0\\n0 0 0\\n1 0 0\\n1 1 0\\n0 1 0\\n4 0 1 2 3\\n", "quad.off")
    >>> d.F.tolist(), d.polygons
    ([[0, 1, 2], [0, 2, 3]], 1)
    """
    nums, lines = _content_lines(text)
    if not lines:
        raise MeshError(f"{path}: the file is empty (only comments)")
    head = lines[0].split()
    m = _OFF_KEYWORD.match(head[0])
    if not m:
        raise MeshError(f"{path}: line {nums[0]}: not an OFF file: expected the header keyword "
                        f"OFF (or COFF, NOFF, STOFF), found {_show(lines[0])}")
    st, _, has_n, four, dim = m.groups()
    if four or dim or (len(head) > 1 and head[1].upper() == "BINARY"):
        raise MeshError(f"{path}: line {nums[0]}: {head[0]}{' BINARY' if len(head) > 1 else ''} "
                        "files are not supported (only 3-D text OFF)")
    if len(head) > 1:  # counts on the header line: "OFF 8 6 0"
        counts, k = head[1:], 0
        cnum = nums[0]
    else:
        if len(lines) < 2:
            raise MeshError(f"{path}: line {nums[0]}: the file ends after the OFF keyword; "
                            "expected the counts 'vertices faces edges'")
        counts, k, cnum = lines[1].split(), 1, nums[1]
    try:
        if len(counts) not in (2, 3):
            raise ValueError
        nv, nf = int(counts[0]), int(counts[1])
        if nv < 0 or nf < 0:
            raise ValueError
    except ValueError:
        raise MeshError(f"{path}: line {cnum}: expected the counts 'vertices faces edges' "
                        f"(whole numbers, not negative), found {_show(' '.join(counts))}") from None
    first = k + 1
    have_v = min(nv, len(lines) - first)
    if have_v < nv:
        raise MeshError(f"{path}: line {cnum} declares {nv} vertices and {nf} faces, but the file "
                        f"ends after {have_v} vertex lines (line {nums[-1]})")
    vnums = nums[first:first + nv]
    fast = None if (has_n or st) else _parse_block(" ".join(lines[first:first + nv]), "", 3 * nv,
                                                     np.float64)
    normals = texcoords = None
    if fast is not None:
        V = fast.reshape(-1, 3)
    else:
        vrows = [l.split() for l in lines[first:first + nv]]
        V = _floats(vrows, 3, path, vnums, lambda i: f"vertex {i}")
    if has_n or st:
        # NOFF: normals follow the coordinates; STOFF: texture coordinates end the line
        try:
            if has_n:
                normals = _floats([r[3:] for r in vrows], 3, path, vnums, lambda i: f"normal of vertex {i}")
            if st:
                texcoords = _floats([r[-2:] for r in vrows], 2, path, vnums,
                                    lambda i: f"texture coordinates of vertex {i}")
        except MeshError as exc:
            raise MeshError(f"{exc} (the header {head[0]} declares them)") from None
    f0 = first + nv
    fnums = nums[f0:f0 + nf]
    if len(fnums) < nf:
        last = nums[f0 - 1] if f0 - 1 >= 0 else cnum
        hint = ""
        if not (has_n or st or m.group(2)):  # plain OFF: a vertex line holds 3 numbers
            odd = [i for i, l in enumerate(lines[first:f0]) if len(l.split()) != 3]
            if odd:
                hint = (f"; line {vnums[odd[0]]}, read as vertex {odd[0]}, holds "
                        f"{len(lines[first + odd[0]].split())} values: does the header declare "
                        "more vertices than the file holds?")
        raise MeshError(f"{path}: line {cnum} declares {nv} vertices and {nf} faces, but the file "
                        f"ends after {len(fnums)} face lines (line {nums[-1] if fnums else last})"
                        + hint)
    tri = _parse_block(" ".join(lines[f0:f0 + nf]), "", 4 * nf, np.int64)
    if tri is not None:
        tri = tri.reshape(-1, 4)
        if not ((tri[:, 0] == 3).all() and (tri[:, 1:] >= 0).all() and (tri[:, 1:] < nv).all()):
            tri = None
    if tri is not None:  # triangles only, in range: the common file, parsed in one call
        F, polygons, source = np.ascontiguousarray(tri[:, 1:]), 0, None
    else:
        frows = [l.split() for l in lines[f0:f0 + nf]]
        F, polygons, source = _off_faces(frows, fnums, nv, path)
    if len(lines) > f0 + nf:
        j = f0 + nf
        raise MeshError(f"{path}: line {nums[j]}: the header (line {cnum}) declares {nv} vertices "
                        f"and {nf} faces, but the file goes on after them: {_show(lines[j])}")
    return MeshData(V, F, texcoords=texcoords, normals=normals, polygons=polygons,
                    face_source=source)


def _off_faces(frows, fnums, nv, path):
    if not frows:
        return np.zeros((0, 3), dtype=np.int64), 0, None

    def face(i):
        return f"line {fnums[i]}: face {i}"

    lens = np.fromiter(map(len, frows), dtype=np.int64, count=len(frows))
    try:
        counts = _ints([r[0] for r in frows], path, lambda i: f"{face(i)}: the corner count")
    except MeshError as exc:
        i = next(i for i, r in enumerate(frows) if not r[0].lstrip("+-").isdigit())
        if len(frows[i]) == 3 and all(_is_number(t) for t in frows[i]):
            raise MeshError(f"{exc} (a vertex line? does the header declare fewer vertices than "
                            "the file holds?)") from None
        raise
    extra = lens - 1 - counts
    bad = np.flatnonzero((counts < 3) | (extra < 0) | (extra == 2) | (extra > 4))
    if bad.size:
        i = int(bad[0])
        c, have = int(counts[i]), int(lens[i]) - 1
        if c < 3:
            why = f"a face needs at least 3 corners, the count is {c}"
        elif have < c:
            why = f"the count says {c} corners but {have} indices follow"
        else:
            why = (f"the count says {c} corners but {have} values follow ({have - c} after the "
                   "indices; a colour has 1, 3 or 4)")
        hint = ""
        if len(frows[i]) == 3 and all(_is_number(t) for t in frows[i]):
            hint = " (a vertex line? does the header declare fewer vertices than the file holds?)"
        raise MeshError(f"{path}: {face(i)}: {why} ({_show(' '.join(frows[i]))}){hint}")
    if (counts == 3).all():
        flat_tokens = list(chain.from_iterable(r[1:4] for r in frows))
    else:
        flat_tokens = list(chain.from_iterable(r[1:1 + c] for r, c in zip(frows, counts.tolist())))
    starts = np.cumsum(counts) - counts

    def where(k):
        i = int(np.searchsorted(starts, k, side="right") - 1)
        return f"{face(i)}: index {k - starts[i]}"

    flat = _ints(flat_tokens, path, where)
    out = np.flatnonzero((flat < 0) | (flat >= nv))
    if out.size:
        k = int(out[0])
        i = int(np.searchsorted(starts, k, side="right") - 1)
        raise MeshError(f"{path}: {face(i)}: vertex index {flat[k]} is out of range (the file "
                        f"has {nv} vertices, numbered from 0)")
    if (counts == 3).all():
        return flat.reshape(-1, 3), 0, None
    T, source = fan_triangulate(flat, counts)
    return T, int((counts > 3).sum()), source


# ----------------------------------------------------------------------------- OBJ
_OBJ_STATEMENTS = frozenset(
    "v vt vn vp f fo l p o g s mg usemtl mtllib maplib usemap lod shadow_obj trace_obj bevel "
    "c_interp d_interp ctech stech cstype deg bmat step curv curv2 surf parm trim hole scrv sp "
    "end con call csh".split())


def read_obj(text: str, path: str) -> MeshData:
    """A Wavefront OBJ file: ``v`` (x y z, anything after ignored), ``vt``, ``vn`` and
    ``f`` statements (``i``, ``i/t``, ``i//n``, ``i/t/n``; indices from 1, negative ones
    relative to the statements read so far); lines, points, groups, materials and the
    other OBJ statements are skipped.

    Examples
    --------
    >>> d = read_obj("v 0 0 0\\nv 1 0 0\\nv 1 1 0\\nv 0 1 0\\nf 1 2 3 4\\nf -4 -2 -1\\n", "q.obj")
    >>> d.F.tolist()
    [[0, 1, 2], [0, 2, 3], [0, 2, 3]]
    """
    fast = _obj_fast(text)
    if fast is not None:
        return fast
    blocks = {"v": ([], []), "vt": ([], []), "vn": ([], []), "f": ([], [])}
    v_lines, v_nums = blocks["v"]
    f_lines, f_nums = blocks["f"]
    vt_lines, vn_lines = blocks["vt"][0], blocks["vn"][0]
    f_before = []
    unknown = None
    for i, line in enumerate(text.splitlines(), start=1):
        if "#" in line:
            line = line.partition("#")[0]
        head = line[:2]
        if head == "v ":     # the common statements first, without splitting the line
            v_lines.append(line)
            v_nums.append(i)
            continue
        if head == "f ":
            f_lines.append(line)
            f_nums.append(i)
            f_before.append((len(v_lines), len(vt_lines), len(vn_lines)))
            continue
        toks = line.split()
        if not toks:
            continue
        key = toks[0]
        if key in blocks:
            blocks[key][0].append(line)
            blocks[key][1].append(i)
            if key == "f":
                f_before.append((len(v_lines), len(vt_lines), len(vn_lines)))
        elif unknown is None and key not in _OBJ_STATEMENTS:
            unknown = (i, line.strip())
    if not f_lines:
        if unknown is not None:
            raise MeshError(f"{path}: line {unknown[0]}: not an OBJ file: {_show(unknown[1])} is "
                            "not an OBJ statement (expected v, vt, vn, f, ...)")
        raise MeshError(f"{path}: the file holds no faces ({len(v_lines)} 'v' lines, no 'f' lines)")
    V = _obj_numbers(v_lines, v_nums, "v", 3, path, "vertex")
    n = V.shape[0]
    texcoords = (_obj_numbers(vt_lines, blocks["vt"][1], "vt", 2, path, "texture coordinate")
                 if vt_lines else None)
    normals = (_obj_numbers(vn_lines, blocks["vn"][1], "vn", 3, path, "normal")
               if vn_lines else None)
    f_rows = [line.split()[1:] for line in f_lines]
    lens = np.fromiter(map(len, f_rows), dtype=np.int64, count=len(f_rows))
    few = np.flatnonzero(lens < 3)
    if few.size:
        i = int(few[0])
        raise MeshError(f"{path}: line {f_nums[i]}: a face needs at least 3 corners, found "
                        f"{lens[i]} ({_show(' '.join(['f'] + f_rows[i]))})")
    tokens = list(chain.from_iterable(f_rows))
    starts = np.cumsum(lens) - lens
    before = np.array(f_before, dtype=np.int64).reshape(-1, 3)

    def line_of(k):
        return f_nums[int(np.searchsorted(starts, k, side="right") - 1)]

    slashed = any("/" in t for t in tokens)
    parts = [t.split("/") for t in tokens] if slashed else None
    vi = _obj_index([p[0] for p in parts] if slashed else tokens, lens, before[:, 0], n,
                    "vertex", path, line_of)
    tex = nrm = None
    if slashed:
        tex = _obj_optional(parts, 1, lens, before[:, 1], len(vt_lines), "texture coordinate",
                            path, line_of)
        nrm = _obj_optional(parts, 2, lens, before[:, 2], len(vn_lines), "normal", path, line_of)
    if (lens == 3).all():
        F, source, polygons = vi.reshape(-1, 3), None, 0
        tex = tex.reshape(-1, 3) if tex is not None else None
        nrm = nrm.reshape(-1, 3) if nrm is not None else None
    else:
        F, source = fan_triangulate(vi, lens)
        polygons = int((lens > 3).sum())
        tex = fan_triangulate(tex, lens)[0] if tex is not None else None
        nrm = fan_triangulate(nrm, lens)[0] if nrm is not None else None
    return MeshData(V, F, texcoords=texcoords, texcoord_faces=tex, normals=normals,
                    normal_faces=nrm, polygons=polygons, face_source=source)


def _obj_fast(text):
    """The whole file in a few C-speed passes (one selection of lines per kind of
    statement, one numeric parse per block) when it is plain: triangles only, positive
    indices in range, three numbers per vertex, no comments on those lines, no indented
    statements; None otherwise (then the line-by-line reader reads it, and names the line
    of any error)."""
    if "\t" in text:  # "v\t1 2 3" is a statement that startswith("v ") would miss
        return None
    lines = text.splitlines()
    v = [line for line in lines if line.startswith("v ")]
    f = [line for line in lines if line.startswith("f ")]
    if not v or not f or any(line[:1] in " \t" and line.strip() for line in lines):
        return None
    vt = [line for line in lines if line.startswith("vt ")] if "vt " in text else []
    vn = [line for line in lines if line.startswith("vn ")] if "vn " in text else []
    arrays = []
    for block, key, width in ((v, "v", 3), (vt, "vt", 2), (vn, "vn", 3)):
        if not block:
            arrays.append(None)
            continue
        vals = _parse_block(" ".join(block), key, width * len(block), np.float64)
        if vals is None:
            return None
        arrays.append(vals.reshape(-1, width))
    V, texcoords, normals = arrays
    tri = _obj_triangles(f, (V.shape[0], len(vt), len(vn)))
    if tri is None:
        return None
    F, tex, nrm = tri
    return MeshData(V, F, texcoords=texcoords, texcoord_faces=tex, normals=normals,
                    normal_faces=nrm)


def _parse_block(text, key, count, dtype):
    """The ``count`` numbers of ``text`` once the statement keyword ``key`` is blanked
    out, parsed by numpy in C; None when the text holds anything else (a comment, a word,
    a different number of values)."""
    if "#" in text:
        return None
    if key:
        text = text.replace(key, " ")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy warns, and stops, at what it cannot parse
        try:
            vals = np.fromstring(text, dtype=dtype, sep=" ")
        except (ValueError, DeprecationWarning):
            return None
    return vals if vals.size == count else None


def _obj_numbers(lines, nums, key, width, path, what):
    """(len(lines), width) float64 of ``key x y z`` lines; one split of the whole block
    when every line holds exactly ``width`` numbers, line by line otherwise."""
    rows = [line.split()[1:] for line in lines]
    return _floats(rows, width, path, nums, lambda i: f"{what} {i + 1}")


def _obj_triangles(lines, counts):
    """``(F, texture faces, normal faces)`` when every face is a triangle written the same
    way (``i``, ``i/t``, ``i//n`` or ``i/t/n``) with positive indices in range; None to
    let the line-by-line path read (or refuse) the faces."""
    text = " ".join(lines)
    if "-" in text or "#" in text:
        return None
    corners = 3 * len(lines)
    if "/" not in text:
        per, slots = 1, (0, None, None)
    elif "//" in text:
        text, per, slots = text.replace("//", " "), 2, (0, None, 1)
    else:
        per = text.count("/") // corners + 1
        if text.count("/") != (per - 1) * corners or per not in (2, 3):
            return None
        text, slots = text.replace("/", " "), {2: (0, 1, None), 3: (0, 1, 2)}[per]
    raw = _parse_block(text, "f", corners * per, np.int64)
    if raw is None:
        return None
    raw = raw.reshape(-1, 3, per) - 1
    out = []
    for k, slot in enumerate(slots):
        if slot is None:
            out.append(None)
            continue
        idx = raw[:, :, slot]
        if idx.size and (idx.min() < 0 or idx.max() >= counts[k]):
            return None
        out.append(np.ascontiguousarray(idx))
    return tuple(out)


def _obj_index(tokens, lens, before, count, what, path, line_of):
    """0-based indices of OBJ index tokens (1-based, negative = relative to the
    ``before`` statements of their kind read before the face)."""
    if any(t == "" for t in tokens):
        k = tokens.index("")
        raise MeshError(f"{path}: line {line_of(k)}: a face corner has no {what} index")
    raw = _ints(tokens, path, lambda k: f"line {line_of(k)}: {what} index")
    rel = np.repeat(before, lens)
    idx = np.where(raw > 0, raw - 1, rel + raw)
    bad = np.flatnonzero((raw == 0) | (idx < 0) | (idx >= count))
    if bad.size:
        k = int(bad[0])
        if raw[k] == 0:
            why = f"{what} index 0 (OBJ indices start at 1; negative ones count back)"
        elif raw[k] < 0:
            why = (f"{what} index {raw[k]} reaches before the first {what} ({rel[k]} read "
                   "before this face)")
        else:
            why = f"{what} index {raw[k]} is out of range (the file has {count})"
        raise MeshError(f"{path}: line {line_of(k)}: {why}")
    return idx


def _obj_optional(parts, slot, lens, before, count, what, path, line_of):
    """The ``slot``-th index of every corner (texture 1, normal 2) when every corner has
    one, else None (corners without one are common: ``i//n``, or ``vt`` on some faces)."""
    toks = [p[slot] if len(p) > slot else "" for p in parts]
    if any(t == "" for t in toks):
        return None
    return _obj_index(toks, lens, before, count, what, path, line_of)


# ----------------------------------------------------------------------------- PLY
_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}
_PLY_FORMATS = {"ascii": None, "binary_little_endian": "<", "binary_big_endian": ">"}


@dataclass
class _Element:
    name: str
    count: int
    line: int
    props: list = field(default_factory=list)  # (name, type) or (name, (count type, item type))


def _ply_header(data: bytes, path):
    if not data.startswith(b"ply"):
        raise MeshError(f"{path}: Not a ply file: the first line must be 'ply'")
    end = re.search(rb"end_header[ \t]*\r?\n", data)
    if end is None:
        raise MeshError(f"{path}: Not a ply file: no 'end_header' line")
    try:
        header = data[:end.start()].decode("ascii")
    except UnicodeDecodeError as exc:
        raise MeshError(f"{path}: the PLY header holds binary data (byte 0x{data[exc.start]:02x} "
                        f"at offset {exc.start})") from None
    fmt, elements = None, []
    lines = header.splitlines()
    for i, line in enumerate(lines[1:], start=2):
        toks = line.split()
        if not toks or toks[0] in ("comment", "obj_info"):
            continue

        def bad(expected):
            return MeshError(f"{path}: line {i}: expected {expected}, found {_show(line)}")

        if toks[0] == "format":
            if len(toks) != 3 or toks[1] not in _PLY_FORMATS:
                raise bad("'format ascii|binary_little_endian|binary_big_endian 1.0'")
            fmt = toks[1]
        elif toks[0] == "element":
            if len(toks) != 3 or not toks[2].isdigit():
                raise bad("'element NAME COUNT'")
            elements.append(_Element(toks[1], int(toks[2]), i))
        elif toks[0] == "property":
            if not elements:
                raise bad("an 'element' line before the first property")
            if len(toks) == 5 and toks[1] == "list" and toks[2] in _PLY_TYPES and toks[3] in _PLY_TYPES:
                elements[-1].props.append((toks[4], (_PLY_TYPES[toks[2]], _PLY_TYPES[toks[3]])))
            elif len(toks) == 3 and toks[1] in _PLY_TYPES:
                elements[-1].props.append((toks[2], _PLY_TYPES[toks[1]]))
            else:
                raise bad(f"'property TYPE NAME' or 'property list TYPE TYPE NAME' "
                          f"(types: {', '.join(sorted(set(_PLY_TYPES)))})")
        else:
            raise bad("'format', 'element', 'property', 'comment' or 'end_header'")
    if fmt is None:
        raise MeshError(f"{path}: the PLY header has no 'format' line")
    return fmt, elements, end.end(), len(lines) + 2  # the data start after 'end_header'


def read_ply(data: bytes, path: str) -> MeshData:
    """A PLY file, text or binary (either byte order): the ``vertex`` element (``x y z``,
    optional ``nx ny nz`` and ``u v`` / ``s t`` / ``texture_u texture_v``), ``face``
    (``vertex_indices`` or ``vertex_index``; polygons fanned) and ``tristrips``
    (``vertex_indices``, ``-1`` restarts) elements; other elements are read past.

    Examples
    --------
    >>> head = ("ply\\nformat ascii 1.0\\nelement vertex 4\\nproperty float x\\nproperty float y\\n"
    ...         "property float z\\nelement tristrips 1\\nproperty list int int vertex_indices\\n"
    ...         "end_header\\n")
    >>> d = read_ply((head + "0 0 0\\n1 0 0\\n0 1 0\\n1 1 0\\n4 0 1 2 3\\n").encode(), "s.ply")
    >>> d.F.tolist(), d.strips
    ([[0, 1, 2], [1, 3, 2]], 1)
    """
    fmt, elements, offset, body_line = _ply_header(data, path)
    names = [e.name for e in elements]
    if "vertex" not in names:
        raise MeshError(f"{path}: the PLY header declares no 'vertex' element")
    vel = elements[names.index("vertex")]
    pnames = [p[0] for p in vel.props]
    for c in "xyz":
        if c not in pnames:
            raise MeshError(f"{path}: line {vel.line}: the vertex element has no property {c!r}")
    read = _ply_ascii(data[offset:], body_line, elements, path) if fmt == "ascii" else \
        _ply_binary(data, offset, _PLY_FORMATS[fmt], elements, path)
    verts = read["vertex"]
    V = np.stack([verts[c] for c in "xyz"], axis=1).astype(np.float64)
    n = V.shape[0]
    normals = texcoords = None
    if all(c in pnames for c in ("nx", "ny", "nz")):
        normals = np.stack([verts[c] for c in ("nx", "ny", "nz")], axis=1).astype(np.float64)
    for u, v in (("u", "v"), ("s", "t"), ("texture_u", "texture_v")):
        if u in pnames and v in pnames:
            texcoords = np.stack([verts[u], verts[v]], axis=1).astype(np.float64)
            break
    tris, sources, polygons, strips = [], [], 0, 0
    offset_src = 0
    for el in elements:
        if el.name not in ("face", "tristrips"):
            continue
        lists = [p[0] for p in el.props if isinstance(p[1], tuple)]
        key = next((k for k in ("vertex_indices", "vertex_index") if k in lists), None)
        if key is None:
            raise MeshError(f"{path}: line {el.line}: the {el.name} element has no list property "
                            "'vertex_indices'")
        counts, flat, where = read[el.name][key]
        if el.name == "face":
            few = np.flatnonzero(counts < 3)
            if few.size:
                raise MeshError(f"{path}: {where(int(few[0]))}: a face needs at least 3 corners, "
                                f"found {counts[few[0]]}")
            _ply_range(flat, counts, n, path, where, allow=())
            if (counts == 3).all():
                T, src = flat.reshape(-1, 3), np.arange(counts.size)
            else:
                T, src = fan_triangulate(flat, counts)
                polygons += int((counts > 3).sum())
        else:
            _ply_range(flat, counts, n, path, where, allow=(-1,))
            starts = np.cumsum(counts) - counts
            T, src = unroll_strips([flat[s:s + c] for s, c in zip(starts, counts)])
            strips += int(counts.size)
        tris.append(T)
        sources.append(src + offset_src)
        offset_src += counts.size
    F = np.concatenate(tris).astype(np.int64) if tris else np.zeros((0, 3), dtype=np.int64)
    source = np.concatenate(sources) if tris else None
    if source is not None and source.size == F.shape[0] and np.array_equal(source, np.arange(F.shape[0])):
        source = None
    return MeshData(V, F, texcoords=texcoords, normals=normals, polygons=polygons,
                    strips=strips, face_source=source)


def _ply_range(flat, counts, n, path, where, allow):
    ok = (flat >= 0) & (flat < n)
    for a in allow:
        ok |= flat == a
    bad = np.flatnonzero(~ok)
    if bad.size:
        k = int(bad[0])
        row = int(np.searchsorted(np.cumsum(counts) - counts, k, side="right") - 1)
        raise MeshError(f"{path}: {where(row)}: vertex index {flat[k]} is out of range (the file "
                        f"has {n} vertices, numbered from 0)")


def _ply_ascii(body: bytes, first_line, elements, path):
    """Each element's rows, one line per row (as every PLY writer does)."""
    try:
        text = body.decode("ascii")
    except UnicodeDecodeError as exc:
        raise MeshError(f"{path}: not a text PLY file: binary data after the header (byte "
                        f"0x{body[exc.start]:02x})") from None
    nums, lines = [], []
    for i, line in enumerate(text.splitlines(), start=first_line):
        if line.strip():
            nums.append(i)
            lines.append(line)
    out, pos = {}, 0
    for el in elements:
        block = lines[pos:pos + el.count]
        rnums = nums[pos:pos + el.count]
        if len(block) < el.count:
            raise MeshError(f"{path}: line {el.line} declares {el.count} {el.name} elements, but the "
                            f"file ends after {len(block)} of them (line {nums[-1] if nums else first_line - 1})")
        pos += el.count
        out[el.name] = _ply_ascii_fast(block, rnums, el) or _ply_ascii_rows(
            [line.split() for line in block], rnums, el, path)
    if pos < len(lines):
        raise MeshError(f"{path}: line {nums[pos]}: the header declares "
                        f"{', '.join(f'{e.count} {e.name}' for e in elements)} elements, but the "
                        f"file goes on after them: {_show(lines[pos])}")
    return out


def _ply_ascii_fast(block, rnums, el):
    """The rows of a scalar-only element, or of a triangle-only face element, parsed in
    one call; None for anything else (then :func:`_ply_ascii_rows` reads them line by
    line, naming the line of any error)."""
    if not block:
        return None
    if all(not isinstance(t, tuple) for _, t in el.props):
        width = len(el.props)
        vals = _parse_block(" ".join(block), "", width * len(block), np.float64)
        if vals is None:
            return None
        vals = vals.reshape(-1, width)
        return {name: _declared(vals[:, j], t) for j, (name, t) in enumerate(el.props)}
    if len(el.props) == 1:
        vals = _parse_block(" ".join(block), "", 4 * len(block), np.int64)
        if vals is None:
            return None
        vals = vals.reshape(-1, 4)
        if not (vals[:, 0] == 3).all():
            return None
        return {el.props[0][0]: (vals[:, 0], vals[:, 1:].ravel(),
                                 lambda i: f"line {rnums[i]}: {el.name} {i}")}
    return None


def _ply_ascii_rows(rows, rnums, el, path):
    def where(i):
        return f"line {rnums[i]}: {el.name} {i}"

    scalars = all(not isinstance(t, tuple) for _, t in el.props)
    if scalars:
        width = len(el.props)
        lens = np.fromiter(map(len, rows), dtype=np.int64, count=len(rows))
        bad = np.flatnonzero(lens != width)
        if bad.size:
            i = int(bad[0])
            raise MeshError(f"{path}: {where(i)}: expected {width} values "
                            f"({' '.join(p[0] for p in el.props)}), found {lens[i]}")
        vals = _floats(rows, width, path, rnums, lambda i: f"{el.name} {i}") if rows else \
            np.zeros((0, width))
        return {name: _declared(vals[:, j], t) for j, (name, t) in enumerate(el.props)}
    if len(el.props) == 1:  # the common face / tristrips row: "k i1 ... ik"
        name = el.props[0][0]
        lens = np.fromiter(map(len, rows), dtype=np.int64, count=len(rows))
        counts = _ints([r[0] if r else "" for r in rows], path, lambda i: f"{where(i)}: the count")
        bad = np.flatnonzero(lens - 1 != counts)
        if bad.size:
            i = int(bad[0])
            raise MeshError(f"{path}: {where(i)}: the count says {counts[i]} values but "
                            f"{lens[i] - 1} follow ({_show(' '.join(rows[i]))})")
        flat = _ints(list(chain.from_iterable(r[1:] for r in rows)), path,
                     lambda k: f"{where(int(np.searchsorted(np.cumsum(counts), k, side='right')))}")
        return {name: (counts, flat, where)}
    # general rows: scalars and lists in header order
    cols = {name: [] for name, _ in el.props}
    for i, r in enumerate(rows):
        k = 0
        try:
            for name, t in el.props:
                if isinstance(t, tuple):
                    c = int(r[k])
                    item = float if t[1].startswith("f") else int
                    cols[name].append((c, [item(x) for x in r[k + 1:k + 1 + c]]))
                    if len(r) < k + 1 + c:
                        raise IndexError
                    k += 1 + c
                else:
                    cols[name].append(float(r[k]))
                    k += 1
        except (IndexError, ValueError):
            raise MeshError(f"{path}: {where(i)}: expected the properties "
                            f"{' '.join(p[0] for p in el.props)}, found {_show(' '.join(r))}") from None
        if k != len(r):
            raise MeshError(f"{path}: {where(i)}: {len(r) - k} values more than the properties "
                            f"{' '.join(p[0] for p in el.props)} ({_show(' '.join(r))})")
    out = {}
    for name, t in el.props:
        if isinstance(t, tuple):
            counts = np.array([c for c, _ in cols[name]], dtype=np.int64)
            flat = np.array(list(chain.from_iterable(v for _, v in cols[name])),
                            dtype=np.float64 if t[1].startswith("f") else np.int64)
            out[name] = (counts, flat, where)
        else:
            out[name] = _declared(np.array(cols[name], dtype=np.float64), t)
    return out


def _declared(values, t):
    """Text PLY values as the type the header declares them (``float`` is 32 bits), so
    that a text file and its binary twin read the same numbers, as libigl reads them."""
    return values.astype(t).astype(np.float64) if t == "f4" else values


def _ply_lists(data, offset, count, ct, it, ends):
    """``(counts, items, end offset)`` of ``count`` binary rows ``n v1 … vn``: a loop over
    the rows finds where each starts (each depends on the one before), one gather reads
    every item."""
    ct, it = np.dtype(ct), np.dtype(it)
    cs, size = ct.itemsize, it.itemsize
    starts, counts = [], []
    pos, total = offset, len(data)
    signed = ct.kind == "i"
    byteorder = "little" if ct.byteorder in ("<", "=", "|") else "big"
    for i in range(count):
        if pos + cs > total:
            raise ends(i)
        c = data[pos] if cs == 1 and not signed else int.from_bytes(data[pos:pos + cs], byteorder,
                                                                     signed=signed)
        pos += cs
        if c < 0 or pos + c * size > total:
            raise ends(i)
        starts.append(pos)
        counts.append(c)
        pos += c * size
    counts = np.array(counts, dtype=np.int64)
    first = np.repeat(np.array(starts, dtype=np.int64), counts)
    k = np.arange(first.size) - np.repeat(np.cumsum(counts) - counts, counts)
    at = (first + k * size)[:, None] + np.arange(size)
    raw = np.frombuffer(data, dtype=np.uint8)[at.ravel()]
    items = raw.view(it).astype(np.int64 if it.kind in "iu" else np.float64)
    return counts, items, pos


def _ply_binary(data: bytes, offset, order, elements, path):
    out = {}
    for el in elements:
        start = offset

        def where(i, el=el, start=start):
            return f"{el.name} {i} (the {el.name} data start at byte {start})"

        def short(need, el=el, start=start):
            return MeshError(f"{path}: line {el.line} declares {el.count} {el.name} elements "
                             f"({need}), but only {len(data) - start} bytes remain; the "
                             "file is truncated")

        def ends(i, el=el):
            return MeshError(f"{path}: line {el.line} declares {el.count} {el.name} elements, but "
                             f"the file ends in {el.name} {i} (at byte {len(data)}); the file is "
                             "truncated")

        if all(not isinstance(t, tuple) for _, t in el.props):
            dt = np.dtype([(name, order + t) for name, t in el.props])
            need = dt.itemsize * el.count
            if len(data) - offset < need:
                raise short(f"{need} bytes")
            arr = np.frombuffer(data, dtype=dt, count=el.count, offset=offset)
            offset += need
            out[el.name] = {name: arr[name].astype(np.float64) for name, _ in el.props}
            continue
        arr = None
        if el.count:
            # fast path: every list as long as the first row's (triangles, one strip)
            fixed, pos = [], offset
            for name, t in el.props:
                if isinstance(t, tuple):
                    ct = np.dtype(order + t[0])
                    if pos + ct.itemsize > len(data):
                        raise ends(0)
                    c = int(np.frombuffer(data, ct, 1, pos)[0])
                    fixed.append((name + "#n", order + t[0]))
                    if c > 0:
                        fixed.append((name, order + t[1], (c,)))
                    pos += ct.itemsize + c * np.dtype(t[1]).itemsize
                else:
                    fixed.append((name, order + t))
                    pos += np.dtype(t).itemsize
            dt = np.dtype(fixed)
            if len(data) - offset >= dt.itemsize * el.count:  # else: shorter rows, or truncated
                cand = np.frombuffer(data, dtype=dt, count=el.count, offset=offset)
                same = all((cand[name + "#n"] == cand[name + "#n"][0]).all()
                           for name, t in el.props if isinstance(t, tuple))
                if same:
                    arr = cand
                    offset += dt.itemsize * el.count
        cols = {}
        if arr is not None:
            for name, t in el.props:
                if isinstance(t, tuple):
                    counts = arr[name + "#n"].astype(np.int64)
                    flat = (arr[name].astype(np.int64).ravel() if name in arr.dtype.names
                            else np.zeros(0, dtype=np.int64))
                    cols[name] = (counts, flat, where)
                else:
                    cols[name] = arr[name].astype(np.float64)
        elif len(el.props) == 1:  # one list of varying length (polygons): offsets, then one gather
            name, (ct, it) = el.props[0]
            counts, flat, offset = _ply_lists(data, offset, el.count, order + ct, order + it, ends)
            cols[name] = (counts, flat, where)
        else:  # rows of different lengths with other properties: read row by row
            acc = {name: [] for name, _ in el.props}
            for i in range(el.count):
                for name, t in el.props:
                    if isinstance(t, tuple):
                        ct, it = np.dtype(order + t[0]), np.dtype(order + t[1])
                        if offset + ct.itemsize > len(data):
                            raise ends(i)
                        c = int(np.frombuffer(data, ct, 1, offset)[0])
                        offset += ct.itemsize
                        if c < 0 or offset + c * it.itemsize > len(data):
                            raise ends(i)
                        acc[name].append(np.frombuffer(data, it, c, offset).astype(np.int64))
                        offset += c * it.itemsize
                    else:
                        st = np.dtype(order + t)
                        if offset + st.itemsize > len(data):
                            raise ends(i)
                        acc[name].append(float(np.frombuffer(data, st, 1, offset)[0]))
                        offset += st.itemsize
            for name, t in el.props:
                if isinstance(t, tuple):
                    counts = np.array([a.size for a in acc[name]], dtype=np.int64)
                    flat = np.concatenate(acc[name]) if acc[name] else np.zeros(0, dtype=np.int64)
                    cols[name] = (counts, flat, where)
                else:
                    cols[name] = np.array(acc[name], dtype=np.float64)
        out[el.name] = cols
    rest = data[offset:]
    if rest.strip():
        raise MeshError(f"{path}: the header declares "
                        f"{', '.join(f'{e.count} {e.name}' for e in elements)} elements, but "
                        f"{len(rest)} bytes remain after them (from byte {offset})")
    return out
