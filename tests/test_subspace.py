"""The subspace global step (NOTES.md §4b) and the editor's stopping rules (issue 12)."""
import numpy as np
import pytest
import scipy.sparse as sp

import arap_gle as ag
from arap_gle import ROI, BasisKernel, Editor, ExactKernel, SpectralKernel
from arap_gle.methods.subspace import SubspaceBuilder, handle_groups, kernel_basis
from arap_gle.scene import load_scene
from conftest import REPO
from meshdata import mesh
from solvers.dense import tall_tmatmul
from solvers.subspace import Subspace, SubspaceProblem


def _edit(m, l, seed, scale=0.05):
    rng = np.random.default_rng(seed)
    H = rng.choice(m.n, l, replace=False)
    C = m.V[H] + scale * m.bbox_diagonal * rng.standard_normal((l, 3))
    return H, C


# ------------------------------------------------------------- the identities
@pytest.mark.parametrize("name", ["decimated-knight.off", "bumpy.off"])
@pytest.mark.parametrize("energy", ["spokes", "spokes_and_rims"])
def test_full_eigenbasis_is_classic_arap_iterate_by_iterate(name, energy):
    """With r = n the subspace is all of Rⁿ: the step is classic ARAP's global step."""
    m = mesh(name)
    H, C = _edit(m, 6, 1)
    K = SpectralKernel(m, m.n, "gradient", progress=False)
    a = Editor(m, energy=energy).begin(H, C, iterations=20, tol=0)
    b = Editor(m, K, energy=energy, step="subspace").begin(H, C, iterations=20, tol=0)
    tol = 1e-9 * m.bbox_diagonal
    for _ in range(20):
        a.step()
        b.step()
        assert np.abs(a.U - b.U).max() <= tol
    ra, rb = a.result(), b.result()
    assert np.allclose(ra.energies, rb.energies, rtol=1e-9, atol=1e-12)
    assert rb.info.get("global_step", "subspace") == "subspace"


def test_correction_with_exact_gradient_kernel_is_classic_arap():
    m = mesh("decimated-knight.off")
    H, C = _edit(m, 5, 2)
    ed = Editor(m, accelerate=None).solve(H, C, iterations=30, tol=0)
    ref = ag.arap(m, H, C, iterations=30, tol=0, accelerate=None)
    assert np.abs(ed.U - ref.U).max() <= 1e-9 * m.bbox_diagonal
    assert Editor(m).step == "correction" and Editor(m).minimizes


@pytest.mark.parametrize("name,l,r,seed,with_roi", [
    ("decimated-knight.off", 4, 10, 0, False),
    ("decimated-knight.off", 12, 60, 1, True),
    ("bumpy.off", 8, 200, 2, False),
    ("bumpy.off", 20, 40, 3, True),
    ("camelhead.off", 6, 100, 4, False),
])
def test_subspace_energy_never_increases_and_hard_handles_are_met(name, l, r, seed, with_roi):
    m = mesh(name)
    rng = np.random.default_rng(seed)
    roi = None
    if with_roi:
        c = int(rng.integers(m.n))
        roi = ROI.within(m, [c], 0.3 * m.bbox_diagonal)
        H = rng.choice(ROI.within(m, [c], 0.15 * m.bbox_diagonal).vertices, l, replace=False)
        C = m.V[H] + 0.04 * m.bbox_diagonal * rng.standard_normal((l, 3))
        r = min(r, roi.n)
    else:
        H, C = _edit(m, l, seed)
    K = SpectralKernel(m, r, "gradient", roi=roi, progress=False)
    res = Editor(m, K, roi=roi, step="subspace").solve(H, C, iterations=60, tol=0)
    e = np.array(res.energies)
    assert np.all(np.diff(e) <= 1e-11 * max(abs(e[0]), 1.0)), np.diff(e).max()
    assert res.handle_residual <= 1e-10 * m.bbox_diagonal
    assert np.all(np.isfinite(res.U))
    if roi is not None:
        assert np.array_equal(res.U[roi.fixed], m.V[roi.fixed])


def test_soft_subspace_decreases_its_objective():
    m = mesh("bumpy.off")
    H, C = _edit(m, 10, 5)
    K = SpectralKernel(m, 80, "gradient", progress=False)
    res = Editor(m, K, step="subspace", gamma=1e-3).solve(H, C, iterations=40, tol=0)
    obj = np.array(res.info["objective"])
    assert np.all(np.diff(obj) <= 1e-11 * abs(obj[0]))
    assert 0 < res.handle_residual < 0.1 * m.bbox_diagonal


def test_subspace_quality_against_classic_arap():
    """The knight edit of the regression scenes' kind: r = 100 within 1.25×, r = 300 within
    1.10× of classic ARAP's converged energy (the study's targets, on one scene)."""
    m = mesh("decimated-knight.off")
    H, C = _edit(m, 6, 1)
    full = Editor(m, accelerate="anderson").solve(H, C, iterations=3000, tol=1e-12)
    for r, bound in ((100, 1.25), (300, 1.10)):
        K = SpectralKernel(m, r, "gradient", progress=False)
        res = Editor(m, K, step="subspace", accelerate="anderson").solve(H, C, iterations=1000,
                                                                          tol=1e-10)
        assert res.energies[-1] <= bound * full.energies[-1], (r, res.energies[-1] / full.energies[-1])


def test_handle_functions_make_hard_constraints_satisfiable():
    """Without handle functions a small eigenbasis meets many handles only in least squares;
    with the exact gradient columns every hard constraint holds."""
    m = mesh("bumpy.off")
    H, C = _edit(m, 40, 6)
    K = SpectralKernel(m, 20, "gradient", progress=False)
    bare = Editor(m, K, step="subspace", lifted=0, handle_functions=()).solve(H, C, iterations=5)
    full = Editor(m, K, step="subspace").solve(H, C, iterations=5)
    assert bare.handle_residual > 1e-4 * m.bbox_diagonal
    assert full.handle_residual <= 1e-10 * m.bbox_diagonal


def test_float32_basis_is_within_1e6_of_the_float64_result():
    m = mesh("bumpy.off")
    H, C = _edit(m, 8, 7)
    K64 = SpectralKernel(m, 150, "gradient", progress=False)
    K32 = SpectralKernel(m, 150, "gradient", progress=False, dtype=np.float32)
    a = Editor(m, K64, step="subspace").solve(H, C, iterations=30, tol=0)
    b = Editor(m, K32, step="subspace").solve(H, C, iterations=30, tol=0)
    assert np.abs(a.U - b.U).max() <= 1e-6 * m.bbox_diagonal


def test_wavelet_and_basis_kernels_serve_the_subspace_step():
    m = mesh("decimated-knight.off")
    H, C = _edit(m, 5, 8)
    W = ag.WaveletKernel(m, "mesh", penalty=("alpha", 2), progress=False)
    E = kernel_basis(W, 50)
    assert E.shape == (m.n, 50)
    res = Editor(m, W, step="subspace", subspace_rank=50).solve(H, C, iterations=20, tol=0)
    assert np.all(np.diff(res.energies) <= 1e-11 * abs(res.energies[0]))
    assert res.handle_residual <= 1e-10 * m.bbox_diagonal
    lam, Phi = ag.eigenbasis(m, 40, progress=False)
    B = BasisKernel(Phi, np.where(lam > 0, lam, 0.0), m)
    res = Editor(m, B, step="subspace").solve(H, C, iterations=20, tol=0)
    assert res.handle_residual <= 1e-10 * m.bbox_diagonal


def test_subspace_needs_a_basis():
    m = mesh("decimated-knight.off")
    with pytest.raises(ValueError, match="step='subspace' needs a kernel with a basis"):
        Editor(m, ExactKernel(m), step="subspace")
    with pytest.raises(ValueError, match="step must be one of 'auto', 'correction', 'subspace'.*did you mean 'subspace'"):
        Editor(m, step="subspce")
    with pytest.raises(ValueError, match="unknown handle functions"):
        Editor(m, SpectralKernel(m, 10, progress=False), step="subspace", handle_functions=("bones",))


def test_penalties_play_no_role_in_the_subspace_step():
    m = mesh("decimated-knight.off")
    H, C = _edit(m, 5, 9)
    a = Editor(m, SpectralKernel(m, 60, "gradient", progress=False), step="subspace")
    b = Editor(m, SpectralKernel(m, 60, "bilaplacian", progress=False), step="subspace")
    ra, rb = a.solve(H, C, iterations=10, tol=0), b.solve(H, C, iterations=10, tol=0)
    assert np.abs(ra.U - rb.U).max() <= 1e-9 * m.bbox_diagonal


# ---------------------------------------------------------------- the building blocks
def test_subspace_drops_dependent_directions_and_reuses_its_parent():
    n = 50
    A = sp.diags([-np.ones(n - 1), 2 * np.ones(n), -np.ones(n - 1)], [-1, 0, 1]).tocsc()
    rng = np.random.default_rng(0)
    X = rng.standard_normal((n, 8))
    Y = np.hstack([X[:, :3] @ rng.standard_normal((3, 2)), rng.standard_normal((n, 2))])
    parent = Subspace([X], A, np.ones(n))
    S = Subspace([X, Y], A, np.ones(n), parent=parent)
    ref = Subspace([X, Y], A, np.ones(n))
    assert (S.k, S.rank) == (12, 10)
    assert np.allclose(S.G, ref.G) and np.allclose(S.W, ref.W)
    with pytest.raises(ValueError, match="first blocks"):
        Subspace([Y, X], A, np.ones(n), parent=parent)
    # the constrained minimiser against a dense KKT solve
    H = np.array([3, 17, 40])
    b = rng.standard_normal((n, 3))
    C = rng.standard_normal((3, 3))
    x0 = rng.standard_normal((n, 3))
    prob = SubspaceProblem(S, H, np.ones(3), 0.0, x0)
    x = prob.positions(b, C)
    assert np.abs(x[H] - C).max() < 1e-10
    Bt = np.hstack([X, Y]) @ S.T
    G = Bt.T @ A @ Bt
    kkt = np.block([[G, Bt[H].T], [Bt[H], np.zeros((3, 3))]])
    rhs = np.vstack([Bt.T @ (b - A @ x0), C - x0[H]])
    y = np.linalg.solve(kkt, rhs)[:S.rank]
    assert np.abs(x - (x0 + Bt @ y)).max() < 1e-9


def test_tall_tmatmul():
    rng = np.random.default_rng(1)
    for dtype in (np.float64, np.float32):
        E = rng.standard_normal((5000, 37)).astype(dtype)
        Y = rng.standard_normal((5000, 3))
        assert np.allclose(tall_tmatmul(E, Y), E.astype(np.float64).T @ Y, rtol=1e-10, atol=1e-9)


def test_handle_groups_are_connected_handles():
    m = ag.shapes.icosphere(2)
    top = int(m.V[:, 2].argmax())
    ring = np.flatnonzero(np.asarray(m.A[top].todense()).ravel())
    H = np.concatenate([ring, [int(m.V[:, 2].argmin())]])
    g = handle_groups(m.A, H)
    assert g.max() == 1 and len(set(g[:-1])) == 1 and g[-1] != g[0]


# ---------------------------------------------------------------- stopping rules
def test_truncated_correction_stops_on_moves_not_on_an_energy_increase():
    m = mesh("bumpy.off")
    H, C = _edit(m, 6, 10, scale=0.01)
    K = SpectralKernel(m, 100, "gradient", progress=False)
    ed = Editor(m, K, step="correction", accelerate=None)  # (the default is the subspace step)
    assert not ed.minimizes
    res = ed.solve(H, C, iterations=500, tol=1e-7)
    assert res.converged and res.reason.startswith("largest move"), res.reason
    assert len(res.moves) == res.iterations and res.moves[-1] <= 1e-7
    assert "energy increased" not in res.reason
    assert np.all(np.isfinite(res.U))


def test_diverging_correction_stops_with_its_reason():
    """The truncated correction step does not settle for larger moves (issue 12: it
    minimises no energy): the same edit as above, five times the displacement, stops
    because its moves keep growing, with no NaN in the output."""
    m = mesh("bumpy.off")
    H, C = _edit(m, 6, 10, scale=0.05)
    res = Editor(m, SpectralKernel(m, 100, "gradient", progress=False), step="correction",
                 accelerate=None).solve(H, C, iterations=500, tol=1e-7)
    assert not res.converged and res.stop == "diverging"
    assert res.reason.startswith("diverging: the largest move grew for 8 iterations"), res.reason
    assert np.all(np.diff(res.moves[-9:]) > 0)
    assert np.all(np.isfinite(res.U)) and np.all(np.isfinite(res.energies))
    # the subspace step on the same edit and basis converges on the energy
    sub = Editor(m, SpectralKernel(m, 100, "gradient", progress=False), step="subspace").solve(
        H, C, iterations=500, tol=1e-7)
    assert sub.converged and sub.reason.startswith("relative energy change"), sub.reason


def test_scene_step_and_report(tmp_path):
    """A scene's [method] takes step (and the subspace parameters); report.json shows them,
    and its last frame is the editor's result for the same targets."""
    from arap_gle.scene.runner import run_scene
    toml = (REPO / "scenes" / "knight.toml").read_text()
    assert '[method]\nname = "arap"\niterations = 500\n' in toml
    toml = toml.replace('[method]\nname = "arap"\niterations = 500\n',
                        '[method]\nname = "arap-gle"\nstep = "subspace"\nlifted = 10\n'
                        'iterations = 20\ntol = 0.0\n'
                        '[method.kernel]\ntype = "spectral"\nr = 30\npenalty = "gradient"\n')
    (tmp_path / "meshes").symlink_to(REPO / "scenes" / "meshes")
    path = tmp_path / "knight_subspace.toml"
    path.write_text(toml)
    run = run_scene(path, frames=1, out=tmp_path / "out", progress=False)
    sc = load_scene(path)
    params = run.report["method"]["parameters"]
    assert params["step"] == "subspace" and params["lifted"] == 10
    assert params["handle_functions"] == ["columns", "skinning"]
    report = __import__("json").loads((tmp_path / "out" / "report.json").read_text())
    assert report["method"]["parameters"]["step"] == "subspace"
    m = sc.mesh
    ref = Editor(m, SpectralKernel(m, 30, "gradient", progress=False), step="subspace",
                 lifted=10).solve(sc.solver_handles(), sc.solver_targets(1.0), iterations=20, tol=0)
    assert np.abs(run.frames_U[-1] - ref.U).max() <= 1e-9 * m.bbox_diagonal


def test_packed_handles_keep_their_columns():
    """The armadillo's hand: 2,019 packed handles whose exact-kernel columns are nearly
    dependent. Truncating them with the other functions (rank tolerance 1e-8) left the
    constraints satisfiable only in least squares (handles 1e-5 of the diagonal, energy
    1e3–1e10× ARAP's); protected, every handle is met."""
    sc = load_scene(REPO / "scenes" / "armadillo_arm.toml")
    m, roi = sc.mesh, sc.roi
    H, C = sc.solver_handles(), sc.solver_targets(1.0)
    assert H.size > 2000 and roi is not None
    K = SpectralKernel(m, 20, "gradient", roi=roi, progress=False)
    # region_size=None: every handle its column (with regions the hand is four functions:
    # tests/test_subspace_regions.py)
    ed = Editor(m, K, roi=roi, step="subspace", region_size=None)
    res = ed.solve(H, C, iterations=5, tol=0)
    assert res.handle_residual <= 1e-10 * m.bbox_diagonal
    assert ed._problem.problem.constraint_rank == H.size
    e = np.array(res.energies)
    assert np.all(np.diff(e) <= 1e-11 * abs(e[0]))


def test_eigenbasis_mass_gram_identity():
    """Φᵀ M K[:, H] = diag(1/λ) Φ_Hᵀ (0 for λ = 0), which the builder uses instead of the
    n × r × l product: the Gram matrices agree with the computed ones."""
    m = mesh("bumpy.off")
    H, _ = _edit(m, 7, 11)
    from arap_gle.mesh.poisson import poisson_solver
    K = SpectralKernel(m, 60, "gradient", progress=False)
    fast = SubspaceBuilder(m, K, poisson_solver(m), lifted=5)
    slow = SubspaceBuilder(m, K, poisson_solver(m), lifted=5)
    slow._inv_lam = None
    a, b = fast.step(H, np.ones(H.size), 0.0), slow.step(H, np.ones(H.size), 0.0)
    Wa, Wb = a.subspace.W, b.subspace.W
    assert np.abs(Wa - Wb).max() <= 1e-9 * np.abs(Wb).max()
    assert np.abs(a.subspace.G - b.subspace.G).max() <= 1e-9 * np.abs(b.subspace.G).max()


def test_subspace_matrices_are_estimated_before_they_are_made():
    from arap_gle.memory import MemoryBudgetError, set_budget
    m = mesh("bumpy.off")
    H, C = _edit(m, 40, 12)
    ed = Editor(m, SpectralKernel(m, 50, "gradient", progress=False), step="subspace")
    old = set_budget("1MB")
    try:
        with pytest.raises(MemoryBudgetError, match=r"subspace step's \d+ × \d+ matrices"):
            ed.solve(H, C, iterations=2)
    finally:
        set_budget(old)
    assert ed.solve(H, C, iterations=2).handle_residual <= 1e-10 * m.bbox_diagonal
