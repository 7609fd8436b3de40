"""The two Laplacians of a mesh (issue 18): ``laplacian="auto"`` is libigl's cotangent L and
Voronoi M bit for bit on clean meshes; ``"intrinsic"`` is ``robust_laplacian``'s intrinsic
Delaunay Laplacian, equal to the cotangent one where the mesh is intrinsic Delaunay already,
with non-negative weights everywhere, and an ARAP that stays close to the cotangent one."""
from __future__ import annotations

import igl
import numpy as np
import pytest
import robust_laplacian
import scipy.sparse as sp

import arap_gle as ag
from arap_gle import Mesh

from meshdata import knight_frame, mesh

CLEAN = ["decimated-knight.off", "bumpy.off", "decimated-max.obj"]


def _rel(X, Y):
    return abs(X - Y).max() / abs(Y).max()


@pytest.mark.parametrize("name", CLEAN)
def test_auto_is_libigl_cotan_bit_for_bit_on_clean_meshes(name):
    m = mesh(name)
    assert m.diagnosis.clean and m.laplacian == "cotan"
    e = int(np.frexp(np.abs(m.V).max())[1])
    # the operators are libigl's, computed in the frame scaled by 2^-e (exact): bit for bit
    # libigl's on the scaled coordinates, and the cotangents are libigl's on the mesh itself
    Vs = np.ldexp(m.V, -e)
    assert (m.L != igl.cotmatrix(Vs, m.F)).nnz == 0
    Mv = igl.massmatrix(Vs, m.F, igl.MASSMATRIX_TYPE_VORONOI)
    assert np.array_equal(m.M.diagonal(), np.ldexp(Mv.diagonal(), 2 * e))
    ref = igl.cotmatrix(m.V, m.F)
    assert _rel(m.L, ref) <= 1e-14


def test_auto_on_the_icosphere_and_cotan_asked_are_the_same_operators():
    s = ag.shapes.icosphere(3)
    c = Mesh(s.V, s.F, laplacian="cotan")
    assert (s.L != c.L).nnz == 0 and np.array_equal(s.mass, c.mass) and s.content_hash == c.content_hash
    i = Mesh(s.V, s.F, laplacian="intrinsic")
    assert i.content_hash != s.content_hash  # its eigenbases are other ones


@pytest.mark.parametrize("make", [lambda: ag.shapes.icosphere(3), lambda: ag.shapes.bar((2, 1, 1), (8, 4, 4))],
                         ids=["icosphere", "grid"])
def test_intrinsic_equals_cotan_on_an_intrinsic_delaunay_mesh(make):
    """No edge to flip: the same L to 1e-12; the mass is the lumped (barycentric) one."""
    s = make()
    i = Mesh(s.V, s.F, laplacian="intrinsic")
    assert i.laplacian == "intrinsic"
    assert _rel(i.L, s.L) <= 1e-12
    Mb = igl.massmatrix(s.V, s.F, igl.MASSMATRIX_TYPE_BARYCENTRIC)
    assert _rel(i.M, Mb) <= 1e-12


@pytest.mark.parametrize("name", ["decimated-knight.off", "fins"])
def test_intrinsic_operators_are_robust_laplacians(name):
    if name == "fins":
        from test_mesh_defects import _fins
        V, F = _fins(2)
        m = Mesh(V, F)
    else:
        m = Mesh(mesh(name).V, mesh(name).F, laplacian="intrinsic")
    assert m.laplacian == "intrinsic"
    Lr, Mr = robust_laplacian.mesh_laplacian(np.asarray(m.V), np.asarray(m.F), mollify_factor=1e-5)
    assert _rel(m.L, -Lr) <= 1e-14 and _rel(m.M, Mr) <= 1e-14
    off = m.L - sp.diags(m.L.diagonal())
    assert off.min() >= 0  # non-negative weights
    assert np.all(m.mass > 0)


def test_knight_has_negative_cotan_weights_and_the_intrinsic_none():
    m = mesh("decimated-knight.off")
    f = m.diagnosis.finding("negative-cotan-weight")
    assert f is not None and f.count == int(((m.L - sp.diags(m.L.diagonal())) < -1e-12).sum()) // 2
    mi = Mesh(m.V, m.F, laplacian="intrinsic")
    assert (mi.L - sp.diags(mi.L.diagonal())).min() >= 0


def test_intrinsic_spokes_arap_energy_is_that_of_the_laplacian_edges():
    """Rest pose and rigid motions have zero energy, a stretch a positive one, with the
    intrinsic edges (rest vectors = differences of their end points)."""
    m = Mesh(mesh("decimated-knight.off").V, mesh("decimated-knight.off").F, laplacian="intrinsic")
    E = ag.arap_energy(m, "spokes")
    R = ag.scene.rotation_matrix([1, 2, 3], 40)
    assert abs(E(m.V)) < 1e-12 and abs(E(m.V @ R.T + 1.0)) < 1e-10
    assert E(m.V * [1.5, 1, 1]) > 0


def test_classic_arap_intrinsic_against_cotan():
    """On a mesh that is intrinsic Delaunay already (bumpy) the two ARAPs agree to 1e-12
    of the diagonal; on the knight (137 negative cotangent weights, where the cotangent
    spokes energy goes negative: -0.58 at the first iterate) they differ by at most 0.16 of
    the diagonal (mean 0.06; measured 0.144 and 0.050), and only the intrinsic energy
    stays non-negative."""
    m = mesh("bumpy.off")
    mi = Mesh(m.V, m.F, laplacian="intrinsic")
    H = np.array([int(m.V[:, 2].argmin()), int(m.V[:, 2].argmax())])
    C = m.V[H] + [[0, 0, 0], [0.1 * m.bbox_diagonal, 0, 0]]
    a = ag.arap(m, H, C, energy="spokes", iterations=100)
    b = ag.arap(mi, H, C, energy="spokes", iterations=100)
    assert np.abs(a.U - b.U).max() <= 1e-12 * m.bbox_diagonal
    m = mesh("decimated-knight.off")
    mi = Mesh(m.V, m.F, laplacian="intrinsic")
    H = np.array([int(m.V[:, 2].argmin()), int(m.V[:, 2].argmax())])
    C = m.V[H] + [[0, 0, 0], [0.1 * m.bbox_diagonal, 0, 0]]
    a = ag.arap(m, H, C, energy="spokes", iterations=100)
    b = ag.arap(mi, H, C, energy="spokes", iterations=100)
    d = np.linalg.norm(a.U - b.U, axis=1) / m.bbox_diagonal
    assert d.max() <= 0.16 and d.mean() <= 0.06
    assert min(a.energies) < 0 <= min(b.energies)
    assert np.all(np.diff(b.energies) <= 1e-12)


def test_editor_on_the_intrinsic_laplacian_is_classic_arap():
    """The editor with the exact gradient kernel at γ = 0 is classic ARAP, with either
    Laplacian (the libigl tutorial frame of the knight)."""
    m0, H, C = knight_frame(0.3)
    m = Mesh(m0.V, m0.F, laplacian="intrinsic")
    res = ag.Editor(m, energy="spokes").solve(H, C, iterations=20, tol=0)
    ref = ag.arap(m, H, C, energy="spokes", iterations=20)
    assert np.abs(res.U - ref.U).max() <= 1e-9 * m.bbox_diagonal


def _folded_faces(m, U, E):
    """Faces whose deformed normal points against their rest normal turned by the sum of
    their vertices' rotations (the local step of ``E`` at ``U``)."""
    R, _ = E.local(U)
    F = m.F
    n0 = np.cross(m.V[F[:, 1]] - m.V[F[:, 0]], m.V[F[:, 2]] - m.V[F[:, 0]])
    n1 = np.cross(U[F[:, 1]] - U[F[:, 0]], U[F[:, 2]] - U[F[:, 0]])
    turned = np.einsum("fab,fb->fa", R[F].sum(axis=1), n0)
    return int(np.sum(np.einsum("fa,fa->f", turned, n1) < 0))


def test_jittered_bar_folds_with_cotan_not_with_intrinsic():
    """Issue 18, step 6 (scenes/bar_jittered.toml): on the badly triangulated bar twisted by
    180 degrees the cotangent spokes energy goes negative and 19 faces fold (measured); with
    the intrinsic Laplacian none folds and the energy stays positive and falls."""
    from conftest import SCENES
    from arap_gle import load_scene

    s = load_scene(SCENES / "bar_jittered.toml")
    m = s.mesh
    assert m.laplacian == "cotan" and m.diagnosis.finding("negative-cotan-weight").count == 712
    H, C = s.handles(), s.targets(1.0)  # both groups as handles (the runner fixes the still one)
    mi = Mesh(m.V, m.F, laplacian="intrinsic")
    Ei = ag.arap_energy(mi, "spokes")
    cot = ag.arap(m, H, C, energy="spokes", iterations=s.method["iterations"])
    ins = ag.arap(mi, H, C, energy="spokes", iterations=s.method["iterations"])
    assert _folded_faces(m, cot.U, Ei) >= 10 and min(cot.energies) < 0
    assert _folded_faces(mi, ins.U, Ei) == 0 and min(ins.energies) > 0
    assert np.all(np.diff(ins.energies) <= 1e-12 * ins.energies[0])
    # the cotangent result is a much worse deformation by the intrinsic energy's measure
    assert Ei(cot.U) > 5 * Ei(ins.U)


def test_bench_mesh_rows():
    """``arap-gle bench mesh`` on a small icosphere: one row per path, each with the Laplacian
    it built (no timing is checked)."""
    from arap_gle.bench.mesh import PATHS, bench_mesh

    res = bench_mesh(sizes=(2,), repeats=1)
    assert [r["path"] for r in res.rows] == list(PATHS)
    assert [r["laplacian"] for r in res.rows] == ["cotan", "cotan", "cotan", "intrinsic"]
    assert all(r["n"] == 162 and r["seconds"] > 0 for r in res.rows)
    assert "Mesh + L + M" in res.markdown()


def test_roi_on_the_intrinsic_laplacian_is_arap_with_the_fixed_vertices():
    """The ROI's boundary ring holds the vertices that intrinsic flips couple to it (edges of
    L that are no face's): ARAP, linear editing and the editor on the ROI equal the whole
    mesh's with the fixed vertices as hard constraints."""
    from arap_gle import ROI

    m0 = mesh("decimated-knight.off")
    m = Mesh(m0.V, m0.F, laplacian="intrinsic")
    top = int(m.V[:, 1].argmax())
    roi = ROI.grow(m, [top], 4)
    H = np.array([top])
    C = m.V[H] + [0, 0.05 * m.bbox_diagonal, 0]
    Hf, Cf = np.concatenate([H, roi.fixed]), np.vstack([C, m.V[roi.fixed]])
    a = ag.arap(m, H, C, energy="spokes", iterations=20, roi=roi)
    b = ag.arap(m, Hf, Cf, energy="spokes", iterations=20)
    assert np.abs(a.U - b.U).max() <= 1e-10 * m.bbox_diagonal
    e = ag.Editor(m, energy="spokes", roi=roi).solve(H, C, iterations=20, tol=0)
    assert np.abs(e.U - b.U).max() <= 1e-9 * m.bbox_diagonal
    assert np.abs(ag.naive_laplacian(m, H, C, roi=roi) - ag.naive_laplacian(m, Hf, Cf)).max() \
        <= 1e-10 * m.bbox_diagonal
    # the intrinsic L has edges that are no face's, and the ROI sees them
    Lc = sp.coo_matrix(m.L)
    E = {(min(i, j), max(i, j)) for i, j in zip(Lc.row, Lc.col) if i != j}
    Fe = {tuple(sorted(e)) for f in m.F for e in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0]))}
    assert E - Fe
