"""ARAP dynamics with the editor's subspace global step (:mod:`arap_gle.methods.dynamics`,
"With a GLE kernel"): for fixed rotations a time step minimises
``uᵀ(A + βM)u − 2uᵀ(b(R) + βMũ + f/k)``, so over the subspace ``u = V + B c`` the inertia
adds ``β BᵀMB`` to the small system's stiffness and ``β BᵀMV`` to its offset; nothing else of
the subspace step changes, and no n × n system is solved per iteration.
"""
from __future__ import annotations

import copy

import numpy as np

from ..handles import check_handles
from .arap import initial_guess, output_expand, resolve_start, run_energy
from .arap_energy import planar_edit
from .dynamics import dynamics_run
from .runs import LoopRun

__all__ = ["subspace_dynamics_run", "time_step_problem"]


def time_step_problem(step, beta, masses):
    """The small system of a subspace time step (module docstring): a copy of ``step``'s
    :class:`solvers.subspace.SubspaceProblem` (an editor's
    :class:`~arap_gle.methods.subspace.SubspaceStep`, its handle set) that minimises
    ``uᵀ(A + βM)u − 2uᵀb`` over ``u = V + B c`` with the same constraints: stiffness
    ``Gt + β (BT)ᵀ M (BT)`` in the subspace's M-orthonormal coordinates ``BT`` (``β I`` when
    ``masses`` (n,) are the subspace's own), offset term ``Bᵀ(A + βM)V``. It shares
    everything else (the basis, the constraint rows) with ``step.problem``; kept on
    ``step`` per (problem, β, masses), so a handle set's time steps factor it once.
    (It calls the problem's ``_factor`` on the copy: :mod:`solvers.subspace` has no public
    way to change the stiffness of a problem with the same constraints.)

    Parameters
    ----------
    step : SubspaceStep
    beta : float ≥ 0, ``1 / (k h²)`` (:attr:`Dynamics.beta`)
    masses : (n,) the dynamics' lumped masses (:meth:`Dynamics.masses`)
    """
    P = step.problem
    masses = np.asarray(masses, dtype=np.float64)
    kept = getattr(step, "_time_step", None)
    if kept is not None and kept[0] is P and kept[1] == beta and np.array_equal(kept[2], masses):
        return kept[3]
    S = P.S
    if np.array_equal(masses, S.mass):
        Wt = S.T.T @ S.W @ S.T                    # = I up to rounding: B T is M-orthonormal
    else:
        BT = S.expand(S.T)                        # (n, rank), once per handle set
        Wt = BT.T @ (masses[:, None] * BT)
    Gt = S.Gt + beta * 0.5 * (Wt + Wt.T)
    Q = copy.copy(P)
    Q.BtAx0 = P.BtAx0 + beta * S.project(masses[:, None] * P.x0)
    Q._factor(Gt, P.BH)                           # the constraint SVD and the reduced Cholesky
    step._time_step = (P, beta, masses, Q)
    return Q


def subspace_dynamics_run(editor, handles, targets, iterations, tol, init=None, trigger=None) -> LoopRun:
    """One time step of ``editor.dynamics`` with the editor's subspace global step (module
    docstring of :mod:`arap_gle.methods.dynamics`): the editor's :class:`~arap_gle.methods.subspace.SubspaceStep` of the handle
    set (made once, :meth:`~arap_gle.methods.editor.Editor.set_handles`) with the inertia in
    its small system (:func:`time_step_problem`); hard handles. Components without a handle
    stay where they are (held, as in the exact step). ``trigger``: the enrichment's schedule
    (:class:`~arap_gle.methods.editor.EnrichTrigger`, passed by the editor; None: none)."""
    ed, d = editor, editor.dynamics
    mesh = ed.mesh
    H, C = check_handles(mesh, handles, targets)
    # "rest" and None start from the current time's positions, as the exact time step does
    init = resolve_start(mesh, H, C, init, kernel=ed.kernel)
    if init is None:
        init = d.U
    planar = planar_edit(mesh, C, init) and not np.any(d.forces(mesh)[:, 2])
    E = run_energy(mesh, ed.energy_name, planar, ed.smooth, ed.smooth_weight)
    step = ed.set_handles(H, targets=C)
    beta, masses = d.beta, d.masses(mesh)
    start = d.start(mesh)
    rest = mesh.free_vertices(H)
    x0 = initial_guess(mesh, H, C, init)
    x0[rest] = start[rest]
    flat = step.flat

    def global_step(b, U):
        step._check_targets(C)            # a non-affine region gets its columns (a new problem)
        Q = time_step_problem(step, beta, masses)
        if flat and not (np.any(b[:, 2]) or np.any(C[:, 2])):
            # an in-plane step: the x and y columns only (as SubspaceStep.step), z = 0 exactly
            x = np.zeros_like(b)
            D = C[:, :2] - Q.x0H[:, :2]
            x[:, :2] = Q.x0[:, :2] + Q.S.expand(_solve_columns(Q, b[:, :2], D, Q.BtAx0[:, :2]))
        else:
            x = Q.positions(b, C)
        x[rest] = start[rest]
        return x

    global_step, callback = _enriching(ed, step, E, beta, masses, tol, global_step, trigger)
    return dynamics_run(mesh, E, H, C, x0, d, iterations, tol, ed.accelerate, output_expand(mesh),
                        global_step=global_step, callback=callback)


def _enriching(ed, step, E, beta, masses, tol, global_step, trigger):
    """``global_step`` with the editor's enrichment (``Editor(enrich=, enrich_tol=)``, the
    schedule of its static runs, ``trigger``) for a time step: when the step's objective
    stalls, the full-space direction of its residual ``b' − (A + βM) U`` joins the span before
    the next global step (passed to ``enrich`` as ``b = b' − βMU``; ``A⁺`` instead of
    ``(A + βM)⁻¹`` makes it a preconditioned descent direction, and its gap an upper bound of
    the time step's, so the rounds stop no earlier than the static rule would). One
    full-space step per round (a second one would need the inertia in its right-hand side).
    The handle set's subspace keeps what it gained for the later time steps, as a static
    run's does for later frames."""
    if trigger is None or not trigger.applies(ed, step, tol):
        return global_step, None
    trig = trigger(ed, step, E.c)
    m = np.asarray(masses, dtype=np.float64)[:, None]

    def enriched(b, U):
        if trig.take():
            step.enrich(b - beta * (m * U), U)
            trig.done()
        return global_step(b, U)

    return enriched, trig.observe


def _solve_columns(Q, b, D, BtAx0):
    """``Q.solve`` for the columns of ``b`` (n, m) with targets-minus-offset ``D`` (l, m) and
    the matching columns of the offset term (a shallow copy: the factorisation shared)."""
    R = copy.copy(Q)
    R.BtAx0, R.x0H = BtAx0, np.zeros_like(D)
    return R.solve(b, D)
