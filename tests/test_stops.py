"""Honest solver outcomes (issue 19): every solver says why it ended in ``EditResult.stop``,
the editor and classic ARAP never hand back a diverged shape, truncated kernels take the
step that minimises by default, and classic ARAP and the editor converge by default."""
import warnings

import numpy as np
import pytest

import arap_gle as ag
from arap_gle import Editor, ExactKernel, SpectralKernel
from arap_gle.methods.registry import make_solver
from arap_gle.result import CONVERGED_STOPS, FAILED_STOPS, STOPS
from meshdata import knight_frame, mesh, selection
from solvers.local_global import LocalGlobal, local_global

REACHED = set()  # the stops the tests below reached (checked by the last test)


def _seen(res):
    assert res.stop in STOPS, res.stop
    assert res.converged == (res.stop in CONVERGED_STOPS)
    assert res.failed == (res.stop in FAILED_STOPS)
    REACHED.add(res.stop)
    return res


def _knight_at_rest():
    """Tutorial 405's knight with its 73 selection handles (group >= 0) at rest."""
    m = mesh("decimated-knight.off")
    H = np.flatnonzero(selection("decimated-knight-selection.dmat") >= 0)
    return m, H, m.V[H].copy()


# ------------------------------------------------------------------ the knight's zero edit
@pytest.mark.parametrize("r", [20, 100])
def test_zero_edit_with_a_truncated_basis_moves_nothing(r):
    """Handles at rest through a truncated gradient eigenbasis: the default step
    (``"auto"`` → subspace) stays at the rest pose (on main the correction step diverged
    to 26 diagonals with r = 100, and printed a RuntimeWarning with r = 20)."""
    m, H, C = _knight_at_rest()
    K = SpectralKernel(m, r, "gradient", progress=False)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no warning of any kind escapes
        ed = Editor(m, K)
        res = _seen(ed.solve(H, C))
    assert ed.step == "subspace"
    assert np.abs(res.U - m.V).max() <= 1e-9 * m.bbox_diagonal
    assert res.stop == "energy" and res.converged and "relative energy change" in res.reason


def test_forced_divergence_returns_the_best_iterate():
    """The correction step with γ = 0 through r = 100 (plain iterations) diverges on the
    zero edit (measured: 26 diagonals after 4 iterations); every step made the energy
    worse, so the result is the start (here the rest pose) and the run failed."""
    m, H, C = _knight_at_rest()
    K = SpectralKernel(m, 100, "gradient", progress=False)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = _seen(Editor(m, K, step="correction", gamma=0.0, accelerate=None).solve(H, C))
    assert res.stop == "diverging" and res.failed and not res.converged
    assert np.array_equal(res.U, m.V)
    assert res.info["best_iteration"] == 0 and "best iterate (the start)" in res.reason
    assert res.iterations == len(res.energies) < 100
    assert max(res.moves) > 1.0  # the trace records the divergence
    # the same through the registry and a scene's method table
    sol = make_solver(m, {"name": "arap-gle", "kernel": {"type": "spectral", "r": 100,
                                                          "penalty": "gradient"},
                          "step": "correction", "accelerate": "none"})
    out = sol.solve(H, C)
    assert out.failed and np.array_equal(out.U, m.V)


def test_non_finite_iterates_return_the_best_iterate():
    """The loop stops on the first non-finite iterate and hands back the lowest-energy one."""
    calls = {"n": 0}

    def global_(x):
        calls["n"] += 1
        return x + 1.0 if calls["n"] < 4 else x * np.nan

    res = local_global(np.zeros(2), lambda x: x, global_, lambda x, aux: float(np.sum((x - 10) ** 2)),
                       iterations=10, tol=1e-12)
    assert res.stop == "non-finite" and not res.converged and res.iterations == 4
    # the energy decreased until the iterate broke: the best is the last finite one
    assert res.energies == [162.0, 128.0, 98.0]
    assert res.best_iteration == 3 and np.array_equal(res.x, [3.0, 3.0])
    # one that grows: the best iterate is the start
    calls["n"] = 0
    res = local_global(np.full(2, 10.0), lambda x: x, global_, lambda x, aux: float(np.sum((x - 10) ** 2)),
                       iterations=10, tol=1e-12)
    assert res.stop == "non-finite" and res.best_iteration == 0 and np.array_equal(res.x, [10.0, 10.0])
    REACHED.add(res.stop)


def test_editor_non_finite_step_returns_the_best_iterate(monkeypatch):
    m, H, C = knight_frame(0.3)
    ed = Editor(m, accelerate=None)
    real = ed.poisson.solve
    calls = {"n": 0}

    def solve(b, project=False):
        calls["n"] += 1
        out = real(b, project=project)
        return out * np.inf if calls["n"] == 6 else out
    monkeypatch.setattr(ed.poisson, "solve", solve)
    run = ed.begin(H, C, iterations=50, tol=0)
    res = _seen(run.run())
    assert res.stop == "non-finite" and res.failed and np.isfinite(res.U).all()
    best = res.info["best_iteration"]
    assert best == res.iterations - 1 == len(res.energies)  # ARAP's energy only decreased
    ref = Editor(m, accelerate=None).solve(H, C, iterations=best, tol=0)
    assert np.abs(res.U - ref.U).max() <= 1e-12 * m.bbox_diagonal


def test_classic_arap_non_finite_step_returns_the_best_iterate(monkeypatch):
    m, H, C = knight_frame(0.3)
    E = ag.arap_energy(m, "spokes_and_rims")  # the instance arap() uses (kept per mesh)
    real = E.rhs
    calls = {"n": 0}

    def rhs(R):
        calls["n"] += 1
        out = real(R)
        return out * np.nan if calls["n"] == 5 else out
    monkeypatch.setattr(E, "rhs", rhs)
    res = _seen(ag.arap(m, H, C, iterations=50, tol=0, accelerate=None))
    monkeypatch.undo()
    assert res.stop == "non-finite" and res.failed and res.iterations == 5
    assert res.info["best_iteration"] == 4 and np.isfinite(res.U).all()
    ref = ag.arap(m, H, C, iterations=4, tol=0, accelerate=None)
    assert np.array_equal(res.U, ref.U) and res.handle_residual == 0.0


def test_direct_methods_stop_direct_and_no_nan_result():
    m, H, C = knight_frame(0.3)
    for params in ({"name": "naive-laplacian"}, {"name": "gradient", "gamma": 1e-3},
                   {"name": "gle", "kernel": {"type": "spectral", "r": 40, "penalty": "bilaplacian"},
                    "gamma": 1e-3}):
        res = _seen(make_solver(m, params).solve(H, C))
        assert res.stop == "direct" and res.converged, params
    # every vertex a hard handle: the targets, nothing solved
    allv = np.arange(m.n)
    res = _seen(make_solver(m, {"name": "arap-gle"}).solve(allv, m.V + 0.1))
    assert res.stop == "direct" and np.array_equal(res.U, m.V + 0.1)
    from arap_gle.methods.builders import _direct
    bad = m.V.copy()
    bad[3] = np.nan
    out = _seen(_direct(m, bad, H, C, start=m.V))
    assert out.stop == "non-finite" and np.array_equal(out.U, m.V) and "vertex 3" in out.reason


def test_iteration_stops_of_classic_arap_and_libigl():
    m, H, C = knight_frame(0.3)
    assert _seen(ag.arap(m, H, C, iterations=3, tol=0)).stop == "no-tolerance"
    assert _seen(ag.arap(m, H, C, iterations=3, tol=1e-12)).stop == "iterations"
    none = _seen(ag.arap(m, H, C, iterations=0))
    assert none.stop == "none" and none.iterations == 0 and np.array_equal(none.U[H], C)
    assert _seen(ag.libigl_arap(m, H, C, iterations=3)).stop == "no-tolerance"
    assert _seen(ag.libigl_arap(m, H, C, iterations=200, tol=1e-4)).stop == "energy"
    assert _seen(Editor(m).solve(H, C, iterations=0)).stop == "none"
    # a run stepped by a budget and not finished has no stop yet
    run = make_solver(m, {"name": "arap", "iterations": 50}).begin(H, C)
    run.step(2)
    assert run.result().stop == "" and not run.done
    assert _seen(run.run()).stop in ("energy", "iterations")


def test_moves_stop_of_a_correction_step_that_minimises_nothing():
    m = ag.shapes.icosphere(2)
    H = np.array([m.V[:, 2].argmin(), m.V[:, 2].argmax()])
    C = m.V[H] + [[0, 0, 0], [0, 0, 0.3]]
    ed = Editor(m, ExactKernel(m, "bilaplacian"))
    assert ed.step == "correction" and not ed.minimizes
    res = _seen(ed.solve(H, C, iterations=300, tol=1e-6))
    assert res.stop == "moves" and res.moves[-1] <= 1e-6


@pytest.mark.parametrize("call", [
    lambda m, H, C: ag.arap(m, H, C, iterations=-1),
    lambda m, H, C: ag.libigl_arap(m, H, C, iterations=-1),
    lambda m, H, C: __import__("arap_gle.methods.arap", fromlist=["x"]).arap_run(m, H, C, iterations=-3),
    lambda m, H, C: Editor(m).solve(H, C, iterations=-1),
    lambda m, H, C: make_solver(m, {"name": "arap", "iterations": -1}),
    lambda m, H, C: local_global(np.zeros(1), lambda x: x, lambda x: x, lambda x, a: 0.0, iterations=-1),
], ids=["arap", "libigl_arap", "arap_run", "editor", "registry", "local_global"])
def test_negative_iteration_counts_are_a_value_error(call):
    m, H, C = knight_frame(0.3)
    with pytest.raises(ValueError, match="iterations.*>= 0"):
        call(m, H, C)


def test_loop_run_negative_count():
    loop = LocalGlobal(np.zeros(1), lambda x: x, lambda x: x, lambda x, a: 0.0)
    with pytest.raises(ValueError, match="iterations must be an integer >= 0, got -2"):
        loop.run(-2)


# ------------------------------------------------------------------ converged by default
def test_classic_arap_converges_by_default_below_plain_iterations():
    """The defaults (Anderson, tol 1e-8) reach the tolerance; 100 plain iterations (libigl's
    way) stop above that energy, measured 0.02 of the diagonal away on the knight."""
    m, H, C = knight_frame(0.3)
    res = _seen(ag.arap(m, H, C))
    assert res.stop == "energy" and res.iterations < 200
    assert res.info["accepted_accelerated_steps"] > 0
    plain = ag.arap(m, H, C, iterations=100, tol=0, accelerate=None)
    ref = ag.libigl_arap(m, H, C, iterations=100)
    assert res.energies[-1] < plain.energies[-1] and res.energies[-1] < ref.energies[-1]
    assert np.abs(plain.U - ref.U).max() <= 1e-3 * m.bbox_diagonal
    e = np.array(res.energies)
    assert np.all(np.diff(e) <= 1e-12 * e[0])


def test_editor_defaults_are_anderson_and_auto():
    m, H, C = knight_frame(0.3)
    ed = Editor(m)
    assert ed.accelerate == "anderson" and ed.step == "correction"
    res = _seen(ed.solve(H, C))
    assert res.stop == "energy"
    ref = ag.arap(m, H, C, tol=1e-10)
    assert np.abs(res.U - ref.U).max() <= 1e-3 * m.bbox_diagonal
    assert Editor(m, accelerate="none").accelerate is None


def test_step_auto_follows_the_kernel(monkeypatch):
    from arap_gle.methods.editor import resolve_step

    m = ag.shapes.icosphere(1)
    lam, Phi = ag.eigenbasis(m, m.n, progress=False, cache=False)
    full = ag.BasisKernel(Phi, lam, m)
    cases = {"spectral r < n": (SpectralKernel(m, 10, "gradient", progress=False), "subspace"),
             "basis of 10": (ag.BasisKernel(Phi[:, :10], lam[:10], m), "subspace"),
             "full basis": (full, "correction"),
             "exact": (ExactKernel(m, "bilaplacian"), "correction"),
             "wavelets": (ag.WaveletKernel(m, "mesh", progress=False), "subspace"),
             "default": (None, "correction")}
    for what, (K, step) in cases.items():
        assert resolve_step("auto", K) == step, what
        assert Editor(m, K).step == step, what
        assert resolve_step("correction", K) == "correction"
    with pytest.raises(ValueError, match="step"):
        Editor(m, step="sideways")
    # a wavelet kernel whose dense basis does not fit the memory budget hands over none:
    # "auto" is then its correction step (not an error)
    W = cases["wavelets"][0]
    monkeypatch.setattr("arap_gle.kernels.wavelets.budget_bytes", lambda: 8 * m.n * m.n - 1)
    assert not W.has_basis and resolve_step("auto", W) == "correction"


# ------------------------------------------------------------------ the kernel protocol
def test_roi_kernel_forwards_the_protocol_and_nothing_else():
    from arap_gle.mesh.roi import ROI
    from arap_gle.kernels.protocol import KernelProtocol, is_kernel

    m = ag.shapes.icosphere(2)
    roi = ROI.grow(m, [int(m.V[:, 2].argmax())], 3)
    K = SpectralKernel(m, 12, "gradient", roi=roi, progress=False)
    assert type(K).__name__ == "RoiKernel" and is_kernel(K) and isinstance(K, KernelProtocol)
    assert K.has_basis and K.truncated
    assert np.array_equal(K.basis_eigenvalues, K.local.lam)
    B = K.basis_functions(5)
    assert B.shape == (m.n, 5) and np.all(B[roi.fixed] == 0)
    assert np.array_equal(B[roi.vertices], K.local.basis_functions(5))
    for name in ("lam", "E", "r", "tree", "penalty"):
        with pytest.raises(AttributeError):
            getattr(K, name)
    X = ExactKernel(m, "gradient", roi=roi)
    assert not X.has_basis and not X.truncated and X.basis_eigenvalues is None
    with pytest.raises(ValueError, match="has no basis"):
        X.basis_functions()
    with pytest.raises(TypeError, match="kernel protocol"):
        Editor(m, object())


def _missing_handles(global_, H, off):
    """A global step that puts the handles ``off`` away from where the real one put them."""
    def step(aux):
        x = global_(aux).copy()
        x[H] += off
        return x
    return step


@pytest.mark.parametrize("how", ["editor-subspace", "editor-correction", "arap"])
def test_missed_hard_handles_are_a_failed_solve(how):
    """A hard-handle run whose handles end away from their targets (here a global step made
    to miss them by 1e-4 of the diagonal: what a broken basis or a least-squares solve of a
    singular system does) is ``handles-missed``: failed, not converged, its reason says by
    how much; the scene runner then writes nothing for it."""
    m, H, C = _knight_at_rest()
    C = C + np.array([0.0, 0.05, 0.0]) * m.bbox_diagonal
    if how == "arap":
        from arap_gle.methods.arap import arap_run
        run = arap_run(m, H, C, iterations=20)
    else:
        K = SpectralKernel(m, 30, "gradient", progress=False) if how == "editor-subspace" else None
        ed = Editor(m, K, step="subspace" if K is not None else "correction", fixed_groups="handles")
        run = ed.begin(H, C, iterations=20)
    ok = run.result()
    assert ok.handle_residual <= 1e-10 * m.bbox_diagonal and not ok.failed
    run.loop.global_ = _missing_handles(run.loop.global_, run.H, 1e-4 * m.bbox_diagonal)
    res = _seen(run.run())
    assert res.stop == "handles-missed" and res.failed and not res.converged
    assert "hard handles missed" in res.reason and "of the diagonal" in res.reason
    assert res.handle_residual > 1e-5 * m.bbox_diagonal


def test_direct_solves_that_miss_hard_handles_fail(monkeypatch):
    """A direct solve with hard handles whose system misses them (here GLE's solve made to
    return a field 1e-4 of the diagonal off at the handles; a linear method's result made
    off the same way) is ``handles-missed``; soft handles (γ > 0) are not judged."""
    import arap_gle.methods.builders as b
    m, H, C = _knight_at_rest()
    C = C + np.array([0.0, 0.05, 0.0]) * m.bbox_diagonal
    ok = _seen(make_solver(m, {"name": "gle"}).solve(H, C))
    assert ok.stop == "direct" and ok.converged
    off = 1e-4 * m.bbox_diagonal
    real = b.GLEProblem.solve
    monkeypatch.setattr(b.GLEProblem, "solve", lambda self, d: real(self, d) + off)
    res = _seen(make_solver(m, {"name": "gle"}).solve(H, C))
    assert res.stop == "handles-missed" and res.failed and "hard handles missed" in res.reason
    soft = _seen(make_solver(m, {"name": "gle", "gamma": 1e3}).solve(H, C))
    assert soft.stop == "direct"
    U = ag.naive_laplacian(m, H, C) + off
    assert b._direct(m, U, H, C, hard=True).stop == "handles-missed"
    assert b._direct(m, U, H, C).stop == "direct"


def test_rotation_editing_that_misses_hard_handles_fails(monkeypatch):
    """Rotation-aware editing snaps its handles onto the targets (round-off) only when its
    GLE correction met them: a correction 1e-4 of the diagonal off is ``handles-missed``,
    not a direct success with the handles moved by hand."""
    import arap_gle.methods.rotation_editing as re_
    m, H, C = _knight_at_rest()
    C = C + np.array([0.0, 0.05, 0.0]) * m.bbox_diagonal
    ok = _seen(ag.rotation_editing(m, H, C))
    assert ok.stop == "direct" and ok.handle_residual <= 1e-12 * m.bbox_diagonal
    real = re_.gle_field
    monkeypatch.setattr(re_, "gle_field", lambda *a, **k: real(*a, **k) + 1e-4 * m.bbox_diagonal)
    res = _seen(ag.rotation_editing(m, H, C))
    assert res.stop == "handles-missed" and res.failed and res.handle_residual > 1e-5 * m.bbox_diagonal


def test_soft_handles_are_not_judged_by_the_hard_tolerance():
    """γ > 0 (soft handles): handles away from their targets are the method's answer."""
    m, H, C = _knight_at_rest()
    C = C + np.array([0.0, 0.05, 0.0]) * m.bbox_diagonal
    res = _seen(Editor(m, gamma=1e3, fixed_groups="handles").solve(H, C, iterations=30))
    assert res.handle_residual > 1e-6 * m.bbox_diagonal and not res.failed


def test_every_stop_is_reached():
    """Runs last (file order): every value of STOPS was reached by a test above."""
    assert REACHED == set(STOPS), set(STOPS) - REACHED
