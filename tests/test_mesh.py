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
    (TET_V, np.array([[0, 1, 2, 3]]), "non-triangle faces"),
    (TET_V, np.vstack([TET_F[:3], [1, 2, 7]]), "face index out of range (mesh has 4 vertices) at face 3"),
    (np.vstack([TET_V, [2, 0, 0]]), np.vstack([TET_F, [0, 1, 4]]), "degenerate (zero-area) faces: 4"),
    (TET_V, np.vstack([TET_F, [0, 1, 1]]), "degenerate (zero-area) faces: 4"),
    (np.vstack([TET_V, [0, 0, -1]]), np.vstack([TET_F, [0, 1, 4]]), "edge (0, 1) is shared by faces 0, 1, 4"),
    (np.vstack([TET_V, [5, 5, 5]]), TET_F, "unreferenced vertices (in no face): 4"),
])
def test_validation_names_element(V, F, needle):
    with pytest.raises(MeshError) as e:
        Mesh(V, F)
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
    with pytest.raises(MeshError, match="component 1"):
        ag.naive_laplacian(m, [0], [[0, 0, 1.0]])
    with pytest.raises(MeshError, match="component 1"):
        ag.arap(m, [0], [[0, 0, 1.0]], iterations=1)
