"""The editor: ARAP whose global step is GLE (NOTES.md §4)."""
import numpy as np
import pytest

import arap_gle as ag
import solvers.cholesky as chol
from arap_gle import Editor, ExactKernel, SpectralKernel
from meshdata import knight_frame, max_planck, mesh
from solvers.backends import factor_backend

SCENES = __import__("pathlib").Path(__file__).resolve().parents[1] / "scenes"


def _iterates(fn, k):
    """Positions after each of k iterations (warm-starting one iteration at a time is the
    same map, since an iteration depends only on the positions)."""
    out, U = [], None
    for _ in range(k):
        U = fn(U)
        out.append(U)
    return out


@pytest.mark.parametrize("energy", ["spokes_and_rims", "spokes"])
@pytest.mark.parametrize("scene", ["knight", "max_planck"])
def test_exact_gradient_kernel_is_classic_arap_iterate_by_iterate(scene, energy):
    m, H, bc = knight_frame(0.3) if scene == "knight" else max_planck()
    ed = Editor(m, energy=energy, accelerate=None)
    a = _iterates(lambda U: ag.arap(m, H, bc, energy=energy, iterations=1, init=U, accelerate=None).U, 20)
    b = _iterates(lambda U: ed.solve(H, bc, iterations=1, tol=0, init=U).U, 20)
    for k, (ua, ub) in enumerate(zip(a, b)):
        assert np.abs(ua - ub).max() <= 1e-9 * m.bbox_diagonal, k
    full_a = ag.arap(m, H, bc, energy=energy, iterations=20, tol=0, accelerate=None)
    full_b = ed.solve(H, bc, iterations=20, tol=0)
    assert np.abs(full_a.U - full_b.U).max() <= 1e-9 * m.bbox_diagonal
    assert np.allclose(full_a.energies, full_b.energies, rtol=1e-9, atol=1e-12 * abs(full_a.energies[0]))
    assert len(full_b.residuals) == 20 and max(full_b.residuals) < 1e-9 * m.bbox_diagonal


def test_changing_handles_needs_no_new_factorisation():
    m, H, bc = knight_frame(0.3)
    ed = Editor(m)
    ed.solve(H, bc, iterations=5)
    n_before = ed.stats["nxn_factorizations"]
    cols_before = ed.kernel.columns_computed
    blocks_before = ed.kernel.blocks_from_factor
    rng = np.random.default_rng(0)
    extra = rng.choice(np.setdiff1d(np.arange(m.n), H), 5, replace=False)
    H2 = np.concatenate([H[::2], extra])                      # remove half, add five
    C2 = np.vstack([bc[::2], m.V[extra] + 0.02])
    with chol.count_factorizations() as made:
        r2 = ed.solve(H2, C2, iterations=10, tol=0)
    assert made.count == 0                                    # no n×n factorisation
    assert ed.stats["nxn_factorizations"] == n_before
    assert ed.stats["handle_sets"] == 2
    # the environment decides which path is taken, and the test expects that one
    if factor_backend() is not None:  # CHOLMOD or qdldl
        # K[H2, H2] from sparse forward solves, and 10 iterations < l/3: no column at all
        assert ed.kernel.blocks_from_factor == blocks_before + 1
        assert ed.kernel.columns_computed == cols_before
    else:  # neither CHOLMOD nor qdldl: the block comes from columns, only the new vertices' are computed
        assert ed.kernel.blocks_from_factor == blocks_before == 0
        assert ed.kernel.columns_computed - cols_before == 5
    fresh = Editor(ag.Mesh(m.V, m.F)).solve(H2, C2, iterations=10, tol=0)
    assert np.abs(r2.U - fresh.U).max() <= 1e-9 * m.bbox_diagonal
    # regrouping (same vertices, other order) computes no columns at all
    cols_before = ed.kernel.columns_computed
    perm = rng.permutation(H2.size)
    r3 = ed.solve(H2[perm], C2[perm], iterations=10, tol=0)
    assert ed.kernel.columns_computed == cols_before
    assert np.abs(r3.U - r2.U).max() <= 1e-9 * m.bbox_diagonal


@pytest.mark.skipif(factor_backend() is None, reason="sparse forward solves need CHOLMOD's or qdldl's factor")
def test_block_from_sparse_forward_solves_equals_the_columns():
    m, H, _ = knight_frame(0.3)
    K = ExactKernel(m, "gradient")
    B = K.block(H)
    assert K.blocks_from_factor == 1 and K.columns_computed == 0
    C = K.columns(H)  # l back-substitutions
    assert np.abs(B - C[H]).max() <= 1e-12 * np.abs(C).max()
    assert np.array_equal(B, B.T)
    two = ag.Mesh(np.vstack([m.V, m.V + [5.0, 0, 0]]), np.vstack([m.F, m.F + m.n]))
    K2 = ExactKernel(two, "gradient")  # two components: two grounded vertices, N is n×2
    H2 = np.concatenate([H, H + m.n])
    B2 = K2.block(H2)
    assert K2.blocks_from_factor == 1
    assert np.abs(B2 - K2.columns(H2)[H2]).max() <= 1e-12 * np.abs(B2).max()


def test_columns_kept_mid_run_give_the_same_iterates():
    # l = 7 handles: K[:, H] (7 solves) pays off after ceil(7/3) = 3 two-solve steps; the
    # fused one-solve step takes over from the 4th
    m, H, bc = knight_frame(0.3)
    H, bc = H[::12], bc[::12]
    assert H.size == 7
    ed = Editor(m, accelerate=None)
    a = _iterates(lambda U: ag.arap(m, H, bc, iterations=1, init=U, accelerate=None).U, 6)
    b = []
    for k in range(6):
        b.append(ed.solve(H, bc, iterations=1, tol=0, init=b[-1] if b else None).U)
        # without an exported factor (CHOLMOD, qdldl) the block itself computes the columns:
        # kept from the start
        first = 3 if factor_backend() is not None else 0
        assert ed.kernel.blocks_from_factor == (1 if factor_backend() is not None else 0)
        assert ed.global_step.columns_kept == (k >= first), k
    for k, (ua, ub) in enumerate(zip(a, b)):
        assert np.abs(ua - ub).max() <= 1e-9 * m.bbox_diagonal, k


def _anderson_and_plain(name, t):
    """Anderson-accelerated and plain editor runs from rest in one step to ``t``: the 90°
    bend (t = 1), and half the twist (t = 0.5, 90°; the full 180° twist in one step is
    ill-posed, it can turn either way and round-off decides)."""
    sc = ag.load_scene(SCENES / f"{name}.toml")
    m, H, C = sc.mesh, sc.handles(), sc.targets(t)
    acc = Editor(m, accelerate="anderson").solve(H, C, iterations=3000, tol=1e-12)
    plain = Editor(m, accelerate=None).solve(H, C, iterations=3000, tol=1e-12)
    assert acc.converged
    e = np.array(acc.energies)
    assert np.all(np.diff(e) <= 1e-12 * e[0])
    assert acc.info["accepted_accelerated_steps"] > 0
    assert acc.iterations < plain.iterations
    assert acc.energies[-1] <= plain.energies[-1] * (1 + 1e-9)
    return acc, plain


def test_anderson_on_the_bend_reaches_the_energy_plain_iterations_converge_to():
    acc, plain = _anderson_and_plain("bar_bend", 1.0)
    # measured: plain converges after 1023 iterations, Anderson after 119
    assert plain.converged and 900 < plain.iterations < 1200
    assert acc.iterations < 200
    assert acc.energies[-1] == pytest.approx(plain.energies[-1], rel=1e-6)


def test_anderson_on_half_the_twist_is_below_where_plain_iterations_stop():
    acc, plain = _anderson_and_plain("bar_twist", 0.5)
    # measured: plain needs far more than 3000 iterations (2e-5 above Anderson's energy after
    # 6000; 1.8e-4 after 3000), Anderson converges after 343; plain still approaches its value
    assert not plain.converged and plain.iterations == 3000 and plain.stop == "iterations"
    assert acc.iterations < 500
    gap = np.array(plain.energies) - acc.energies[-1]
    assert gap[-1] > 0
    assert gap[-1] < 1e-3 * acc.energies[-1] and gap[-1] < 0.5 * gap[len(gap) // 4]


@pytest.mark.parametrize("name, t", [("bar_bend", 1.0), ("knight", 0.3)])
def test_classic_arap_with_anderson_is_monotone_and_at_most_plain(name, t):
    """``arap(accelerate="anderson")``: at the same iteration count its energy is at most the
    plain iterations' (measured after 60: 0.8671 against 0.9693 on the bend, 0.005161 against 0.005246 on the knight), and the
    safeguard keeps the energy trace from ever increasing."""
    if name == "knight":
        m, H, C = knight_frame(t)
    else:
        sc = ag.load_scene(SCENES / f"{name}.toml")
        m, H, C = sc.mesh, sc.handles(), sc.targets(t)
    k = 60
    plain = ag.arap(m, H, C, iterations=k, tol=0, accelerate=None)
    acc = ag.arap(m, H, C, iterations=k, tol=0, accelerate="anderson")
    assert acc.iterations == plain.iterations == k == len(acc.energies)
    assert acc.info["accepted_accelerated_steps"] > 0 and "accepted_accelerated_steps" not in plain.info
    e = np.array(acc.energies)
    assert np.all(np.diff(e) <= 1e-12 * abs(e[0]))
    assert acc.energies[-1] < plain.energies[-1]
    assert acc.handle_residual == 0.0
    # Anderson's first step is the plain one (no history yet)
    assert acc.energies[0] == pytest.approx(plain.energies[0], rel=1e-12)


@pytest.mark.parametrize("kernel", ["exact-bilaplacian", "spectral-bilaplacian", "spectral-gradient"])
def test_other_kernels_finite_with_trace(kernel):
    m, H, bc = knight_frame(0.3)
    kind, pen = kernel.split("-")
    K = ExactKernel(m, pen) if kind == "exact" else SpectralKernel(m, 120, pen, progress=False)
    ed = Editor(m, K)
    res = ed.solve(H, bc, iterations=30, tol=1e-6)
    # step="auto": the truncated bases minimise over their span, the exact bi-Laplacian
    # kernel corrects; none of them reaches tol in 30 iterations (measured; the budget is
    # small on purpose): the stop says so, and the result is the last iterate
    assert ed.step == ("correction" if kind == "exact" else "subspace")
    assert np.isfinite(res.U).all()
    assert len(res.energies) == res.iterations == len(res.residuals) == 30
    assert res.stop == "iterations" and not res.converged and not res.failed
    assert res.reason == "iteration limit (30) reached"


def test_divergence_is_reported_not_hidden():
    # Hard constraints on 81 handles through a 20-function basis: the GLE system cannot be
    # satisfied, the step is a least-squares compromise and the ARAP energy explodes.
    m, H, bc = knight_frame(0.6)
    K = SpectralKernel(m, 20, "bilaplacian", progress=False)
    with pytest.warns(RuntimeWarning, match="singular"):
        res = Editor(m, K, step="correction", accelerate=None).solve(H, bc, iterations=100, tol=1e-8)
    assert not res.converged and res.failed and res.stop == "diverging"
    assert res.reason.startswith("diverging: the largest move was"), res.reason
    assert res.iterations < 100
    assert np.isfinite(res.U).all()
    # the result is the best iterate: the lowest objective of the run, not the diverged one
    # (here the start, the rest pose with the targets written in: every step made it worse)
    assert res.info["best_iteration"] == 0 and "the best iterate (the start)" in res.reason
    start = m.V.copy()
    start[H] = bc
    assert np.array_equal(res.U, start)
    E = ag.arap_energy(m, "spokes_and_rims")
    assert E(start) < min(res.energies) and res.energies[-1] > 1e3 * E(start)
    assert res.handle_residual == 0.0


def test_every_kernel_runs_every_scene(tmp_path):
    kernels = [{"type": "exact", "penalty": "bilaplacian"},
               {"type": "spectral", "r": 40, "penalty": "bilaplacian"},
               {"type": "spectral", "r": 40, "penalty": "gradient"}]
    wavelets = {"type": "wavelets", "levels": 12, "penalty": ["alpha", 4.0]}
    for path in sorted(SCENES.glob("*.toml")):
        sc = ag.load_scene(path)
        if sc.dynamics is not None:
            # a scene's [dynamics] reaches every solve (with_dynamics), and the editor's
            # dynamics take hard handles (gamma = 0), not this loop's gamma = 1e-3: such scenes
            # are run by tests/test_dynamics_subspace.py and test_scene_dynamics_paths.py
            continue
        # the wavelet basis is dense (O(n^3) to build): only on the smaller scenes here
        for kern in kernels + ([wavelets] if sc.mesh.n <= 1300 else []):
            sc.method = {"name": "arap-gle", "kernel": kern, "iterations": 5, "tol": 0.0, "gamma": 1e-3}
            with __import__("warnings").catch_warnings():
                __import__("warnings").simplefilter("ignore", RuntimeWarning)
                run = ag.run_scene(sc, frames=1, progress=False)
            U = run.frames_U[-1]
            fr = run.report["frames"][-1]
            assert np.isfinite(U).all(), (path.name, kern)
            assert 1 <= len(fr["energies"]) <= 5 and all(np.isfinite(fr["energies"])), (path.name, kern)
            assert isinstance(fr["converged"], bool) and fr["reason"]


def test_soft_constraints_gamma():
    m, H, bc = knight_frame(0.3)
    hard = Editor(m).solve(H, bc, iterations=30, tol=0)
    soft = Editor(m, gamma=1e-3).solve(H, bc, iterations=30, tol=0)
    assert soft.handle_residual > hard.handle_residual
    assert soft.energies[-1] < hard.energies[-1]
    obj = np.array(soft.info["objective"])
    assert np.all(np.diff(obj) <= 1e-10 * obj[0])  # ARAP + (2/γ)·handle term never grows


@pytest.mark.parametrize("energy", ["spokes_and_rims", "spokes"])
def test_soft_step_minimises_the_reported_objective(energy):
    m, H, bc = knight_frame(0.3)
    gamma = 1e-3
    ed = Editor(m, energy=energy, gamma=gamma)
    r1 = ed.solve(H, bc, iterations=1, tol=0)
    E = ag.arap_energy(m, energy)
    U0 = m.V.copy()
    U0[H] = bc
    R0, _ = E.local(U0)
    obj = lambda U: E.value(U, R0) + E.c / gamma * np.sum((U[H] - bc) ** 2)
    rng = np.random.default_rng(7)
    base = obj(r1.U)
    for _ in range(5):  # the step's output is the minimiser for the rotations it used
        P = rng.standard_normal(m.V.shape) * 1e-4
        assert obj(r1.U + P) > base
    # and the editor reports exactly that objective (ARAP energy at the new rotations)
    R1, S1 = E.local(r1.U)
    assert r1.info["objective"][0] == pytest.approx(
        E.value(r1.U, R1, S1) + E.c / gamma * np.sum((r1.U[H] - bc) ** 2), rel=1e-12)


def test_editor_without_null_space_is_the_papers_plain_system_in_the_global_step():
    """``Editor(null_space=False)``: the first iteration is u(R) + K[:, H] a with
    K_HH a = C − u_H (NOTES.md §2, the paper's system), computed here independently: R from
    the rest pose with the targets written in, u(R) by a grounded sparse solve with the
    translation of that start, and the plain ``GLEProblem``."""
    import scipy.sparse.linalg as spla

    m, H, C = knight_frame(0.3)
    res = Editor(m, null_space=False).solve(H, C, iterations=1, tol=0)
    E = ag.arap_energy(m, "spokes_and_rims")
    U0 = m.V.copy()
    U0[H] = C
    R, _ = E.local(U0)
    b = E.rhs(R)
    z = np.zeros_like(b)
    z[1:] = spla.spsolve(m.A.tocsc()[1:, 1:], b[1:])  # b sums to zero: ground vertex 0
    N, MN = m.null_space, m.mass[:, None] * m.null_space
    u = z - N @ (MN.T @ z) + N @ (MN.T @ U0)
    K = ExactKernel(m, "gradient")
    plain = ag.GLEProblem(K, H, 0.0, None, null_space=False)
    assert plain.k0 == 0
    ref = u + plain.solve(C - u[H])
    a = np.linalg.solve(K.block(H), C - u[H])  # and by hand: K_HH a = C − u_H
    assert np.abs(ref - (u + K.columns(H) @ a)).max() <= 1e-12 * m.bbox_diagonal
    assert np.abs(res.U - ref).max() <= 1e-12 * m.bbox_diagonal  # 2.8e-15 measured
    # the default (augmented) system differs where the mesh has unpenalised constants:
    # measured 0.045 of the diagonal after one iteration, 0.14 after 20, with 3.6x the energy
    default = Editor(m).solve(H, C, iterations=1, tol=0)
    assert np.abs(default.U - res.U).max() > 0.01 * m.bbox_diagonal
    assert max(default.handle_residual, res.handle_residual) < 1e-12  # both hard
    d20 = Editor(m).solve(H, C, iterations=20, tol=0)
    p20 = Editor(m, null_space=False).solve(H, C, iterations=20, tol=0)
    assert p20.energies[-1] > 2 * d20.energies[-1]


def test_editor_handle_weights_pull_heavier_handles_closer():
    """Soft constraints (γ > 0) with weight 10 on the head group: its residual drops about
    tenfold (measured 5.24e-5 -> 5.29e-6), the other groups' barely change; all-ones weights
    are the uniform default, and with hard constraints weights change nothing."""
    from meshdata import selection

    m, H, C = knight_frame(0.3)
    g = selection("decimated-knight-selection.dmat")[H]
    w = np.where(g == 0, 10.0, 1.0)

    def per_group(r):
        return np.array([np.linalg.norm(r.U[H][g == k] - C[g == k], axis=1).max() for k in range(3)])

    ed = Editor(m, gamma=1e-2, accelerate=None)
    uni = ed.solve(H, C, iterations=30, tol=0)
    heavy = ed.solve(H, C, iterations=30, tol=0, weights=w)
    ones = ed.solve(H, C, iterations=30, tol=0, weights=np.ones(H.size))
    ru, rh = per_group(uni), per_group(heavy)
    assert np.abs(heavy.U - uni.U).max() > 1e-5 * m.bbox_diagonal
    assert rh[0] < 0.2 * ru[0]
    assert np.all(np.abs(rh[1:] / ru[1:] - 1) < 0.05)
    assert np.abs(ones.U - uni.U).max() <= 1e-12 * m.bbox_diagonal
    hard = Editor(m)
    assert np.abs(hard.solve(H, C, iterations=10, tol=0, weights=w).U
                  - hard.solve(H, C, iterations=10, tol=0).U).max() <= 1e-12 * m.bbox_diagonal
    with pytest.raises(ag.HandleError, match=r"weights must have shape \(73,\)"):
        ed.solve(H, C, iterations=1, weights=w[:-1])
    with pytest.raises(ag.HandleError, match="weight #0 is -1.0"):
        ed.solve(H, C, iterations=1, weights=-w)


def test_editor_bad_arguments():
    m = mesh("decimated-knight.off")
    with pytest.raises(ValueError, match="gamma"):
        Editor(m, gamma=-1)
    with pytest.raises(ValueError, match="acceleration"):
        Editor(m, accelerate="nesterov")
    with pytest.raises(ag.HandleError):
        Editor(m).solve([0, 99999], m.V[[0, 0]])


# ---------------------------------------------------------------- new targets, deferred local step
def _two_targets(frac=0.3):
    m, H, bc = knight_frame(frac)
    _, _, bc2 = knight_frame(frac + 0.2)
    return m, H, bc, bc2


def _sphere():
    """icosphere(2) with three handles and two sets of targets for them."""
    m = ag.shapes.icosphere(2)
    H = np.array([m.V[:, 2].argmin(), m.V[:, 2].argmax(), m.V[:, 0].argmax()])
    return (m, H, m.V[H] + [[0, 0, 0], [0, 0, 0.4], [0.1, 0.2, 0]],
            m.V[H] + [[0, 0, 0], [0.2, 0, 0.5], [0.1, 0.3, 0.1]])


# Plain iterations converge linearly and their energy stalls (relative change exactly 0)
# while the positions still move by ~1e-8 of the diagonal, so they are compared after a
# fixed 180 iterations (before any stall: about 2e-9 apart there); Anderson's converge.
@pytest.mark.parametrize("accelerate,iterations,tol", [(None, 180, 0.0), ("anderson", 500, 0.0)],
                         ids=["plain", "anderson"])
def test_retarget_reaches_what_a_fresh_warm_begin_reaches(accelerate, iterations, tol):
    """A converged run given new targets goes on to the same positions as a new run begun
    from the positions it had then (the same minimum), with no new handle set prepared."""
    m, H, bc, bc2 = _sphere()
    ed = Editor(m, accelerate=accelerate)
    run = ed.begin(H, bc, iterations=iterations, tol=tol)
    run.run()
    assert run.done
    U1 = run.U.copy()
    sets = ed.stats["handle_sets"]
    run.retarget(bc2)
    assert not run.done and run.retargets == 1
    assert ed.stats["handle_sets"] == sets
    out = run.run()
    ref = Editor(m, accelerate=accelerate).begin(H, bc2, iterations=iterations, tol=tol, init=U1).run()
    if accelerate is None:
        assert out.iterations == ref.iterations == iterations  # no stall: the comparison holds
        tol = 1e-8 * m.bbox_diagonal
        assert np.abs(out.U - ref.U).max() <= tol
    else:
        # Anderson's runs stop where the energy stalls (relative change exactly 0), which
        # fixes the positions only to about √ε of the diagonal (E is quadratic at its
        # minimum), at a point that depends on the path: both are compared with the minimum
        # itself (plain iterations from there until they stall too)
        tol = 1e-7 * m.bbox_diagonal
        true = Editor(m).begin(H, bc2, iterations=3000, tol=0.0, init=ref.U).run().U
        assert np.abs(out.U - true).max() <= tol and np.abs(ref.U - true).max() <= tol
    assert np.abs(out.U - U1).max() > 1e3 * tol  # it moved: the new targets were used
    # the traces, residuals and limit count from the retarget, to the new targets
    assert out.iterations == len(out.energies) == len(out.residuals) <= iterations
    assert out.handle_residual < 1e-10 * m.bbox_diagonal and max(out.residuals[1:]) < 1e-10
    np.testing.assert_allclose(out.U[H], bc2, atol=1e-10 * m.bbox_diagonal)
    assert out.energies[-1] == pytest.approx(ref.energies[-1], rel=1e-8)


def test_retarget_counts_the_limit_from_the_retarget():
    m, H, bc, bc2 = _two_targets()
    run = Editor(m).begin(H, bc, iterations=5, tol=0)
    assert run.run().iterations == 5 and run.done
    run.retarget(bc2)
    assert not run.done
    out = run.run()
    assert out.iterations == 5 and run.done and out.stop == "no-tolerance"
    # within one step of the new targets' first global step, the handles are on them
    np.testing.assert_allclose(out.U[H], bc2, atol=1e-10 * m.bbox_diagonal)


def test_retarget_with_an_roi_matches_a_fresh_begin():
    from arap_gle.mesh.roi import ROI

    m, H, bc, bc2 = _sphere()
    roi = ROI.grow(m, H[1:], 3)
    H, bc, bc2 = H[1:], bc[1:], bc2[1:]  # the moving handles; the rest of the sphere is fixed
    ed = Editor(m, roi=roi, accelerate="anderson")
    run = ed.begin(H, bc, iterations=500, tol=0)
    run.run()
    U1 = run.U.copy()
    run.retarget(bc2, handles=H)
    out = run.run()
    ref = Editor(m, roi=roi, accelerate="anderson").begin(H, bc2, iterations=500, tol=0, init=U1).run()
    assert np.abs(out.U - ref.U).max() <= 1e-8 * m.bbox_diagonal
    assert np.abs(out.U - U1).max() > 1e-4 * m.bbox_diagonal
    assert np.array_equal(out.U[roi.fixed], m.V[roi.fixed])
    np.testing.assert_allclose(out.U[H], bc2, atol=1e-10 * m.bbox_diagonal)


def test_retarget_bad_targets_raise_and_change_nothing():
    m, H, bc, bc2 = _two_targets()
    ed = Editor(m)
    run = ed.begin(H, bc, iterations=50, tol=0)
    run.step(3)
    U, it = run.U.copy(), run.iterations
    l = H.size
    bad = [
        (rf"shape \({l}, 3\).*got shape \({l - 1}, 3\)", lambda: run.retarget(bc2[:-1])),
        (rf"shape \({l}, 3\).*got shape \({l}, 2\)", lambda: run.retarget(bc2[:, :2])),
        ("non-finite target for handle #2", lambda: run.retarget(np.where(np.arange(l)[:, None] == 2, np.inf, bc2))),
        ("keeps the run's handle set", lambda: run.retarget(bc2[::-1], handles=H[::-1])),
        ("keeps the run's handle weights", lambda: run.retarget(bc2, weights=np.full(l, 2.0))),
    ]
    for match, fn in bad:
        with pytest.raises(ag.HandleError, match=match):
            fn()
        assert run.iterations == it and np.array_equal(run.U, U) and run.retargets == 0
        assert np.array_equal(run.C, bc)
    assert run.same_handles(H) and not run.same_handles(H[::-1]) and not run.same_handles(H[:-1])
    # once the editor prepares another handle set, this run cannot take new targets
    ed.set_handles(H[:-1])
    assert not run.same_handles(H)
    with pytest.raises(ValueError, match="another handle set"):
        run.retarget(bc2)


def test_defer_local_shows_positions_sooner_and_ends_where_plain_steps_do():
    m, H, bc, _ = _two_targets()
    ed = Editor(m, accelerate=None)
    plain = ed.begin(H, bc, iterations=30, tol=0)
    lazy = ed.begin(H, bc, iterations=30, tol=0)
    assert lazy.defers_local
    calls = {"local": 0}
    inner = lazy.loop.local

    def counted(U):
        calls["local"] += 1
        return inner(U)
    lazy.loop.local = counted
    for k in range(30):
        plain.step(1)
        before = calls["local"]
        lazy.step(1, defer_local=True)
        assert calls["local"] == before + (1 if k else 0)  # only the previous iterate's local step
        # the positions of this iteration are there before its local step
        assert np.abs(lazy.U - plain.U).max() <= 1e-12 * m.bbox_diagonal, k
    a, b = plain.result(), lazy.result()
    assert b.iterations == a.iterations == 30 and len(b.energies) == 30
    assert np.abs(a.U - b.U).max() <= 1e-12 * m.bbox_diagonal
    # (the runs share the editor, which keeps K[:, H] at another iteration of each: rounding)
    np.testing.assert_allclose(b.energies, a.energies, rtol=1e-10)
    # run() after deferred steps: the same final result as plain steps to the end
    c = ed.begin(H, bc, iterations=30, tol=0)
    c.step(7, defer_local=True)
    assert np.abs(c.run().U - a.U).max() <= 1e-12 * m.bbox_diagonal


def test_defer_local_then_retarget_makes_the_deferred_step_first():
    m, H, bc, bc2 = _two_targets()
    ed = Editor(m, accelerate=None)
    a = ed.begin(H, bc, iterations=40, tol=0)
    b = ed.begin(H, bc, iterations=40, tol=0)
    a.step(4)
    b.step(4, defer_local=True)
    a.retarget(bc2)
    b.retarget(bc2)
    ra, rb = a.run(), b.run()
    assert ra.iterations == rb.iterations == 40
    assert np.abs(ra.U - rb.U).max() <= 1e-12 * m.bbox_diagonal
