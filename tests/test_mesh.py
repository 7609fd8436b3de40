"""Mesh loading and validation: every error names the offending element."""
import numpy as np
import pytest
import trimesh

import arap_gle as ag
from arap_gle import Mesh, MeshError, load_mesh
from meshdata import SHARED

TET_V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
TET_F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])


def test_tetrahedron_ok():
    m = Mesh(TET_V, TET_F)
    assert m.V.dtype == np.float64 and m.F.dtype == np.int64
    assert m.n == 4 and m.n_components == 1
    # cotangent matrix rows sum to zero, mass is the surface area
    assert abs(m.L.sum(axis=1)).max() < 1e-14
    area = trimesh.Trimesh(TET_V, TET_F, process=False).area
    assert m.mass.sum() == pytest.approx(area)


@pytest.mark.parametrize("V, F, needle", [
    (np.vstack([TET_V[:3], [np.nan, 0, 0]]), TET_F, "non-finite coordinates at vertex 3"),
    (np.vstack([TET_V[:2], [0, np.inf, 0], TET_V[3]]), TET_F, "non-finite coordinates at vertex 2"),
    (np.vstack([TET_V[:3], [0, 0, -np.inf]]), TET_F, "non-finite coordinates at vertex 3"),
    (TET_V, np.vstack([TET_F[:2], [0, -1, 2], TET_F[3]]),
     "face index out of range (mesh has 4 vertices) at face 2; face 2 is [0, -1, 2]"),
    (TET_V, np.array([[0, 1, 2, 3]]), "non-triangle faces"),
    (TET_V, np.vstack([TET_F[:3], [1, 2, 7]]), "face index out of range (mesh has 4 vertices) at face 3"),
    (np.vstack([TET_V, [2, 0, 0]]), np.vstack([TET_F, [0, 1, 4]]), "degenerate (zero-area) faces: 4"),
    (TET_V, np.vstack([TET_F, [0, 1, 1]]), "degenerate (zero-area) faces: 4"),
    (np.vstack([TET_V, [0, 0, -1]]), np.vstack([TET_F, [0, 1, 4]]), "edge (0, 1) is shared by faces 0, 1, 4"),
    (np.vstack([TET_V, [5, 5, 5]]), TET_F, "unreferenced vertices (in no face): 4"),
])
def test_validation_names_element(V, F, needle):
    with pytest.raises(MeshError) as e:
        Mesh(V, F, strict=True)
    assert needle in str(e.value)
    assert isinstance(e.value, ValueError)


def test_load_keeps_vertex_order_of_every_shared_mesh():
    import igl
    for name in ["decimated-knight.off", "decimated-max.obj", "bumpy.off", "camelhead.off"]:
        m = load_mesh(SHARED / name)
        V, F = igl.read_triangle_mesh(str(SHARED / name))
        assert np.array_equal(m.V, V) and np.array_equal(m.F, F), name


@pytest.mark.parametrize("ext", [".obj", ".off", ".ply", ".stl"])
def test_formats_round_trip(tmp_path, ext):
    tm = trimesh.creation.icosphere(subdivisions=1)
    p = tmp_path / f"s{ext}"
    tm.export(p)
    m = load_mesh(p)
    assert m.n == len(tm.vertices) and m.m == len(tm.faces)
    if ext != ".stl":  # STL stores no shared vertices; the loader merges them
        assert np.allclose(m.V, tm.vertices, atol=1e-6)
    assert m.n_components == 1


def test_load_errors(tmp_path):
    with pytest.raises(MeshError, match="no such mesh file"):
        load_mesh(tmp_path / "missing.off")
    (tmp_path / "x.xyz").write_text("1 2 3\n")
    with pytest.raises(MeshError, match="unsupported mesh format"):
        load_mesh(tmp_path / "x.xyz")
    (tmp_path / "bad.off").write_text("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 9\n")
    with pytest.raises(MeshError):
        load_mesh(tmp_path / "bad.off")


def test_components_and_pinning():
    a = ag.shapes.icosphere(1)
    V = np.vstack([a.V, a.V + [3, 0, 0]])
    F = np.vstack([a.F, a.F + a.n])
    m = Mesh(V, F, name="two")
    assert m.n_components == 2
    assert np.array_equal(np.bincount(m.component_labels), [a.n, a.n])
    N = m.null_space
    assert N.shape == (m.n, 2)
    assert np.allclose(N.T @ (m.mass[:, None] * N), np.eye(2))
    m.require_pinned([0, a.n])
    with pytest.raises(MeshError, match="connected component 1 has no handle"):
        m.require_pinned([0, 1])
    # issue 18: a component with no handle stays at rest (bit for bit), as in libigl's ARAP
    assert np.array_equal(m.free_vertices([0]), np.arange(a.n, 2 * a.n))
    U = ag.naive_laplacian(m, [0], [[0, 0, 1.0]])
    assert np.array_equal(U[a.n:], m.V[a.n:]) and np.array_equal(U[0], [0, 0, 1.0])
    U = ag.arap(m, [0], [[0, 0, 1.0]], iterations=1).U
    assert np.array_equal(U[a.n:], m.V[a.n:]) and np.array_equal(U[0], [0, 0, 1.0])


# ------------------------------------------------------- scale, manifold vertices, files
@pytest.mark.parametrize("scale", [1e154, 1e300, 1e-150, 1e-300])
def test_validation_is_scale_free(scale):
    """A valid mesh scaled by any factor that keeps its coordinates finite loads (the
    degenerate-face test once squared 1e154 to inf and rejected every face), and a
    degenerate face is still found at that scale."""
    m = Mesh(TET_V * scale, TET_F)
    assert m.n == 4
    V = np.vstack([TET_V, [2, 0, 0]]) * scale
    with pytest.raises(MeshError, match=r"degenerate \(zero-area\) faces: 4; face 4 is \[0, 1, 4\]"):
        Mesh(V, np.vstack([TET_F, [0, 1, 4]]), strict=True)


def test_degenerate_test_sees_the_face_not_the_coordinates():
    """A thin but valid face far from the origin, and one of zero area there."""
    far = np.array([1e6, 1e6, 1e6])
    V = np.vstack([TET_V * 1e-3 + far, far + [5e-4, 5e-4, 1e-9]])
    Mesh(V[:4], TET_F)                               # a 1 mm tetrahedron 1.7 km away
    V2 = np.vstack([V[:4], V[0] + 0.5 * (V[1] - V[0])])   # midpoint of edge (0, 1)
    with pytest.raises(MeshError, match="degenerate"):
        Mesh(V2, np.vstack([TET_F, [0, 4, 1]]), strict=True)


@pytest.mark.parametrize("scale", [1e100, 1e-100])
def test_operators_and_arap_are_scale_free(scale):
    """Cotangent weights are scale free, Voronoi areas scale with the square; libigl computes
    squared areas, which overflow near 1e77, so the operators (and ARAP's weights) are built
    in a frame scaled by a power of two. ARAP on the scaled mesh is the scaled ARAP."""
    base = ag.shapes.icosphere(2)
    m = Mesh(base.V * scale, base.F)
    assert np.abs(m.L - base.L).max() <= 1e-12 * np.abs(base.L).max()
    assert np.abs(m.M / scale**2 - base.M).max() <= 1e-12 * base.M.max()
    H = np.array([0, 5])
    C = base.V[H] + [[0, 0, 0], [0, 0, 0.3]]
    for energy in ("spokes_and_rims", "spokes"):
        a = ag.arap(base, H, C, iterations=5, energy=energy)
        b = ag.arap(m, H, C * scale, iterations=5, energy=energy)
        assert np.abs(b.U / scale - a.U).max() < 1e-12
        assert b.energies[-1] / scale**2 == pytest.approx(a.energies[-1], rel=1e-9)


def test_operators_that_overflow_are_an_error_not_nan():
    m = Mesh(ag.shapes.icosphere(1).V * 1e170, ag.shapes.icosphere(1).F, name="huge")
    with pytest.raises(MeshError, match=r"huge: the Voronoi areas overflow.*1e\+170.*rescale"):
        m.M


def _bowtie():
    """Two tetrahedra sharing vertex 0 and nothing else: every edge in two faces, but the
    faces at vertex 0 form two fans."""
    V = np.vstack([TET_V, -TET_V[1:]])
    F = np.vstack([TET_F, np.where(TET_F == 0, 0, TET_F + 3)])
    return V, F


def test_non_manifold_vertex_is_rejected_naming_it():
    V, F = _bowtie()
    with pytest.raises(MeshError) as e:
        Mesh(V, F, name="bowtie", strict=True)
    msg = str(e.value)
    assert "bowtie: non-manifold vertices" in msg and "vertex 0 has 2 fans" in msg
    assert "faces 0, 1, 2, 4, 5, 6" in msg
    # an open bowtie (two triangles touching at a corner) too, and a boundary vertex is fine
    with pytest.raises(MeshError, match="vertex 0 has 2 fans"):
        Mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]], [[0, 1, 2], [0, 3, 4]], strict=True)
    assert Mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], [[0, 1, 2], [1, 3, 2]]).n == 4


def test_fan_count_agrees_with_libigl():
    """libigl's is_vertex_manifold on the bowtie and on every shared mesh (all manifold)."""
    import igl

    V, F = _bowtie()
    assert igl.is_vertex_manifold(F.astype(np.int64)).tolist() == [False] + [True] * 6
    for name in ["decimated-knight.off", "decimated-max.obj", "bumpy.off", "camelhead.off",
                 "fertility.off", "cheburashka.off"]:
        m = load_mesh(SHARED / name)        # loads: no vertex with two fans
        assert igl.is_vertex_manifold(m.F).all(), name


EXTENSIONS = [".obj", ".off", ".ply", ".stl"]


@pytest.mark.parametrize("ext", EXTENSIONS)
@pytest.mark.parametrize("content, needle", [
    (b"", "the file is empty"),
    (b"\n \n", "the file is empty (only white space)"),
    (np.random.default_rng(3).bytes(3000), None),
    (bytes(range(256)) * 4, None),
])
def test_empty_and_binary_garbage_files(tmp_path, ext, content, needle):
    p = tmp_path / f"junk{ext}"
    p.write_bytes(content)
    with pytest.raises(MeshError) as e:
        load_mesh(p)
    msg = str(e.value)
    assert msg.startswith(f"{p}: "), msg
    if needle:
        assert needle in msg
    else:
        assert {".obj": "not a text OBJ file: binary data", ".off": "not a text OFF file: binary data",
                ".ply": "Not a ply file", ".stl": "not an STL file"}[ext] in msg, msg
    assert "charset" not in msg and "module" not in msg


def test_text_that_is_no_mesh(tmp_path):
    for ext in (".obj", ".off"):
        p = tmp_path / f"words{ext}"
        p.write_text("hello\nthis is not a mesh\n")
        with pytest.raises(MeshError, match=str(p)):
            load_mesh(p)


def test_binary_stl_is_recognised_by_its_size(tmp_path):
    tm = trimesh.creation.icosphere(subdivisions=1)
    p = tmp_path / "s.stl"
    tm.export(p)                                  # trimesh writes binary STL
    data = p.read_bytes()
    assert not data.startswith(b"solid") and len(data) == 84 + 50 * len(tm.faces)
    assert load_mesh(p).m == len(tm.faces)
    (tmp_path / "cut.stl").write_bytes(data[:-10])
    with pytest.raises(MeshError, match="not an STL file.*84 bytes \\+ 50 per face"):
        load_mesh(tmp_path / "cut.stl")
