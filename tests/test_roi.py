"""Regions of interest (paper §5; NOTES.md §5): bases supported on the ROI, fixed vertices out
of the GLE system, every method's ``roi=``, scenes' ``[roi]`` and unmoving groups, the memory
budget."""
import json
import subprocess
import sys

import igl
import numpy as np
import pytest
import scipy.sparse.linalg as spla

import arap_gle as ag
from arap_gle import ROI, Editor, ExactKernel, SpectralKernel, WaveletKernel, gle_solve
from arap_gle.errors import HandleError, MeshError, RoiError, SceneError
from arap_gle.memory import MemoryBudgetError, parse_size, set_budget
from arap_gle.mesh.mesh import Mesh
from arap_gle.mesh.roi import edge_graph
from arap_gle.methods.arap import arap_run
from arap_gle.scene import load_scene
from arap_gle.scene.runner import run_scene
from conftest import REPO
from meshdata import knight_frame, mesh

MESHES = ["decimated-knight.off", "bumpy.off", "camelhead.off"]


def _edit(name, seed=0):
    """A mesh, an ROI (distance 0.22 diagonals around a seed), 4 handles inside it with targets."""
    m = mesh(name)
    rng = np.random.default_rng(seed)
    c = int(rng.integers(m.n))
    roi = ROI.within(m, [c], 0.22 * m.bbox_diagonal)
    inner = ROI.within(m, [c], 0.08 * m.bbox_diagonal).vertices
    H = rng.choice(inner, 4, replace=False)
    C = m.V[H] + 0.03 * m.bbox_diagonal * rng.standard_normal((4, 3))
    return m, roi, H, C


def _with_fixed(m, roi, H, C):
    F = roi.fixed
    return np.concatenate([H, F]), np.vstack([C, m.V[F]])


# ---------------------------------------------------------------- the ROI object
def test_constructors_and_boundary():
    m = ag.shapes.icosphere(3)
    top = int(m.V[:, 2].argmax())
    r1 = ROI.grow(m, [top], 1)
    G = edge_graph(m)
    assert set(r1.vertices.tolist()) == {top} | set(G[top].indices.tolist())
    r3 = ROI.grow(m, [top], 3)
    assert np.all(np.isin(r1.vertices, r3.vertices)) and r3.n > r1.n
    # boundary: the fixed vertices with a neighbour in the ROI
    nb = np.unique(G[r3.vertices].indices)
    assert np.array_equal(r3.boundary, np.setdiff1d(nb, r3.vertices))
    assert np.array_equal(np.sort(np.concatenate([r3.vertices, r3.fixed])), np.arange(m.n))
    # within: Dijkstra along edges, compared with scipy on the whole graph
    from scipy.sparse.csgraph import dijkstra
    d = dijkstra(G, indices=top)
    rw = ROI.within(m, [top], 0.5)
    assert np.array_equal(rw.vertices, np.flatnonzero(d <= 0.5))
    assert np.array_equal(ROI.complement(m, rw.fixed).vertices, rw.vertices)
    # an ROI of every vertex is no ROI: the ordinary kernel, the ordinary result
    full = ROI(m, np.arange(m.n)[::-1])
    assert full.is_full and not isinstance(ExactKernel(m, roi=full), ag.kernels.roi.RoiKernel)
    H = np.array([top, int(m.V[:, 2].argmin())])
    C = m.V[H] + [[0, 0, 0.3], [0, 0, 0]]
    assert np.array_equal(ag.naive_laplacian(m, H, C, roi=full), ag.naive_laplacian(m, H, C))
    assert np.array_equal(Editor(m, roi=full).solve(H, C, iterations=3).U,
                          Editor(m).solve(H, C, iterations=3).U)


def test_roi_errors_name_the_element():
    m = ag.shapes.icosphere(2)
    with pytest.raises(RoiError, match="empty ROI"):
        ROI(m, [])
    with pytest.raises(RoiError, match="vertex id 162 .*out of range"):
        ROI(m, [0, 162])
    with pytest.raises(RoiError, match="vertex 5 is listed 2 times"):
        ROI(m, [5, 1, 5])
    with pytest.raises(RoiError, match="empty ROI"):
        ROI.complement(m, np.arange(m.n))
    roi = ROI.grow(m, [0], 1)
    outside = int(roi.fixed[3])
    for call in (lambda: ag.naive_laplacian(m, [0, outside], m.V[[0, outside]], roi=roi),
                 lambda: ag.arap(m, [0, outside], m.V[[0, outside]], roi=roi),
                 lambda: Editor(m, roi=roi).solve([0, outside], m.V[[0, outside]]),
                 lambda: gle_solve(ExactKernel(m, roi=roi), [0, outside], np.zeros((2, 3))),
                 lambda: ag.libigl_arap(m, [0, outside], m.V[[0, outside]], roi=roi)):
        with pytest.raises(HandleError, match=f"handle vertex {outside} .*outside the region of interest"):
            call()
    other = ag.shapes.icosphere(3)
    with pytest.raises(RoiError, match="another mesh"):
        ag.naive_laplacian(other, [0], other.V[[0]], roi=roi)
    # a kernel built for another ROI (or the whole mesh) is an error
    with pytest.raises(ValueError, match="kernel was built for the whole mesh"):
        Editor(m, ExactKernel(m), roi=roi)
    with pytest.raises(ValueError, match="kernel was built for an ROI of"):
        Editor(m, ExactKernel(m, roi=ROI.grow(m, [0], 2)), roi=roi)


def _two_spheres():
    a = ag.shapes.icosphere(2)
    V = np.vstack([a.V, a.V + [3.0, 0, 0]])
    F = np.vstack([a.F, a.F + a.n])
    return Mesh(V, F, name="two spheres"), a.n


def test_component_with_neither_fixed_vertex_nor_handle_is_named():
    m, k = _two_spheres()
    # the ROI: a cap of sphere 0 (touches fixed vertices) and all of sphere 1 (touches none)
    roi = ROI(m, np.concatenate([ROI.grow(m, [0], 2).vertices, np.arange(k, m.n)]))
    dom = roi.domain
    assert dom.floating.size == 1 and dom.null_space.shape == (roi.n, 1)
    H, C = np.array([0]), m.V[[0]] + [0, 0, 0.1]
    with pytest.raises(MeshError, match=f"ROI component .* touches no fixed vertex and has no "
                                        f"handle.*contains vertex {k} of the mesh"):
        dom.require_pinned(roi.to_local(H), "this test")
    # issue 18: every method leaves that component at rest, bit for bit
    for U in (ag.naive_laplacian(m, H, C, roi=roi),
              ag.arap(m, H, C, roi=roi).U,
              m.V + gle_solve(ExactKernel(m, roi=roi), H, C - m.V[H]),
              Editor(m, roi=roi).solve(H, C).U):
        assert np.array_equal(U[k:], m.V[k:]) and np.abs(U[H] - C).max() < 1e-12
    # with a handle on the floating sphere: its constants are the null space, as without an ROI
    H2 = np.array([0, k + 3])
    C2 = m.V[H2] + [[0, 0, 0.1], [0.2, 0, 0]]
    U = ag.gradient_editing(m, H2, C2, roi=roi)
    assert np.allclose(U[k:] - m.V[k:], [0.2, 0, 0])          # one handle: a rigid translation
    f = gle_solve(ExactKernel(m, roi=roi), H2, C2 - m.V[H2])
    assert np.abs(m.V + f - U).max() < 1e-12
    res = Editor(m, roi=roi, accelerate=None).solve(H2, C2, iterations=30, tol=0)
    ref = ag.arap(m, *_with_fixed(m, roi, H2, C2), iterations=30, tol=0, accelerate=None)
    assert np.abs(res.U - ref.U).max() < 1e-9 * m.bbox_diagonal


# ------------------------------------------------- outside the ROI: bit for bit
@pytest.mark.parametrize("name", MESHES)
def test_outside_the_roi_every_method_keeps_the_input_bit_for_bit(name):
    m, roi, H, C = _edit(name)
    F = roi.fixed
    outs = {
        "naive_laplacian": ag.naive_laplacian(m, H, C, roi=roi),
        "naive_laplacian soft": ag.naive_laplacian(m, H, C, gamma=1e-3, roi=roi),
        "gradient_editing": ag.gradient_editing(m, H, C, roi=roi),
        "arap": ag.arap(m, H, C, iterations=5, roi=roi).U,
        "libigl_arap": ag.libigl_arap(m, H, C, iterations=5, roi=roi).U,
        "editor": Editor(m, roi=roi).solve(H, C, iterations=5).U,
    }
    kernels = {
        "exact gradient": ExactKernel(m, "gradient", roi=roi),
        "exact bilaplacian": ExactKernel(m, "bilaplacian", roi=roi),
        "exact bilaplacian_mesh": ExactKernel(m, "bilaplacian_mesh", roi=roi),
        "spectral": SpectralKernel(m, 30, "bilaplacian", roi=roi, progress=False),
        "wavelets mesh": WaveletKernel(m, "mesh", penalty=("alpha", 2), roi=roi, progress=False),
        "wavelets pointcloud": WaveletKernel(m, "pointcloud", penalty=("alpha", 2), roi=roi,
                                             progress=False),
    }
    for kname, K in kernels.items():
        assert np.all(K.columns(H)[F] == 0), kname
        outs[f"gle {kname}"] = m.V + gle_solve(K, H, C - m.V[H], gamma=1e-3)
        outs[f"editor {kname}"] = Editor(m, K, gamma=1e-2, roi=roi).solve(H, C, iterations=3).U
    for what, U in outs.items():
        assert np.array_equal(U[F], m.V[F]), what
        assert np.all(np.isfinite(U)), what
        assert np.abs(U[roi.vertices] - m.V[roi.vertices]).max() > 0, what  # it did edit


# ----------------------------------------------------------- linear editing
@pytest.mark.parametrize("name", MESHES)
def test_linear_editing_with_roi_is_libigl_harmonic_with_fixed_vertices(name):
    m, roi, H, C = _edit(name)
    b, bc = _with_fixed(m, roi, H, C)
    tol = 1e-8 * m.bbox_diagonal
    for k, fn, kind in ((1, ag.gradient_editing, "gradient"), (2, ag.naive_laplacian, "bilaplacian")):
        ref = m.V + igl.harmonic(m.V, m.F, b, bc - m.V[b], k)
        assert np.abs(fn(m, H, C, roi=roi) - ref).max() <= tol, k
        # the same with all the fixed vertices as hard handles (today's path)
        assert np.abs(fn(m, b, bc) - ref).max() <= tol, k
    # GLE with the exact ROI gradient kernel: igl.harmonic, k = 1
    ref1 = m.V + igl.harmonic(m.V, m.F, b, bc - m.V[b], 1)
    G1 = m.V + gle_solve(ExactKernel(m, "gradient", roi=roi), H, C - m.V[H])
    assert np.abs(G1 - ref1).max() <= tol
    # ... and the mesh-consistent ROI bi-Laplacian kernel, (L M⁻¹ L)_RR⁻¹: k = 2
    ref2 = m.V + igl.harmonic(m.V, m.F, b, bc - m.V[b], 2)
    G2 = m.V + gle_solve(ExactKernel(m, "bilaplacian_mesh", roi=roi), H, C - m.V[H])
    assert np.abs(G2 - ref2).max() <= tol


@pytest.mark.parametrize("name", MESHES)
def test_roi_bilaplacian_kernel_is_the_dirichlet_bilaplacian_not_igl_harmonic(name):
    """K₁ M_RR K₁ (the issue's ROI bi-Laplacian kernel, the Dirichlet eigenbasis with μ = λ²)
    inverts A_RR M_RR⁻¹ A_RR; igl.harmonic(k = 2) with the fixed vertices minimises the whole
    mesh's (L M⁻¹ L)_RR = A_RR M_RR⁻¹ A_RR + A_RB M_BB⁻¹ A_BR. At γ = 0 GLE with K₁ M_RR K₁ is the
    hard-constrained minimiser of the first, and differs from the second."""
    import scipy.sparse as sp
    m, roi, H, C = _edit(name)
    dom = roi.domain
    h = roi.to_local(H)
    Q = (dom.A @ sp.diags(1.0 / dom.mass) @ dom.A).tocsc()
    free = np.setdiff1d(np.arange(roi.n), h)
    D = C - m.V[H]
    f = np.zeros((roi.n, 3))
    f[h] = D
    f[free] = spla.spsolve(Q[free][:, free], -(Q[free][:, h] @ D))
    G = gle_solve(ExactKernel(m, "bilaplacian", roi=roi), H, D)
    assert np.abs(G[roi.vertices] - f).max() <= 1e-9 * m.bbox_diagonal
    b, bc = _with_fixed(m, roi, H, C)
    ref = igl.harmonic(m.V, m.F, b, bc - m.V[b], 2)
    gap = np.abs(G - ref).max() / m.bbox_diagonal
    assert gap > 1e-4, gap  # measured 1.1e-2 (knight, ROI grown 4 rings around tutorial 405's handles)


# ------------------------------------------------------------ ROI eigenbases
@pytest.mark.parametrize("name", MESHES)
def test_dirichlet_eigenbasis(name):
    m, roi, H, C = _edit(name)
    dom = roi.domain
    lam, Phi = ag.eigenbasis(dom, 12, progress=False, cache=False)
    ref = np.sort(spla.eigsh(dom.A, 12, dom.M, sigma=0, which="LM")[0])
    assert np.abs(lam - ref).max() <= 1e-9 * ref.max()
    assert lam[0] > 1e-6 * lam[-1]           # Dirichlet: no zero eigenvalue
    assert np.abs(Phi.T @ (dom.mass[:, None] * Phi) - np.eye(12)).max() < 1e-10
    K = SpectralKernel(m, 12, "gradient", roi=roi, progress=False)
    assert K.null_space.shape == (m.n, 0) and np.array_equal(K.basis_eigenvalues, lam)
    assert np.all(K.local.basis[:, 0] != 0)


@pytest.mark.parametrize("penalty, kind", [("gradient", "gradient"), ("bilaplacian", "bilaplacian")])
def test_full_rank_dirichlet_eigenbasis_equals_the_exact_roi_kernel(penalty, kind):
    import scipy.linalg as sla
    m, roi, H, C = _edit("decimated-knight.off")
    dom = roi.domain
    lam, Phi = sla.eigh(dom.A.toarray(), dom.M.toarray())
    S = SpectralKernel(m, roi.n, penalty, eig=(lam, Phi), roi=roi)
    E = ExactKernel(m, kind, roi=roi)
    scale = np.abs(E.block(H)).max()
    assert np.abs(S.block(H) - E.block(H)).max() <= 1e-9 * scale
    assert np.abs(S.columns(H) - E.columns(H)).max() <= 1e-9 * scale
    D = C - m.V[H]
    assert np.abs(gle_solve(S, H, D) - gle_solve(E, H, D)).max() <= 1e-9 * m.bbox_diagonal
    # the disk cache is keyed by the ROI: another ROI gets other eigenpairs
    other = ROI.grow(m, roi.vertices[:1], 3)
    assert other.domain.content_hash != dom.content_hash


# ----------------------------------------------------------------- ARAP
def _iterates(run, k):
    out = []
    for _ in range(k):
        run.step(1)
        out.append(run.U.copy())
    return out


@pytest.mark.parametrize("energy", ["spokes_and_rims", "spokes"])
@pytest.mark.parametrize("name", ["decimated-knight.off", "camelhead.off"])
def test_editor_with_roi_is_classic_arap_with_fixed_handles_iterate_by_iterate(name, energy):
    if name == "decimated-knight.off":
        m, H, C = knight_frame(0.3)
        roi = ROI.grow(m, H, 5)
    else:
        m, roi, H, C = _edit(name)
    b, bc = _with_fixed(m, roi, H, C)
    plain = {"tol": 0, "accelerate": None}  # iterate by iterate: plain iterations
    a = _iterates(arap_run(m, b, bc, energy=energy, iterations=20, **plain), 20)
    r = _iterates(arap_run(m, H, C, energy=energy, iterations=20, roi=roi, **plain), 20)
    ed = Editor(m, roi=roi, energy=energy, accelerate=None)
    e = _iterates(ed.begin(H, C, iterations=20, tol=0), 20)
    tol = 1e-9 * m.bbox_diagonal
    for k in range(20):
        assert np.abs(a[k] - r[k]).max() <= tol, ("arap roi", k)
        assert np.abs(a[k] - e[k]).max() <= tol, ("editor roi", k)
    full = ag.arap(m, b, bc, energy=energy, iterations=20, **plain)
    ours = ed.solve(H, C, iterations=20, tol=0)
    ours_arap = ag.arap(m, H, C, energy=energy, iterations=20, roi=roi, **plain)
    scale = abs(full.energies[0])
    assert np.allclose(ours.energies, full.energies, rtol=1e-9, atol=1e-12 * scale)
    assert np.allclose(ours_arap.energies, full.energies, rtol=1e-9, atol=1e-12 * scale)
    assert ours.handle_residual < 1e-9 * m.bbox_diagonal
    assert ed.stats["handle_sets"] >= 1


@pytest.mark.parametrize("energy", ["spokes_and_rims", "spokes"])
def test_editor_with_roi_matches_libigl_with_fixed_handles_on_the_knight(energy):
    m, H, C = knight_frame(0.3)
    roi = ROI.grow(m, H, 5)
    ours = Editor(m, roi=roi, energy=energy, accelerate=None).solve(H, C, iterations=100, tol=0)
    ref = ag.libigl_arap(m, H, C, energy=energy, iterations=100, roi=roi)
    b, bc = _with_fixed(m, roi, H, C)
    ref2 = ag.libigl_arap(m, b, bc, energy=energy, iterations=100)
    assert np.array_equal(ref.U, ref2.U)
    d = np.abs(ours.U - ref.U).max() / m.bbox_diagonal
    assert d <= 1e-3, d  # measured 4.5e-5 (spokes), 1.5e-6 (spokes and rims)
    assert ours.energies[-1] == pytest.approx(ref.energies[-1], rel=5e-3)


def test_editor_roi_iterate_is_the_roi_and_handle_changes_reuse_the_factorisation():
    m = ag.shapes.icosphere(4)
    z = m.V[:, 2]
    roi = ROI.complement(m, np.flatnonzero(z < -0.9))
    top = np.flatnonzero(z > 0.95)
    ed = Editor(m, roi=roi)
    run = ed.begin(top, m.V[top] + [0, 0, 0.2], iterations=3)
    assert run.loop.x.shape == (roi.n, 3)       # the loop runs on the ROI's positions
    run.run()
    made = ed.stats["nxn_factorizations"]
    other = np.flatnonzero(z > 0.9)[::3]
    ed.solve(other, m.V[other] + [0.1, 0, 0], iterations=2)
    assert ed.stats["nxn_factorizations"] == made and ed.stats["handle_sets"] == 2


# --------------------------------------------------- scenes: fixed groups, [roi]
SCENE = """description = "roi test"
[mesh]
path = "{mesh}"

[[handle]]
name = "fixed"
select = {{ where = "{fixed}" }}

[[handle]]
name = "moved"
select = {{ where = "{moved}" }}
{motion}

[method]
{method}
{extra}
"""


def _scene(tmp_path, method, extra="", name="bumpy.off", fixed="z < -2.5", moved="z > 4.2",
           lift=1.0):
    from meshdata import SHARED
    p = tmp_path / "s.toml"
    motion = "" if lift is None else f"translate = [0.0, 0.0, {lift}]"
    p.write_text(SCENE.format(mesh=SHARED / name, fixed=fixed, moved=moved, motion=motion,
                              method=method, extra=extra))
    return p


@pytest.mark.parametrize("method", [
    'name = "arap-gle"\niterations = 15\ntol = 0.0',
    'name = "arap"\niterations = 15',
    'name = "naive-laplacian"',
    'name = "gradient"',
    'name = "gle"\nkernel = { type = "exact", penalty = "gradient" }',
    'name = "gle"\nkernel = { type = "exact", penalty = "bilaplacian_mesh" }',
    'name = "gle"\nkernel = { type = "exact", penalty = "bilaplacian" }',  # on the ROI: _mesh
    'name = "gle"',  # the method's default kernel, the exact bi-Laplacian: _mesh on the ROI too
])
def test_fixed_groups_as_boundary_equal_fixed_groups_as_hard_handles(tmp_path, method):
    p = _scene(tmp_path, method)
    s = load_scene(p)
    assert s.roi is not None and s.roi.n == s.mesh.n - s.groups[0].ids.size
    assert [g.name for g in s.solver_groups] == ["moved"]
    run = run_scene(s, progress=False)
    U = run.frames_U[-1]
    # today's path: every group a hard handle, no ROI
    params = dict(s.method)
    if params["name"] == "gle" and params.get("kernel", {}).get("penalty") == "bilaplacian_mesh":
        params["kernel"] = {**params["kernel"], "penalty": "bilaplacian"}
    ref = ag.methods.make_solver(s.mesh, params).solve(s.handles(), s.targets(1.0)).U
    assert np.abs(U - ref).max() <= 1e-9 * s.mesh.bbox_diagonal
    F = s.roi.fixed
    assert np.array_equal(U[F], s.mesh.V[F])
    rep = run.report
    assert rep["roi"]["vertices"] == s.roi.n and rep["roi"]["fixed"] == s.groups[0].ids.size
    assert rep["roi"]["boundary"] == s.roi.boundary.size and "unmoving" in rep["roi"]["source"]


def test_fixed_groups_can_stay_handles(tmp_path):
    """``[roi] fixed_groups = "handles"``: the unmoving groups stay GLE handles (the basis
    stays the whole mesh's), and a region given beside it still fixes what lies outside."""
    m = 'name = "gle"\nkernel = { type = "spectral", r = 20, penalty = "bilaplacian" }\ngamma = 1e-3'
    s = load_scene(_scene(tmp_path, m, '[roi]\nfixed_groups = "handles"\n'))
    assert s.roi is None and [g.name for g in s.solver_groups] == ["fixed", "moved"]
    with pytest.raises(SceneError, match="'fixed'.*lies outside the region of interest"):
        load_scene(_scene(tmp_path, m, '[roi]\nfixed_groups = "handles"\ngrow = 1\n'))
    s = load_scene(_scene(tmp_path, m, '[roi]\nfixed_groups = "handles"\nselect = { where = "z > -1e9" }\n'))
    assert [g.name for g in s.solver_groups] == ["fixed", "moved"]
    run = run_scene(s, progress=False)
    ref = ag.methods.make_solver(s.mesh, dict(s.method)).solve(s.handles(), s.targets(1.0)).U
    assert np.abs(run.frames_U[-1] - ref).max() <= 1e-12 * s.mesh.bbox_diagonal
    with pytest.raises(SceneError, match="fixed_groups must be one of"):
        load_scene(_scene(tmp_path, m, '[roi]\nfixed_groups = "boundry"\n'))


def test_roi_table(tmp_path):
    m = 'name = "arap-gle"\niterations = 3'
    s = load_scene(_scene(tmp_path, m, "[roi]\ngrow = 3\n"))
    moved = s.groups[1].ids
    assert np.array_equal(s.roi.vertices, np.setdiff1d(ROI.grow(s.mesh, moved, 3).vertices, s.groups[0].ids))
    s = load_scene(_scene(tmp_path, m, "[roi]\ndistance = 1.5\n"))
    assert np.array_equal(s.roi.vertices, ROI.within(s.mesh, moved, 1.5).vertices)
    s = load_scene(_scene(tmp_path, m, '[roi]\nselect = { where = "z > 0" }\n'))
    assert np.array_equal(s.roi.vertices, np.flatnonzero(s.mesh.V[:, 2] > 0))
    run = run_scene(s, progress=False, out=tmp_path / "out")
    rep = json.loads((tmp_path / "out" / "report.json").read_text())
    assert rep["roi"]["vertices"] == s.roi.n and "select where z > 0" in rep["roi"]["source"]
    U = run.frames_U[-1]
    assert np.array_equal(U[s.roi.fixed], s.mesh.V[s.roi.fixed])
    # no unmoving group and no [roi]: nothing changes
    p = _scene(tmp_path, m)
    p.write_text(p.read_text().replace('select = { where = "z < -2.5" }\n',
                                       'select = { where = "z < -2.5" }\ntranslate = [0.0, 0.0, 0.1]\n'))
    s = load_scene(p)
    assert s.roi is None and "roi" not in run_scene(s, progress=False).report


@pytest.mark.parametrize("extra, match", [
    ("[roi]\ngrow = 1\ndistance = 2.0\n", r"\[roi\]: give at most one of select, grow, distance, not grow and distance"),
    ("[roi]\nrings = 2\n", r"\[roi\]: unknown key 'rings'"),
    ("[roi]\ngrow = -1\n", r"\[roi\]: grow must be"),
    ("[roi]\ndistance = -1.0\n", r"\[roi\]: distance must be >= 0"),
    ('[roi]\nselect = { where = "z > 4.3" }\n', r"\[roi\]: select: .*'moved' \(#2\): vertex \d+ .*outside the region of interest"),
    ('[roi]\nselect = { where = "z < -2.5" }\n', r"\[roi\]: select: empty region of interest"),
    ('[roi]\nselect = { ids = [0, 0] }\n', r"\[roi\]: select.ids: vertex 0 is listed more than once"),
    ("[roi]\ngrow = 0.5\n", r"\[roi\]: grow must be an integer"),
])
def test_roi_table_errors_name_the_key(tmp_path, extra, match):
    with pytest.raises(ag.SceneError, match=match):
        load_scene(_scene(tmp_path, 'name = "arap"', extra))


def test_roi_table_needs_a_moving_group(tmp_path):
    p = _scene(tmp_path, 'name = "arap"', "[roi]\ngrow = 2\n", lift=None)  # no transform
    with pytest.raises(ag.SceneError, match=r"\[roi\]: no handle group moves"):
        load_scene(p)


# -------------------------------------------------------------- memory budget
def test_memory_refusals_name_the_size_and_what_to_do():
    m = ag.shapes.icosphere(4)
    H = np.flatnonzero(m.V[:, 2] < -0.5)
    old = set_budget("200K")
    try:
        with pytest.raises(MemoryBudgetError, match=r"the GLE system of \d+ handles .* needs .*MiB, "
                                                    r"more than the memory budget of 200\.0 KiB.*region "
                                                    r"of interest"):
            gle_solve(ExactKernel(m), H, np.zeros((H.size, 3)))
        with pytest.raises(MemoryBudgetError, match="columns of the exact kernel"):
            ExactKernel(m).columns(H)
        with pytest.raises(MemoryBudgetError, match="eigenvectors"):
            ag.eigenbasis(m, 50, cache=False, progress=False)
        with pytest.raises(MemoryBudgetError, match="dense diffusion wavelet tree"):
            WaveletKernel(m, construction="dense", progress=False)
    finally:
        set_budget(old)
    assert parse_size("8G") == 8 * 2**30 and parse_size("512M") == 512 * 2**20
    with pytest.raises(ValueError, match="memory size"):
        parse_size("lots")


def test_memory_error_exits_with_status_1_not_a_kill(tmp_path):
    """A fixed cap of 2,500 vertices as handles under a 64 MB budget: GLE with soft handles
    (whose dense system has no smaller path) refuses with a clear error on the command line
    (status 1, no traceback); with hard handles GLE and the editor take the path that fits
    (they eliminate the handles: before session 10 hard GLE refused too); the same cap as the
    ROI's boundary runs either way."""
    p = tmp_path / "cap.toml"
    base = ('[mesh]\ngenerate = "icosphere"\nsubdivisions = 5\n\n[[handle]]\nname = "cap"\n'
            'select = { where = "z < -0.5" }\n{cap}\n[[handle]]\nname = "top"\n'
            'select = { where = "z > 0.98" }\ntranslate = [0.0, 0.0, 0.2]\n\n{method}\n')
    gle = '[method]\nname = "gle"\nkernel = { type = "exact", penalty = "bilaplacian" }'
    editor = '[method]\nname = "arap-gle"\niterations = 2\ntol = 0.0'  # no tolerance: exit 0 after 2
    # a zero translation makes the cap a (moving) handle group rather than the ROI's boundary
    held = "translate = [0.0, 0.0, 0.0]"
    env = {**__import__("os").environ, "ARAP_GLE_MEMORY": "64M", "PYTHONPATH": str(REPO)}

    def run(cap, method, out):
        p.write_text(base.replace("{cap}", cap).replace("{method}", method))
        return subprocess.run([sys.executable, "-m", "arap_gle", "run", str(p), "--out",
                               str(tmp_path / out), "--quiet"], capture_output=True, text=True,
                              env=env, timeout=600)
    assert run(held, gle, "o0").returncode == 0             # hard: the handles eliminated
    r = run(held, gle + "\ngamma = 0.1", "o1")
    assert r.returncode == 1, r.stderr
    assert "arap-gle: error:" in r.stderr and "memory budget of 64.0 MiB" in r.stderr
    assert "region of interest" in r.stderr and "Traceback" not in r.stderr
    assert run(held, editor, "o2").returncode == 0          # elimination: fits
    assert run("", gle, "o3").returncode == 0               # the cap as the ROI's boundary
    assert run("", editor, "o4").returncode == 0


def test_forward_solves_store_only_the_paths():
    from arap_gle.mesh.poisson import poisson_solver
    from solvers.backends import factor_backend
    if factor_backend() is None:
        pytest.skip("needs CHOLMOD or qdldl")
    m = ag.shapes.icosphere(5)
    ps = poisson_solver(m)
    lc = ps.lower()
    H = np.flatnonzero(m.V[:, 2] < -0.6)
    Y = lc.forward_unit(H)
    assert Y.nnz <= lc.forward_unit_nnz(H)
    depth = lc.path_lengths()
    assert depth[lc.parent < 0].max() == 1 and depth.max() > 10


def test_many_hard_handles_take_the_elimination_path():
    """The exact gradient kernel at γ = 0 with many handles eliminates them (one A_ff
    factorisation) instead of building the l × l system: the same iterates."""
    m = ag.shapes.icosphere(4)
    z = m.V[:, 2]
    cap, top = np.flatnonzero(z < -0.8), np.flatnonzero(z > 0.95)
    H = np.concatenate([cap, top])
    C = m.V[H].copy()
    C[cap.size:] += [0, 0, 0.3]
    gle = Editor(m)
    gle.elimination_handles = 10**9
    a = gle.solve(H, C, iterations=8, tol=0)
    el = Editor(m)
    assert H.size >= el.elimination_handles // 4
    el.elimination_handles = 50
    b = el.solve(H, C, iterations=8, tol=0)
    assert el.stats["global_step"] == "elimination" and gle.stats["global_step"] == "lu"
    assert np.abs(a.U - b.U).max() <= 1e-9 * m.bbox_diagonal
    assert np.allclose(a.energies, b.energies, rtol=1e-9)
    # on an ROI too
    roi = ROI.complement(m, cap)
    c = Editor(m, roi=roi)
    c.elimination_handles = 20
    r = c.solve(top, C[cap.size:], iterations=8, tol=0)
    assert c.stats["global_step"] == "elimination"
    assert np.abs(r.U - a.U).max() <= 1e-9 * m.bbox_diagonal
