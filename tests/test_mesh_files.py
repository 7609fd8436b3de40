"""Reading mesh files (issue 18 step 1, issue 19 step 6): every OBJ/OFF/PLY that libigl's
``read_triangle_mesh`` reads is read with the vertex order kept, polygons fanned as libigl
fans them, PLY triangle strips unrolled; where this reader and libigl's disagree, the test
says which is right and why. Every bad file (generated here) is an error naming the file,
the line (text formats) and what was expected. The file-based cases of the synthetic
corpus (a quad OFF, a polygon OBJ, a PLY of triangle strips) are edited by every method.
"""
from __future__ import annotations

import logging

import igl
import numpy as np
import pytest

import arap_gle as ag
from arap_gle import Mesh, MeshError, ROI, SceneError, load_mesh
from arap_gle.mesh.io import read_mesh, write_ply
from arap_gle.mesh.readers import fan_triangulate


# ------------------------------------------------------------------------ file writers
def _off(V, faces, header="OFF"):
    lines = [header, f"{len(V)} {len(faces)} 0"]
    lines += [" ".join(repr(float(x)) for x in v) for v in V]
    lines += [" ".join(map(str, [len(f), *f])) for f in faces]
    return "\n".join(lines) + "\n"


def _obj(V, faces, extra=""):
    lines = [f"v {' '.join(repr(float(x)) for x in v)}" for v in V]
    lines += ["f " + " ".join(str(i + 1) for i in f) for f in faces]
    return extra + "\n".join(lines) + "\n"


def _ply_ascii(V, faces=None, strips=None, vtype="double"):
    head = ["ply", "format ascii 1.0", f"element vertex {len(V)}",
            f"property {vtype} x", f"property {vtype} y", f"property {vtype} z"]
    body = [" ".join(repr(float(x)) for x in v) for v in V]
    if faces is not None:
        head += [f"element face {len(faces)}", "property list uchar int vertex_indices"]
        body += [" ".join(map(str, [len(f), *f])) for f in faces]
    if strips is not None:
        head += [f"element tristrips {len(strips)}", "property list int int vertex_indices"]
        body += [" ".join(map(str, [len(s), *s])) for s in strips]
    return "\n".join(head + ["end_header"] + body) + "\n"


def _ply_binary(V, faces, order="<", count="u1", index="i4"):
    fmt = {"<": "binary_little_endian", ">": "binary_big_endian"}[order]
    names = {"u1": "uchar", "i4": "int", "u4": "uint", "i1": "char"}
    head = (f"ply\nformat {fmt} 1.0\nelement vertex {len(V)}\nproperty float x\nproperty float y\n"
            f"property float z\nelement face {len(faces)}\n"
            f"property list {names[count]} {names[index]} vertex_indices\nend_header\n").encode()
    body = np.asarray(V, dtype=order + "f4").tobytes()
    for f in faces:
        body += np.array([len(f)], dtype=order + count).tobytes() + np.array(f, dtype=order + index).tobytes()
    return head + body


# ------------------------------------------------------------------------ test meshes
def _quad_cube(k=4):
    """The surface of [0, 1]³ as k × k quads per side, outward, vertices shared."""
    index, V, quads = {}, [], []

    def vid(p):
        if p not in index:
            index[p] = len(V)
            V.append(np.array(p, dtype=float) / k)
        return index[p]

    for axis in range(3):
        u_ax, v_ax = [a for a in range(3) if a != axis]
        for side in (0, k):
            for i in range(k):
                for j in range(k):
                    corners = []
                    for du, dv in ((0, 0), (1, 0), (1, 1), (0, 1)):
                        p = [0, 0, 0]
                        p[axis], p[u_ax], p[v_ax] = side, i + du, j + dv
                        corners.append(vid(tuple(p)))
                    a, b, c = (V[corners[t]] for t in range(3))
                    outward = np.cross(b - a, c - a)[axis] * (1 if side else -1) > 0
                    quads.append(corners if outward else corners[::-1])
    return np.array(V), quads


def _dodecahedron():
    """A regular dodecahedron: 20 vertices, 12 pentagons (outward, corners in order)."""
    from scipy.spatial import ConvexHull

    p = (1 + 5 ** 0.5) / 2
    V = [(x, y, z) for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]
    for a in (-1, 1):
        for b in (-1, 1):
            V += [(0, a / p, b * p), (a / p, b * p, 0), (a * p, 0, b / p)]
    V = np.array(V, dtype=float)
    hull = ConvexHull(V)
    faces = []
    for normal in np.unique(np.round(hull.equations[:, :3], 9), axis=0):
        on = np.flatnonzero(np.abs(V @ normal - np.max(V @ normal)) < 1e-9)
        c = V[on].mean(axis=0)
        e1 = V[on[0]] - c
        e2 = np.cross(normal, e1)
        ang = np.arctan2((V[on] - c) @ e2, (V[on] - c) @ e1)
        faces.append(on[np.argsort(ang)].tolist())  # counter-clockwise seen from outside
    return V, faces


def _grid(rows=6, cols=7):
    """A bumpy (rows+1) × (cols+1) grid of vertices, row-major."""
    y, x = np.mgrid[0:rows + 1, 0:cols + 1].astype(float)
    z = 0.1 * np.sin(x) * np.cos(y)
    return np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1), rows, cols


def _grid_strips(rows, cols, joined):
    """The grid as one strip per row pair (restarted by -1), or as one strip whose rows
    are joined by repeated indices (two degenerate triangles per join, parity kept)."""
    strips = []
    for r in range(rows):
        s = []
        for c in range(cols + 1):
            s += [(r + 1) * (cols + 1) + c, r * (cols + 1) + c]
        strips.append(s)
    if not joined:
        return [sum(([*s, -1] for s in strips[:-1]), []) + strips[-1]]
    out = list(strips[0])
    for s in strips[1:]:
        if len(out) % 2:  # keep the orientation of the next row: even offset
            out += [out[-1]]
        out += [out[-1], s[0]] + s
    return [out]


def _write(tmp_path, name, content):
    p = tmp_path / name
    (p.write_bytes if isinstance(content, bytes) else p.write_text)(content)
    return p


# ------------------------------------------------------------------------ agreement with libigl
def _same_as_igl(p):
    m = load_mesh(p)
    V, F = igl.read_triangle_mesh(str(p))
    assert np.array_equal(m.V, V), p.name
    assert np.array_equal(m.F, F), p.name
    return m


def test_polygons_are_fanned_as_libigl_does(tmp_path):
    V, quads = _quad_cube()
    m = _same_as_igl(_write(tmp_path, "cube.off", _off(V, quads)))
    assert (m.n, m.m) == (98, 192) and m.file_data.polygons == 96
    assert m.diagnosis.clean and m.diagnosis.genus == 0
    # fan from the first corner, faces in file order: quad (a, b, c, d) → (a, b, c), (a, c, d)
    assert m.F[:2].tolist() == [[quads[0][0], quads[0][1], quads[0][2]],
                                [quads[0][0], quads[0][2], quads[0][3]]]
    D, pents = _dodecahedron()
    for name, text in (("d.off", _off(D, pents)), ("d.obj", _obj(D, pents))):
        m = _same_as_igl(_write(tmp_path, name, text))
        assert (m.n, m.m, m.file_data.polygons) == (20, 36, 12)
        assert m.diagnosis.clean and m.diagnosis.genus == 0
        assert m.F[2].tolist() == [pents[0][0], pents[0][3], pents[0][4]]
    # a mix of triangles and polygons, with comments, COFF colours and a one-line header
    mixed = "COFF 5 2 0\n# colours\n0 0 0 1 0 0 1\n1 0 0 1 0 0 1\n1.5 1 0 1 0 0 1\n" \
            "0.5 1.5 0 0 1 0 1\n-0.5 1 0 0 0 1 1\n3 0 1 2 255 0 0\n\n4 0 2 3 4 0.5 0.5 0.5 1\n"
    _same_as_igl(_write(tmp_path, "mixed.off", mixed))


def test_obj_statements(tmp_path):
    """Texture coordinates and normals (kept per corner, fanned like the faces), negative
    indices, groups, materials, lines and points (skipped), an unreferenced vertex kept."""
    text = ("# a quad and a triangle\nmtllib x.mtl\no thing\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n"
            "v 9 9 9\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 0 1\ng part\nusemtl red\ns off\n"
            "f 1/1/1 2/2/1 3/3/1 4/4/1\nl 1 2\np 3\nv 2 0 0\nf -5/1/1 -1/2/1 -4/3/1\n")
    p = _write(tmp_path, "q.obj", text)
    m = _same_as_igl(p)
    d = m.file_data
    assert m.F.tolist() == [[0, 1, 2], [0, 2, 3], [1, 5, 2]]
    assert d.texcoord_faces.tolist() == [[0, 1, 2], [0, 2, 3], [0, 1, 2]]
    assert d.normal_faces.tolist() == [[0, 0, 0]] * 3 and d.normals.tolist() == [[0, 0, 1]]
    assert d.texcoords.shape == (4, 2)
    assert m.diagnosis.finding("unreferenced-vertex").ids == (4,)
    # i//n corners: no texture coordinates, normals kept; mixed forms: none kept
    d = read_mesh(_write(tmp_path, "n.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//1\n"))
    assert d.texcoord_faces is None and d.normal_faces.tolist() == [[0, 0, 0]]
    d = read_mesh(_write(tmp_path, "m.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2 3\n"))
    assert d.F.tolist() == [[0, 1, 2]] and d.texcoord_faces is None


def test_obj_fast_and_line_by_line_paths_agree(tmp_path):
    """A plain file is read in a few vectorised passes, one with polygons, negative indices
    or comments line by line: the same mesh either way."""
    m = ag.shapes.icosphere(2)
    plain = _write(tmp_path, "plain.obj", _obj(m.V, m.F))
    slow = _write(tmp_path, "slow.obj", _obj(m.V, m.F, extra="# comment\n").replace(
        "f 1 ", "f -%d " % m.n, 0) + "v 5 5 5 # one more\n")
    a, b = read_mesh(plain), read_mesh(slow)
    assert np.array_equal(a.V, m.V) and np.array_equal(a.F, m.F)
    assert np.array_equal(b.V[:m.n], m.V) and np.array_equal(b.F, m.F)
    for p in (plain, slow):
        _same_as_igl(p)


def test_tabs_and_latin1_comments(tmp_path):
    """``v\t…`` statements (which a fast path keyed on "v " would miss) and a comment in
    Latin-1 (as old exporters write accents) read as libigl reads them."""
    m = ag.shapes.icosphere(1)
    text = _obj(m.V, m.F).replace("f ", "f\t", 3) + "v\t5 5 5\n"   # a stray vertex, tabbed
    got = _same_as_igl(_write(tmp_path, "tabs.obj", text))
    assert got.n == m.n + 1 and np.array_equal(got.V[:m.n], m.V) and np.array_equal(got.F, m.F)
    q = _write(tmp_path, "latin.obj", "# cr\xe9\xe9 par un vieux logiciel\n".encode("latin-1")
               + _obj(m.V, m.F).encode())
    assert np.array_equal(_same_as_igl(q).F, m.F)
    r = _write(tmp_path, "latin.off", b"OFF\n# \xe9t\xe9\n" + _off(m.V, m.F.tolist())[4:].encode())
    assert np.array_equal(_same_as_igl(r).F, m.F)


@pytest.mark.parametrize("kind", ["ascii-double", "ascii-float", "binary-le", "binary-be", "binary-uint"])
def test_ply_triangles_agree_with_libigl(tmp_path, kind):
    m = ag.shapes.icosphere(2)
    V = m.V * [1.0, 0.7, 1.3] + 0.123456789
    if kind.startswith("ascii"):
        content = _ply_ascii(V, m.F.tolist(), vtype=kind.split("-")[1])
    else:
        content = _ply_binary(V, m.F.tolist(), order=">" if kind == "binary-be" else "<",
                              index="u4" if kind == "binary-uint" else "i4")
    got = _same_as_igl(_write(tmp_path, f"{kind}.ply", content))
    if kind != "ascii-double":  # 32-bit floats, declared: a text file reads as its binary twin
        assert np.array_equal(got.V, V.astype(np.float32).astype(np.float64))


def test_ply_polygons(tmp_path):
    """libigl returns a PLY of quads as quads (an m × 4 "triangle" mesh) and aborts the
    process on one that mixes face sizes; here both are fanned like OFF and OBJ polygons:
    the same triangles as libigl's reading of the same polygons as OFF."""
    V, quads = _quad_cube(2)
    p = _write(tmp_path, "quads.ply", _ply_ascii(V, quads))
    Vi, Q = igl.read_triangle_mesh(str(p))
    assert Q.shape[1] == 4                                 # libigl: not triangles
    m = load_mesh(p)
    assert np.array_equal(m.V, Vi) and np.array_equal(m.F, fan_triangulate(Q.ravel(), [4] * len(Q))[0])
    Voff, Foff = igl.read_triangle_mesh(str(_write(tmp_path, "quads.off", _off(V, quads))))
    assert np.array_equal(m.F, Foff)
    D, pents = _dodecahedron()
    faces = [pents[0]] + [[f[0], f[1], f[2]] for f in pents[1:]]  # mixed sizes (not a surface)
    m = read_mesh(_write(tmp_path, "mixed.ply", _ply_ascii(D, faces)))
    b = read_mesh(_write(tmp_path, "mixed.off", _off(D, faces)))
    assert np.array_equal(m.F, b.F) and m.polygons == 1
    # binary rows of different lengths take the row-by-row path
    m2 = read_mesh(_write(tmp_path, "mixed-bin.ply", _ply_binary(D, faces)))
    assert np.array_equal(m2.F, b.F)
    assert np.array_equal(m2.V, D.astype(np.float32).astype(np.float64))


def test_ply_face_properties_beside_the_indices(tmp_path):
    """MeshLab writes per-corner texture coordinates as a float list and colours as scalars
    in the face element (libigl aborts the process on it: its lists must share one type);
    read in text and in binary, the indices are the same."""
    head = ("ply\nformat {fmt} 1.0\ncomment TextureFile t.png\nelement vertex 4\nproperty float x\n"
            "property float y\nproperty float z\nelement face 2\nproperty list uchar int vertex_indices\n"
            "property list uchar float texcoord\nproperty uchar red\nend_header\n")
    text = head.format(fmt="ascii") + ("0 0 0\n1 0 0\n1 1 0\n0 1 0\n3 0 1 2 6 0 0 1 0 1 1 255\n"
                                       "3 0 2 3 6 0 0 1 1 0.5 1 128\n")
    a = read_mesh(_write(tmp_path, "tc.ply", text))
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], "<f4")
    body = V.tobytes()
    for f, uv, red in (([0, 1, 2], [0, 0, 1, 0, 1, 1], 255), ([0, 2, 3], [0, 0, 1, 1, 0.5, 1], 128)):
        body += bytes([3]) + np.array(f, "<i4").tobytes() + bytes([6]) + np.array(uv, "<f4").tobytes() + bytes([red])
    b = read_mesh(_write(tmp_path, "tcb.ply", head.format(fmt="binary_little_endian").encode() + body))
    for d in (a, b):
        assert d.F.tolist() == [[0, 1, 2], [0, 2, 3]] and np.array_equal(d.V, V.astype(np.float64))
    # rows of different lengths beside other properties: read row by row
    quad = V.tobytes() + bytes([4]) + np.array([0, 1, 2, 3], "<i4").tobytes() + bytes([8]) \
        + np.zeros(8, "<f4").tobytes() + bytes([7]) + bytes([3]) + np.array([0, 2, 3], "<i4").tobytes() \
        + bytes([0]) + bytes([9])
    c = read_mesh(_write(tmp_path, "tcq.ply", head.format(fmt="binary_little_endian").encode() + quad))
    assert c.F.tolist() == [[0, 1, 2], [0, 2, 3], [0, 2, 3]] and c.polygons == 1
    with pytest.raises(MeshError, match=r"declares 2 face elements, but the file ends in face 1"):
        read_mesh(_write(tmp_path, "tcq-cut.ply", head.format(fmt="binary_little_endian").encode() + quad[:-3]))


def test_ply_triangle_strips(tmp_path):
    V, rows, cols = _grid()
    # restarted strips: exactly libigl's triangles
    p = _write(tmp_path, "strips.ply", _ply_ascii(V, strips=_grid_strips(rows, cols, joined=False)))
    m = _same_as_igl(p)
    assert m.m == 2 * rows * cols and m.file_data.strips == 1
    d = m.diagnosis
    assert d.clean and d.boundary_loops == 1 and d.genus == 0 and d.n_components == 1
    # consistently oriented: every interior edge is used once in each direction
    E = np.concatenate([m.F[:, [0, 1]], m.F[:, [1, 2]], m.F[:, [2, 0]]])
    assert len({tuple(e) for e in E.tolist()}) == len(E)
    # joined by repeated indices: libigl keeps the joins as faces, which are zero-area by
    # construction (a corner repeated); this reader drops them and the surface is the same
    q = _write(tmp_path, "joined.ply", _ply_ascii(V, strips=_grid_strips(rows, cols, joined=True)))
    j = load_mesh(q)
    Vi, Fi = igl.read_triangle_mesh(str(q))
    repeated = (Fi[:, 0] == Fi[:, 1]) | (Fi[:, 1] == Fi[:, 2]) | (Fi[:, 0] == Fi[:, 2])
    assert repeated.sum() > 0 and np.array_equal(j.F, Fi[~repeated])
    assert np.array_equal(np.sort(np.sort(j.F, axis=1), axis=0), np.sort(np.sort(m.F, axis=1), axis=0))
    assert j.diagnosis.clean
    theirs = Mesh(Vi, Fi, "libigl's reading")
    assert theirs.diagnosis.finding("degenerate-face").count == repeated.sum()
    with pytest.raises(MeshError, match="degenerate"):
        Mesh(Vi, Fi, strict=True)
    # binary strips, and faces and strips in one file
    head = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(V)}\nproperty double x\n"
            f"property double y\nproperty double z\nelement face 1\nproperty list uchar int vertex_indices\n"
            "element tristrips 1\nproperty list int int vertex_indices\nend_header\n").encode()
    s = _grid_strips(rows, cols, joined=False)[0]
    body = V.astype("<f8").tobytes() + bytes([3]) + np.array([0, 1, cols + 1], "<i4").tobytes() \
        + np.array([len(s)] + s, "<i4").tobytes()
    b = read_mesh(_write(tmp_path, "both.ply", head + body))
    assert b.F.shape[0] == 1 + 2 * rows * cols and b.F[0].tolist() == [0, 1, cols + 1]
    assert np.array_equal(b.F[1:], m.F)


def test_where_libigl_reads_junk_this_reader_refuses(tmp_path):
    """OBJ indices start at 1: libigl reads ``f 0 1 2`` as index -1 and an index past the
    last vertex as is; both are errors here, naming the line."""
    for name, face, needle in (("zero.obj", "f 0 1 2", "vertex index 0 (OBJ indices start at 1"),
                               ("big.obj", "f 1 2 9", "vertex index 9 is out of range (the file has 3)")):
        p = _write(tmp_path, name, f"v 0 0 0\nv 1 0 0\nv 1 1 0\n{face}\n")
        V, F = igl.read_triangle_mesh(str(p))
        assert F.min() < 0 or F.max() >= len(V)          # libigl: an index outside the mesh
        with pytest.raises(MeshError) as e:
            load_mesh(p)
        assert str(e.value) == f"{p}: line 4: {needle}" or str(e.value).startswith(f"{p}: line 4: {needle}")


def test_noff_and_stoff_keep_normals_and_texture_coordinates(tmp_path):
    p = _write(tmp_path, "n.off", "NOFF\n3 1 0\n0 0 0 0 0 1\n1 0 0 0 0 1\n0 1 0 0 0 1\n3 0 1 2\n")
    d = read_mesh(p)
    assert d.normals.tolist() == [[0, 0, 1]] * 3
    _same_as_igl(p)
    d = read_mesh(_write(tmp_path, "t.off", "STOFF\n3 1 0\n0 0 0 0 0\n1 0 0 1 0\n0 1 0 0 1\n3 0 1 2\n"))
    assert d.texcoords.tolist() == [[0, 0], [1, 0], [0, 1]]


# ------------------------------------------------------------------------ bad files
_T = "0 0 0\n1 0 0\n0 1 0\n0 0 1\n"              # four vertices
_TF = "3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n"     # the tetrahedron's faces
_PH = "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"

BAD = [
    # OFF: counts that do not match the data, truncated lines, counts that disagree
    ("more-faces.off", "OFF\n4 5 0\n" + _T + _TF,
     "line 2 declares 4 vertices and 5 faces, but the file ends after 4 face lines (line 10)"),
    ("fewer-faces.off", "OFF\n4 2 0\n" + _T + _TF,
     "line 9: the header (line 2) declares 4 vertices and 2 faces, but the file goes on after them: '3 0 3 2'"),
    ("more-vertices.off", "OFF\n5 4 0\n" + _T + _TF,
     "line 2 declares 5 vertices and 4 faces, but the file ends after 3 face lines (line 10); line 7, "
     "read as vertex 4, holds 4 values: does the header declare more vertices than the file holds?"),
    ("fewer-vertices.off", "OFF\n3 4 0\n" + _T + _TF,
     "line 6: face 0: a face needs at least 3 corners, the count is 0 ('0 0 1') (a vertex line? does "
     "the header declare fewer vertices than the file holds?)"),
    ("short-vertex.off", "OFF\n4 4 0\n0 0 0\n1 0\n0 1 0\n0 0 1\n" + _TF,
     "line 4: vertex 1: expected 3 numbers, found 2 ('1 0')"),
    ("word-vertex.off", "OFF\n4 4 0\n0 0 0\n1 zero 0\n0 1 0\n0 0 1\n" + _TF,
     "line 4: vertex 1: 'zero' is not a number ('1 zero 0')"),
    ("short-face.off", "OFF\n4 4 0\n" + _T + "3 0 2 1\n3 0 1\n3 0 3 2\n3 1 2 3\n",
     "line 8: face 1: the count says 3 corners but 2 indices follow ('3 0 1')"),
    ("long-face.off", "OFF\n4 4 0\n" + _T + "3 0 2 1\n3 0 1 3 2 1\n3 0 3 2\n3 1 2 3\n",
     "line 8: face 1: the count says 3 corners but 5 values follow (2 after the indices; a colour has 1, 3 or 4)"),
    ("index.off", "OFF\n4 4 0\n" + _T + "3 0 2 1\n3 0 1 3\n3 0 3 9\n3 1 2 3\n",
     "line 9: face 2: vertex index 9 is out of range (the file has 4 vertices, numbered from 0)"),
    ("negative.off", "OFF\n4 4 0\n" + _T + "3 0 2 -1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n",
     "line 7: face 0: vertex index -1 is out of range"),
    ("float-index.off", "OFF\n4 4 0\n" + _T + "3 0 2 1.5\n3 0 1 3\n3 0 3 2\n3 1 2 3\n",
     "line 7: face 0: index 2: '1.5' is not a whole number"),
    ("huge-index.off", "OFF\n4 4 0\n" + _T + "3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 99999999999999999999\n",
     "line 10: face 3: index 2: 99999999999999999999 is out of any index range"),
    ("counts.off", "OFF\nfour 4 0\n" + _T + _TF,
     "line 2: expected the counts 'vertices faces edges' (whole numbers, not negative), found 'four 4 0'"),
    ("no-counts.off", "OFF\n", "line 1: the file ends after the OFF keyword"),
    ("words.off", "hello\nthis is not a mesh\n",
     "line 1: not an OFF file: expected the header keyword OFF (or COFF, NOFF, STOFF), found 'hello'"),
    ("binary-off.off", "OFF BINARY\n4 4 0\n", "line 1: OFF BINARY files are not supported"),
    # OBJ: indices that are 0, out of range, before the first vertex; short lines; no mesh
    ("zero.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n",
     "line 4: vertex index 0 (OBJ indices start at 1; negative ones count back)"),
    ("range.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 4\n",
     "line 5: vertex index 4 is out of range (the file has 3)"),
    ("before.obj", "v 0 0 0\nv 1 0 0\nf -1 -2 -3\nv 0 1 0\n",
     "line 3: vertex index -3 reaches before the first vertex (2 read before this face)"),
    ("texture.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2/2 3/1\n",
     "line 5: texture coordinate index 2 is out of range (the file has 1)"),
    ("huge-index.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99999999999999999999\n",
     "line 4: vertex index: 99999999999999999999 is out of any index range"),
    ("two-corners.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n",
     "line 4: a face needs at least 3 corners, found 2 ('f 1 2')"),
    ("short-v.obj", "v 0 0 0\nv 1 0\nv 0 1 0\nf 1 2 3\n", "line 2: vertex 2: expected 3 numbers, found 2 ('1 0')"),
    ("word-v.obj", "v 0 0 0\nv 1 x 0\nv 0 1 0\nf 1 2 3\n", "line 2: vertex 2: 'x' is not a number ('1 x 0')"),
    ("word-f.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 three\n", "line 4: vertex index: 'three' is not a whole number"),
    ("empty-corner.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 /2 3\n", "line 4: a face corner has no vertex index"),
    ("words.obj", "hello\nthis is not a mesh\n",
     "line 1: not an OBJ file: 'hello' is not an OBJ statement (expected v, vt, vn, f, ...)"),
    ("points.obj", "v 0 0 0\nv 1 0 0\np 1 2\n", "the file holds no faces (2 'v' lines, no 'f' lines)"),
    # PLY: element counts beyond the data, data beyond the counts, rows that disagree
    ("short-faces.ply", _PH + "element face 5\nproperty list uchar int vertex_indices\nend_header\n" + _T + _TF,
     "line 7 declares 5 face elements, but the file ends after 4 of them (line 17)"),
    ("short-vertices.ply", _PH.replace("vertex 4", "vertex 6") + "end_header\n" + _T,
     "line 3 declares 6 vertex elements, but the file ends after 4 of them (line 11)"),
    ("extra.ply", _PH + "element face 3\nproperty list uchar int vertex_indices\nend_header\n" + _T + _TF,
     "line 17: the header declares 4 vertex, 3 face elements, but the file goes on after them: '3 1 2 3'"),
    ("row.ply", _PH + "element face 4\nproperty list uchar int vertex_indices\nend_header\n" + _T
     + "3 0 2 1\n3 0 1\n3 0 3 2\n3 1 2 3\n", "line 15: face 1: the count says 3 values but 2 follow ('3 0 1')"),
    ("vertex-row.ply", _PH + "end_header\n0 0 0\n1 0\n0 1 0\n0 0 1\n",
     "line 9: vertex 1: expected 3 values (x y z), found 2"),
    ("index.ply", _PH + "element face 4\nproperty list uchar int vertex_indices\nend_header\n" + _T
     + "3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 7\n",
     "line 17: face 3: vertex index 7 is out of range (the file has 4 vertices, numbered from 0)"),
    ("strip-index.ply", _PH + "element tristrips 1\nproperty list int int vertex_indices\nend_header\n" + _T
     + "5 0 1 2 -1 -2\n", "line 14: tristrips 0: vertex index -2 is out of range"),
    ("no-vertex.ply", "ply\nformat ascii 1.0\nelement point 1\nproperty float x\nend_header\n1\n",
     "the PLY header declares no 'vertex' element"),
    ("no-z.ply", "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n1 2\n",
     "line 3: the vertex element has no property 'z'"),
    ("header.ply", "ply\nformat ascii 1.0\nelement vertex 1\nproperty float\nend_header\n1\n",
     "line 4: expected 'property TYPE NAME' or 'property list TYPE TYPE NAME'"),
    ("format.ply", "ply\nformat text 1.0\nend_header\n",
     "line 2: expected 'format ascii|binary_little_endian|binary_big_endian 1.0'"),
    ("no-end.ply", "ply\nformat ascii 1.0\nelement vertex 1\n", "Not a ply file: no 'end_header' line"),
    ("words.ply", "hello\nthis is not a mesh\n", "Not a ply file: the first line must be 'ply'"),
    ("one-corner.ply", _PH + "element face 1\nproperty list uchar int vertex_indices\nend_header\n" + _T
     + "2 0 1\n", "face 0: a face needs at least 3 corners, found 2"),
]


@pytest.mark.parametrize("name, content, needle", BAD, ids=[b[0] for b in BAD])
def test_bad_text_files_name_the_file_line_and_expectation(tmp_path, name, content, needle):
    p = _write(tmp_path, name, content)
    with pytest.raises(MeshError) as e:
        load_mesh(p)
    msg = str(e.value)
    assert msg.startswith(f"{p}: "), msg
    assert needle in msg, msg
    assert "unpack" not in msg and "inhomogeneous" not in msg and "sequence" not in msg


def _binary_tet(order="<"):
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
    return _ply_binary(V, [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], order=order)


@pytest.mark.parametrize("cut, needle", [
    (-1, "line 7 declares 4 face elements, but the file ends in face 3 (at byte"),
    (-51, "line 7 declares 4 face elements, but the file ends in face 0 (at byte"),
    (-60, "line 3 declares 4 vertex elements (48 bytes), but only 40 bytes remain; the file is truncated"),
])
def test_truncated_binary_ply(tmp_path, cut, needle):
    data = _binary_tet()
    assert load_mesh(_write(tmp_path, "whole.ply", data)).m == 4
    p = _write(tmp_path, "cut.ply", data[:cut])
    with pytest.raises(MeshError) as e:
        load_mesh(p)
    assert str(e.value).startswith(f"{p}: ") and needle in str(e.value), str(e.value)


def test_binary_ply_with_data_left_over_and_bad_indices(tmp_path):
    p = _write(tmp_path, "long.ply", _binary_tet() + b"\x01\x02\x03")
    with pytest.raises(MeshError, match=r"declares 4 vertex, 4 face elements, but 3 bytes remain after them"):
        load_mesh(p)
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.0]])
    p = _write(tmp_path, "idx.ply", _ply_binary(V, [[0, 1, 5]]))
    with pytest.raises(MeshError, match=r"idx.ply: face 0 \(the face data start at byte \d+\): vertex index 5 is out of range"):
        load_mesh(p)


# ------------------------------------------------------------------------ strict, laplacian, warning
def _bowtie_off(tmp_path):
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0.0]])
    return _write(tmp_path, "bowtie.off", _off(V, [[0, 1, 2], [0, 3, 4]]))


def test_strict_and_laplacian_pass_through(tmp_path):
    p = _bowtie_off(tmp_path)
    m = load_mesh(p)
    assert m.laplacian == "intrinsic" and m.diagnosis.finding("non-manifold-vertex").ids == (0,)
    with pytest.raises(MeshError, match=r"^bowtie.off: non-manifold vertices.*vertex 0 has 2 fans"):
        load_mesh(p, strict=True)
    assert load_mesh(p, laplacian="cotan").laplacian == "cotan"
    q = _write(tmp_path, "tet.off", "OFF\n4 4 0\n" + _T + _TF)
    assert load_mesh(q).laplacian == "cotan" and load_mesh(q, laplacian="intrinsic").laplacian == "intrinsic"
    assert load_mesh(q, strict=True).m == 4
    with pytest.raises(MeshError, match="unknown laplacian 'robust'"):
        load_mesh(q, laplacian="robust")


def test_the_diagnosis_warning_is_logged_once(tmp_path, caplog):
    caplog.set_level(logging.WARNING, logger="arap_gle")
    m = load_mesh(_bowtie_off(tmp_path))
    recs = [r for r in caplog.records if r.name == "arap_gle"]
    assert len(recs) == 1 and recs[0].levelno == logging.WARNING
    assert recs[0].getMessage() == m.diagnosis.warning() != ""
    caplog.clear()
    load_mesh(_write(tmp_path, "tet.off", "OFF\n4 4 0\n" + _T + _TF))
    assert not [r for r in caplog.records if r.name == "arap_gle"]


def _scene(tmp_path, mesh_table, name="s.toml"):
    p = tmp_path / name
    p.write_text(f"[mesh]\n{mesh_table}\n\n[[handle]]\nselect = {{ ids = [1] }}\ntranslate = [0, 0, 0.1]\n\n"
                 "[[handle]]\nselect = { ids = [3] }\n\n[method]\nname = \"naive-laplacian\"\n")
    return p


def test_scene_mesh_keys(tmp_path):
    from arap_gle.scene.loader import load_scene

    _bowtie_off(tmp_path)
    s = load_scene(_scene(tmp_path, 'path = "bowtie.off"'))
    assert s.mesh.laplacian == "intrinsic"
    assert load_scene(_scene(tmp_path, 'path = "bowtie.off"\nlaplacian = "cotan"')).mesh.laplacian == "cotan"
    p = _scene(tmp_path, 'path = "bowtie.off"\nstrict = true')
    with pytest.raises(SceneError) as e:
        load_scene(p)
    assert str(e.value).startswith(f"{p}: [mesh]: bowtie.off: non-manifold vertices")
    for table, needle in (
            ('path = "bowtie.off"\nstrict = "yes"', "[mesh]: strict must be true or false, got 'yes'"),
            ('path = "bowtie.off"\nlaplacian = "cot"',
             "[mesh]: laplacian must be one of 'auto', 'cotan', 'intrinsic', got 'cot' (did you mean 'cotan'?)"),
            ('path = "bowtie.off"\nstrikt = true', "unknown key 'strikt' in [mesh] with path (did you mean 'strict'?)"),
            ('generate = "icosphere"\nsubdivisions = 1\nlaplacian = 3', "laplacian must be one of")):
        p = _scene(tmp_path, table)
        with pytest.raises(SceneError) as e:
            load_scene(p)
        assert str(e.value).startswith(f"{p}: ") and needle in str(e.value), str(e.value)
    g = load_scene(_scene(tmp_path, 'generate = "icosphere"\nsubdivisions = 1\nlaplacian = "intrinsic"\nstrict = true'))
    assert g.mesh.laplacian == "intrinsic" and g.mesh_source["laplacian"] == "intrinsic"
    assert np.array_equal(g.mesh.V, ag.shapes.icosphere(1).V)


def test_cli_prints_the_warning_once_even_quiet(tmp_path, capsys):
    from arap_gle.cli import main

    _bowtie_off(tmp_path)
    p = _scene(tmp_path, 'path = "bowtie.off"\nlaplacian = "cotan"')
    for argv in (["run", str(p), "--out", str(tmp_path / "o1")],
                 ["--quiet", "run", str(p), "--out", str(tmp_path / "o2")]):
        assert main(argv) == 0
        err = capsys.readouterr().err
        lines = [line for line in err.splitlines() if line.startswith("arap-gle: warning: ")]
        want = load_mesh(tmp_path / "bowtie.off", laplacian="cotan").diagnosis.warning()
        assert lines == [f"arap-gle: warning: {want}"], err
    capsys.readouterr()
    assert len(logging.getLogger("arap_gle").handlers) == 0   # main removed its handler


# ------------------------------------------------------------------------ every method on the file cases
def _file_cases(tmp_path):
    V, quads = _quad_cube(3)
    D, pents = _dodecahedron()
    G, rows, cols = _grid()
    return {
        "quad.off": _write(tmp_path, "quad.off", _off(V, quads)),
        "polygon.obj": _write(tmp_path, "polygon.obj", _obj(D, pents)),
        "strips.ply": _write(tmp_path, "strips.ply", _ply_ascii(G, strips=_grid_strips(rows, cols, joined=True))),
    }


@pytest.mark.parametrize("name", ["quad.off", "polygon.obj", "strips.ply"])
def test_every_method_edits_the_file_cases(tmp_path, name):
    p = _file_cases(tmp_path)[name]
    m = load_mesh(p)
    assert load_mesh(p, strict=True).m == m.m   # clean: strict reads it as well
    H = np.array([int(m.V[:, 0].argmin()), int(m.V[:, 0].argmax())])
    C = m.V[H] + [[0, 0, 0], [0.05, 0.1, 0.2]]
    tol = 1e-10 * m.bbox_diagonal

    def check(U, hard=True):
        assert U.shape == m.V.shape and np.isfinite(U).all()
        if hard:
            assert np.abs(U[H] - C).max() <= tol

    def monotone(e):
        e = np.asarray(e)
        assert np.all(np.diff(e) <= 1e-10 * max(1.0, abs(e[0])))

    check(ag.naive_laplacian(m, H, C))
    check(ag.gradient_editing(m, H, C))
    U = m.V + ag.gle_solve(ag.ExactKernel(m, "bilaplacian"), H, C - m.V[H])
    check(U)
    assert np.abs(U - ag.naive_laplacian(m, H, C)).max() <= 1e-8 * m.bbox_diagonal
    for energy in ("spokes", "spokes_and_rims"):
        res = ag.arap(m, H, C, energy=energy, iterations=10)
        check(res.U)
        monotone(res.energies)
    K = ag.SpectralKernel(m, min(15, m.n - 1), "gradient", progress=False)
    for ed in (ag.Editor(m), ag.Editor(m, K, step="subspace")):
        res = ed.solve(H, C, iterations=10, tol=0)
        check(res.U)
        if ed.minimizes:
            monotone(res.energies)
    roi = ROI.grow(m, H, 2)
    for U in (ag.naive_laplacian(m, H, C, roi=roi), ag.arap(m, H, C, iterations=5, roi=roi).U):
        check(U)
        assert np.array_equal(U[roi.fixed], m.V[roi.fixed])


def test_write_ply_round_trip_keeps_every_bit(tmp_path):
    m = ag.shapes.icosphere(2)
    U = m.V * np.pi
    write_ply(tmp_path / "u.ply", U, m.F)
    back = read_mesh(tmp_path / "u.ply")
    assert np.array_equal(back.V, U) and np.array_equal(back.F, m.F)


def test_every_truncation_is_an_error_or_cuts_the_last_line(tmp_path):
    """Each file cut at every byte: a MeshError naming the file, never another exception;
    an OFF or PLY cut that still loads lost only part of its last line (their headers
    declare the counts; a binary PLY needs every byte). An OBJ declares no counts: cut
    between statements it is a smaller valid OBJ."""
    V, quads = _quad_cube(1)
    G, rows, cols = _grid(1, 2)
    files = {"t.off": _off(V, quads).encode(), "t.obj": _obj(V, quads).encode(),
             "t.ply": _ply_ascii(V, quads).encode(), "b.ply": _ply_binary(V, quads),
             "s.ply": _ply_ascii(G, strips=_grid_strips(rows, cols, joined=True)).encode()}
    logging.disable(logging.WARNING)  # the cut meshes' diagnosis warnings
    try:
        for name, data in files.items():
            p = tmp_path / name
            last_line = data.rstrip().rfind(b"\n")
            for k in range(len(data)):
                p.write_bytes(data[:k])
                try:
                    load_mesh(p)
                except MeshError as exc:
                    assert str(exc).startswith(f"{p}: "), str(exc)
                else:
                    assert name == "t.obj" or (name != "b.ply" and k > last_line), (name, k)
    finally:
        logging.disable(logging.NOTSET)


def test_coordinates_the_numerics_cannot_hold_are_refused_at_load(tmp_path, capsys):
    """Issue 19, step 6: a file with coordinates near 1e154 (squared edge lengths overflow in
    the energy) is refused at load with the range stated and exit 2; nothing is written.
    Just inside the range it loads."""
    from arap_gle.cli import main as cli_main
    from arap_gle.mesh.io import COORDINATE_LIMIT

    tet = "3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n"
    p = tmp_path / "big.off"
    p.write_text("OFF\n4 4 0\n0 0 0\n1e154 0 0\n0 1e154 0\n0 0 1e154\n" + tet)
    with pytest.raises(MeshError, match=r"big.off: coordinates beyond ±1e\+150 at vertex 1 .*3 vertices"):
        load_mesh(p)
    s = tmp_path / "s.toml"
    s.write_text(f'[mesh]\npath = "{p}"\n[[handle]]\nname = "a"\nselect = {{ ids = [0] }}\n'
                 '[[handle]]\nname = "b"\nselect = { ids = [3] }\ntranslate = [0.0, 0.0, 1e153]\n')
    assert cli_main(["--quiet", "run", str(s), "--out", str(tmp_path / "o")]) == 2
    assert "coordinates beyond" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
    ok = tmp_path / "ok.off"
    ok.write_text(f"OFF\n4 4 0\n0 0 0\n{COORDINATE_LIMIT} 0 0\n0 {COORDINATE_LIMIT} 0\n0 0 {COORDINATE_LIMIT}\n" + tet)
    assert load_mesh(ok).n == 4
