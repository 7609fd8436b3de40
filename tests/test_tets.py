"""Tetrahedral meshes (issue 24 step 1): TetMesh, its operators against libigl, its boundary
surface, validation naming the bad tet, and the readers (.mesh, TetGen .node/.ele)."""
import igl
import numpy as np
import pytest

import arap_gle as ag
from arap_gle.errors import MeshError
from arap_gle.mesh.tetmesh import TetMesh, signed_volumes, tet_ball, tet_grid

UNIT = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0], [1, 1, 1.0]])
TWO = np.array([[0, 1, 2, 3], [1, 2, 3, 4]])


@pytest.fixture(scope="module", params=["grid", "ball"])
def solid(request):
    if request.param == "grid":
        return tet_grid(4, jitter=0.2)
    return tet_ball(8, jitter=0.15)


def test_operators_are_libigls_bit_for_bit(solid):
    L = igl.cotmatrix(solid.V, solid.T)
    M = igl.massmatrix(solid.V, solid.T)  # the default for tets: barycentric
    assert (solid.L != L).nnz == 0 and (solid.M != M).nnz == 0
    assert np.array_equal(solid.L.toarray(), L.toarray())
    assert np.array_equal(solid.mass, M.diagonal())
    assert abs(solid.mass.sum() - igl.volume(solid.V, solid.T).sum()) < 1e-12 * solid.mass.sum()
    assert np.abs(solid.L @ np.ones(solid.n)).max() < 1e-12


def test_operators_scale_free():
    m = tet_grid(3, jitter=0.2)
    big = TetMesh(m.V * 2.0**200, m.T)
    assert np.array_equal(big.L.toarray(), m.L.toarray() * 2.0**200)
    assert np.array_equal(big.mass, m.mass * 2.0**600)


def test_boundary_surface_outward_and_closed(solid):
    Fb = solid.boundary_faces
    ref = igl.boundary_facets(solid.T)[0]
    assert sorted(map(tuple, np.sort(Fb, axis=1))) == sorted(map(tuple, np.sort(ref, axis=1)))
    # the enclosed volume (divergence theorem) is the tets' volume, positive: outward
    a, b, c = (solid.V[Fb[:, i]] for i in range(3))
    enclosed = np.einsum("ij,ij->", a, np.cross(b, c)) / 6.0
    assert abs(enclosed - solid.mass.sum()) < 1e-10
    surface = ag.Mesh(solid.V[np.unique(Fb)], np.searchsorted(np.unique(Fb), Fb))
    assert surface.n_components == 1 and surface.diagnosis.clean


def test_reversed_orientation_accepted_boundary_still_outward():
    m = tet_grid(2)
    r = TetMesh(m.V, m.T[:, [1, 0, 2, 3]])
    assert r.orientation == -1 and m.orientation == 1
    a, b, c = (r.V[r.boundary_faces[:, i]] for i in range(3))
    assert np.einsum("ij,ij->", a, np.cross(b, c)) / 6.0 > 0
    assert np.allclose(r.L.toarray(), m.L.toarray(), rtol=0, atol=1e-15)  # summed in another order


def test_generated_solids():
    g = tet_grid(3)
    assert (g.n, g.m) == (64, 162) and np.all(signed_volumes(g.V, g.T) > 0)
    assert abs(g.mass.sum() - 1.0) < 1e-14
    b = tet_ball(8)
    assert b.n_components == 1 and np.all(np.linalg.norm(b.V, axis=1) <= np.sqrt(3) + 1e-12)


@pytest.mark.parametrize("T, words", [
    ([[0, 1, 2, 3], [1, 2, 3, 5]], ["out of range", "tet 1", "[1, 2, 3, 5]"]),
    ([[0, 1, 2, 3], [1, 2, 3, 3]], ["zero-volume", "tet 1", "[1, 2, 3, 3]"]),
    ([[0, 1, 2, 3], [2, 1, 3, 4], [1, 2, 3, 4]], ["inverted tet 1", "[2, 1, 3, 4]"]),
    ([[0, 1, 2, 3]], ["unreferenced", "vertex 4"]),
    ([[0, 1, 2]], ["m x 4"]),
])
def test_bad_tets_named(T, words):
    with pytest.raises(MeshError) as e:
        TetMesh(UNIT, T, "solid")
    for w in words + ["solid"]:
        assert w in str(e.value)


def test_coplanar_tet_named():
    V = np.vstack([UNIT, [[0.5, 0.5, 0.0]]])
    with pytest.raises(MeshError, match=r"zero-volume .*tet 2; tet 2 is \[0, 1, 2, 5\]"):
        TetMesh(V, [[0, 1, 2, 3], [1, 2, 3, 4], [0, 1, 2, 5]])


def test_triangle_only_path_is_an_error():
    m = tet_grid(2)
    with pytest.raises(MeshError, match="tetrahedral mesh"):
        m.F


def test_load_medit_keeps_order(tmp_path):
    m = tet_ball(5, jitter=0.1)
    p = tmp_path / "ball.mesh"
    igl.writeMESH(str(p), m.V, m.T, m.boundary_faces)
    back = ag.load_mesh(p)
    assert isinstance(back, TetMesh) and back.name == "ball.mesh"
    assert np.array_equal(back.V, m.V) and np.array_equal(back.T, m.T)
    (tmp_path / "bad.mesh").write_text("garbage\n")
    with pytest.raises(MeshError, match="bad.mesh"):
        ag.load_mesh(tmp_path / "bad.mesh")


def _write_tetgen(d, V, T, base, stem="solid"):
    node = [f"{len(V)} 3 0 0"] + [f"{i + base} {float(x)!r} {float(y)!r} {float(z)!r}" for i, (x, y, z) in enumerate(V)]
    ele = [f"{len(T)} 4 0", "# corners"] + [f"{i + base} " + " ".join(str(int(v) + base) for v in t)
                                            for i, t in enumerate(T)]
    (d / f"{stem}.node").write_text("# TetGen\n" + "\n".join(node) + "\n")
    (d / f"{stem}.ele").write_text("\n".join(ele) + "\n")


@pytest.mark.parametrize("base", [0, 1])
def test_load_tetgen(tmp_path, base):
    m = tet_grid(2, jitter=0.2)
    _write_tetgen(tmp_path, m.V, m.T, base)
    for ext in (".node", ".ele"):
        back = ag.load_mesh(tmp_path / f"solid{ext}")
        assert isinstance(back, TetMesh)
        assert np.array_equal(back.V, m.V) and np.array_equal(back.T, m.T)


def test_tetgen_errors_name_line(tmp_path):
    _write_tetgen(tmp_path, UNIT, TWO, 1)
    ele = tmp_path / "solid.ele"
    ele.write_text("2 4 0\n1 1 2 3 4\n2 2 3 4 9\n")
    with pytest.raises(MeshError, match=r"solid.ele: line 3: node 9 is out of range .*1\.\.5"):
        ag.load_mesh(tmp_path / "solid.node")
    ele.write_text("3 4 0\n1 1 2 3 4\n2 2 3 4 5\n")
    with pytest.raises(MeshError, match=r"declares 3 tets, the file has 2"):
        ag.load_mesh(ele)
    (tmp_path / "solid.node").write_text("5 3 0 0\n1 0 0 0\n2 1 0 0\n4 0 1 0\n")
    with pytest.raises(MeshError, match=r"declares 5 points, the file has 3"):
        ag.load_mesh(ele)
    (tmp_path / "solid.node").write_text("3 3 0 0\n1 0 0 0\n2 1 0 0\n4 0 1 0\n")
    with pytest.raises(MeshError, match=r"line 4: point index 4, expected 3"):
        ag.load_mesh(ele)
    (tmp_path / "solid.node").write_text("2 3 0 0\n1 0 0 0\n2 1 x 0\n")
    with pytest.raises(MeshError, match=r"line 3: coordinates must be numbers"):
        ag.load_mesh(ele)
    (tmp_path / "lone.ele").write_text("1 4 0\n0 0 1 2 3\n")
    with pytest.raises(MeshError, match="lone.node"):
        ag.load_mesh(tmp_path / "lone.ele")
    # bad tets from a file name the file and the tet
    _write_tetgen(tmp_path, UNIT, [[0, 1, 2, 3], [1, 2, 3, 3]], 0, "flat")
    with pytest.raises(MeshError, match=r"flat.node: zero-volume .*tet 1"):
        ag.load_mesh(tmp_path / "flat.node")


def test_tet_file_refuses_the_intrinsic_laplacian(tmp_path):
    m = tet_grid(2)
    p = tmp_path / "cube.mesh"
    igl.writeMESH(str(p), m.V, m.T, m.boundary_faces)
    with pytest.raises(MeshError, match="cube.mesh: a tet mesh has the cotangent Laplacian only"):
        ag.load_mesh(p, laplacian="intrinsic")
    assert ag.load_mesh(p, laplacian="cotan").laplacian == "cotan"
