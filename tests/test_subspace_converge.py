"""Issue 20, session 9: the iteration of the subspace step with handle regions — the
measured serial/parallel choice of the local step's passes and Anderson's history across
an enrichment — changes the time, not what the step computes."""
import numpy as np
import pytest

from arap_gle import Editor, SpectralKernel
from arap_gle.methods import editor as editor_mod
from solvers import local_step as ls
from solvers.local_global import LocalGlobal
from meshdata import mesh
from test_subspace_regions import region_edit


@pytest.mark.parametrize("forget", [False, True])
def test_enriched_run_with_or_without_anderson_history_is_monotone_and_meets_regions(monkeypatch, forget):
    """With Anderson's history cleared at every enrichment (``ENRICH_FORGET``) or kept, a
    region edit that enriches keeps a monotone energy and meets its regions to 1e-10."""
    monkeypatch.setattr(editor_mod, "ENRICH_FORGET", forget)
    m = mesh("bumpy.off")
    H, C = region_edit(m, "twist")
    ed = Editor(m, SpectralKernel(m, 20, "gradient", progress=False), step="subspace", lifted=5,
                enrich=10)
    res = ed.solve(H, C, iterations=150, tol=1e-7)
    assert ed.global_step.rounds >= 2
    assert res.handle_residual <= 1e-10 * m.bbox_diagonal
    e = np.array(res.energies)
    assert np.all(np.diff(e) <= 1e-11 * abs(e[0])), np.diff(e).max()


def test_forget_clears_only_the_history():
    """``LocalGlobal.forget`` from inside the global step: that iteration is the plain
    step (no extrapolation), the iterate and the traces go on."""
    seen = {}

    def G(x):
        return np.array([np.cos(x[1]), 0.5 * np.sin(x[0]) + 0.3])

    def global_(x):
        if seen.get("forget"):
            loop.forget()
        return G(x)

    loop = LocalGlobal(np.zeros(2), lambda x: x, global_,
                       lambda x, aux: float(np.sum((x - G(x)) ** 2)), accelerate="anderson")
    loop.step(3)
    assert loop._hist_f and not loop.done
    x = loop.x.copy()
    seen["forget"] = True
    loop.step(1)
    assert not loop._hist_f and loop.res.iterations == 4
    assert np.array_equal(loop.x, G(x))


def test_editor_results_do_not_depend_on_the_pass_choice(monkeypatch):
    """Serial, parallel or measured passes of the local step: the same iterates bit for bit
    (every row is computed by one thread in a fixed order)."""
    m = mesh("bumpy.off")
    H, C = region_edit(m, "bend")
    K = SpectralKernel(m, 50, "gradient", progress=False)
    monkeypatch.setattr(ls, "PARALLEL_MIN", 0)
    out = []
    for force in ("serial", "parallel", None):
        monkeypatch.setattr(ls, "FORCE", force)
        out.append(Editor(m, K, step="subspace").solve(H, C, iterations=15, tol=0).U)
    assert np.array_equal(out[0], out[1]) and np.array_equal(out[0], out[2])


def test_extensions_share_one_block_and_equal_the_concatenated_span():
    """Three extensions make one block after the first ones (one pass per product), with
    the Gram matrices, coordinates and products of the blocks side by side."""
    import scipy.sparse as sp
    from solvers.subspace import Subspace
    rng = np.random.default_rng(3)
    n = 400
    A = sp.diags([-np.ones(n - 1), 2.0 * np.ones(n), -np.ones(n - 1)], [-1, 0, 1]).tocsr()
    mass = 1.0 + rng.random(n)
    B0 = rng.standard_normal((n, 20))
    S = Subspace([B0], A, mass)
    Zs = [rng.standard_normal((n, 3)) for _ in range(3)]
    for Z in Zs:
        S = S.extend(Z)
    assert len(S.blocks) == 2 and S.blocks[1].shape == (n, 9)
    full = np.hstack([B0] + Zs)
    assert np.allclose(S.G, full.T @ (A @ full), rtol=0, atol=1e-10 * np.abs(S.G).max())
    assert np.allclose(S.W, full.T @ (mass[:, None] * full), rtol=0, atol=1e-10 * np.abs(S.W).max())
    Y = rng.standard_normal((n, 3))
    c = rng.standard_normal((S.k, 3))
    assert np.allclose(S.project(Y), full.T @ Y, rtol=0, atol=1e-12 * np.abs(full.T @ Y).max())
    assert np.allclose(S.expand(c), full @ c, rtol=0, atol=1e-12 * np.abs(full @ c).max())
    BT = full @ S.T                                   # still M-orthonormal
    assert np.allclose(BT.T @ (mass[:, None] * BT), np.eye(S.rank), atol=1e-9)


# ------------------------------------------------- session 10: the k × k solve as one operator
def _old_path(prob):
    """``prob`` with the solution operator removed: :meth:`SubspaceProblem.solve` then takes
    the null-space path term by term (particular solution, reduced Cholesky solve)."""
    import copy
    q = copy.copy(prob)
    q._W = q._Pd = None
    return q


def _region_problem(enrich_rounds=0):
    m = mesh("bumpy.off")
    H, C = region_edit(m, "bend")
    rng = np.random.default_rng(5)
    P = np.setdiff1d(rng.choice(m.n, 5, replace=False), H)  # point handles too
    H = np.concatenate([H, P])
    C = np.vstack([C, m.V[P] + 0.02 * m.bbox_diagonal * rng.standard_normal((P.size, 3))])
    ed = Editor(m, SpectralKernel(m, 30, "gradient", progress=False), step="subspace",
                accelerate=None, enrich=0)
    res = ed.solve(H, C, iterations=8, tol=0)
    step, E = ed.global_step, ed.energy
    U = res.U
    for _ in range(enrich_rounds):
        R, _ = E.local(U)
        b = E.rhs(R)
        step.enrich(b, U)
        U = step.step(b, C)
    R, _ = E.local(U)
    return m, step, E.rhs(R), C


@pytest.mark.parametrize("rounds", [0, 3])
def test_solution_operator_is_the_null_space_solve(rounds):
    """``c = W Wᵀ (Bᵀb − BᵀAx0) + P_d D`` gives the null-space method's coefficients to
    round-off, fresh and after enrichments (bordered ``W``), with regions and point handles."""
    m, step, b, C = _region_problem(rounds)
    prob = step.problem
    assert prob._W is not None and prob._W.shape == (prob.S.k, prob._Z.shape[1])
    U, U_old = prob.positions(b, C), _old_path(prob).positions(b, C)
    assert np.abs(U - U_old).max() <= 1e-11 * m.bbox_diagonal
    assert np.abs(U[prob.H] - C).max() <= 1e-10 * m.bbox_diagonal


def test_bordered_operator_equals_a_fresh_factorisation():
    """After three enrichments the updated ``W Wᵀ`` and ``P_d`` (bordered, O(k²·m) per
    round) equal those of the problem factored afresh to round-off (both are independent
    of the null-space basis chosen), and the updated factor is the fresh one's too."""
    from solvers.subspace import SubspaceProblem
    m, step, b, C = _region_problem(3)
    prob = step.problem
    assert step.rounds == 3 and step.enriched > 0
    fresh = SubspaceProblem(prob.S, prob.H, prob.w, prob.gamma, prob.x0, BtAx0=prob.BtAx0,
                            rows=prob.rows)
    WW, WWf = prob._W @ prob._W.T, fresh._W @ fresh._W.T
    assert np.abs(WW - WWf).max() <= 1e-9 * np.abs(WWf).max()
    assert np.abs(prob._Pd - fresh._Pd).max() <= 1e-9 * np.abs(fresh._Pd).max()
    Gz = lambda p: p._Z.T @ p.S.Gt @ p._Z  # noqa: E731
    U = np.triu(prob._chol[0])
    assert np.abs(U.T @ U - Gz(prob)).max() <= 1e-10 * np.abs(Gz(prob)).max()
    assert np.abs(fresh.positions(b, C) - prob.positions(b, C)).max() <= 1e-10 * m.bbox_diagonal


# ------------------------------------------------- session 10: the enrichment schedule
def test_a_round_of_two_full_space_steps_is_nested_monotone_and_meets_the_regions():
    """``enrich(b, U, advance, steps=2)``: the corrections of the iterate and of the next
    full-space iterate ``U + ψz`` in one extension (six functions), the old basis the first
    directions, the step's energy at most the last one's, the regions met to round-off."""
    m = mesh("bumpy.off")
    H, C = region_edit(m, "twist")
    ed = Editor(m, SpectralKernel(m, 30, "gradient", progress=False), step="subspace",
                accelerate=None, enrich=0)
    res = ed.solve(H, C, iterations=10, tol=0)
    step, E = ed.global_step, ed.energy
    S0 = step.subspace
    R, _ = E.local(res.U)
    b = E.rhs(R)
    U1 = step.step(b, C)
    calls = []

    def advance(X):
        calls.append(X)
        return E.rhs(E.local(X)[0])
    got = step.enrich(b, res.U, advance=advance, steps=2)
    assert got == 6 and step.subspace.rank == S0.rank + 6 and step.rounds == 1 and len(calls) == 1
    # the second step starts from the first full-space iterate, which meets the regions too
    assert np.abs(calls[0][H] - C).max() <= 1e-10 * m.bbox_diagonal
    S1 = step.subspace
    assert np.array_equal(S1.T[:S0.k, :S0.rank], S0.T) and np.array_equal(S1.Gt[:S0.rank, :S0.rank], S0.Gt)
    U2 = step.step(b, C)
    assert E.value(U2, R) <= E.value(U1, R) * (1 + 1e-12)
    assert np.abs(U2[H] - C).max() <= 1e-10 * m.bbox_diagonal


def test_schedule_rounds_come_sooner_while_the_shortfall_is_large(monkeypatch):
    """``ENRICH_ADAPT``: with it a round is due at a relative change of ADAPT × the last
    shortfall (here above ``enrich_tol``), so the same run enriches at earlier iterations
    than with the trigger at ``enrich_tol`` alone; both monotone, regions met."""
    m = mesh("bumpy.off")
    H, C = region_edit(m, "bend")
    K = SpectralKernel(m, 20, "gradient", progress=False)
    seen = {}
    from arap_gle.methods import subspace as sub_mod
    orig = sub_mod.SubspaceStep.enrich
    for adapt in (0.0, 0.05):
        monkeypatch.setattr(editor_mod, "ENRICH_ADAPT", adapt)
        at = []
        ed = Editor(m, K, step="subspace", lifted=5, enrich=4)

        def spy(self, *a, _at=at, **k):
            _at.append(len(run.loop.res.energies))
            return orig(self, *a, **k)
        monkeypatch.setattr(sub_mod.SubspaceStep, "enrich", spy)
        run = ed.begin(H, C, iterations=150, tol=1e-7)
        res = run.run()
        monkeypatch.setattr(sub_mod.SubspaceStep, "enrich", orig)
        assert res.handle_residual <= 1e-10 * m.bbox_diagonal
        e = np.array(res.energies)
        assert np.all(np.diff(e) <= 1e-11 * abs(e[0])), np.diff(e).max()
        seen[adapt] = at
    assert len(seen[0.0]) >= 2 and len(seen[0.05]) >= 2
    assert seen[0.05][0] == seen[0.0][0]          # the first round: no shortfall known yet
    assert seen[0.05][1] < seen[0.0][1]           # the second comes sooner


def test_a_round_that_adds_nothing_keeps_the_factor():
    """A round whose directions are in the span already (the correction of an iterate
    whose correction was just added) keeps none, and the problem is the last one padded
    with zero rows for the new columns: no factorisation, the same positions."""
    from arap_gle.methods.subspace import SubspaceStep
    m, step, b, C = _region_problem(1)
    U = step.step(b, C)
    z, _ = SubspaceStep._correction(step, b, U)
    assert step._extend(np.ascontiguousarray(np.hstack([z, z]))) == 3   # the copy is dependent
    before = step.problem
    assert step._extend(np.ascontiguousarray(z)) == 0
    after = step.problem
    assert after._chol is before._chol and after.S.k == before.S.k + 3
    assert np.array_equal(after._W[:before.S.k], before._W) and not after._W[before.S.k:].any()
    assert np.abs(after.positions(b, C) - before.positions(b, C)).max() <= 1e-12 * m.bbox_diagonal
