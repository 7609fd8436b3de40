"""Edits in progress: what every method's ``begin(handles, targets, init)`` returns, so that
scenes run them to the end and an interactive viewer advances them a little per frame.

A run has ``U`` (the current (n, 3) positions), ``done``, ``step(iterations=1,
seconds=None)`` (advance; returns the iterations made), ``run()`` (to the method's own
iteration limit) and ``result()`` (an :class:`~arap_gle.result.EditResult` so far).
Local/global runs (:class:`LoopRun`) also take ``step(..., defer_local=True)``; the editor's
(:class:`~arap_gle.methods.editor.EditRun`) also ``retarget(targets)``: new targets for the
same handles, the run going on warm.
"""
from __future__ import annotations

import numpy as np

from solvers.local_global import LocalGlobal, check_iterations

from ..result import HARD_TOL, EditResult

__all__ = ["LoopRun", "DirectRun"]


class LoopRun:
    """A run of local/global iterations (:class:`solvers.local_global.LocalGlobal`) up to
    ``limit`` iterations; ``H``, ``C`` are the handles and targets (for residuals).

    ``expand`` maps the loop's iterate to the mesh's (n, 3) positions when the loop runs on
    fewer rows (a region of interest: the iterate is the ROI's positions); ``H`` are then
    the handles' rows of the iterate.

    ``hard_scale`` (the bounding-box diagonal) says the handles are hard constraints: a
    result whose handles end farther than :data:`~arap_gle.result.HARD_TOL` of it from their
    targets is a failed solve (``stop = "handles-missed"``), never a converged one."""

    def __init__(self, loop: LocalGlobal, H, C, limit, info=None, energies=None, residuals=None,
                 expand=None, hard_scale=None):
        self.loop, self.H, self.C = loop, H, C
        self.hard_scale = None if hard_scale is None else float(hard_scale)
        self.limit = check_iterations(limit)
        self._info = info or (lambda out: {})
        self._energies = energies or (lambda out: list(out.energies))
        self._residuals = residuals or (lambda out: [])
        self._expand = expand

    @property
    def U(self) -> np.ndarray:
        x = self.loop.x
        return x if self._expand is None else self._expand(x)

    @property
    def done(self) -> bool:
        return self.loop.done or self.loop.res.iterations >= self.limit

    @property
    def iterations(self) -> int:
        """The iterations made so far."""
        return self.loop.res.iterations

    def step(self, iterations=1, seconds=None, defer_local=False) -> int:
        """Advance by up to ``iterations`` (and about ``seconds``); returns the iterations
        made. ``defer_local``: the last one ends after its global step, so :attr:`U` holds
        the new positions one local step sooner; that local step (and the iterate's
        objective and stopping tests) runs at the start of the next ``step`` or in
        :meth:`result` (:meth:`solvers.local_global.LocalGlobal.step`; no effect with
        Anderson acceleration)."""
        left = self.limit - self.loop.res.iterations
        if left <= 0:
            return 0
        return self.loop.step(min(int(iterations), left), seconds, defer_local=bool(defer_local))

    def run(self) -> EditResult:
        self.loop.run(self.limit)
        return self.result()

    def result(self) -> EditResult:
        out = self.loop.result(limit_reached=self.loop.res.iterations >= self.limit)
        if out.iterations == 0 and not self.loop.done and self.limit == 0:
            out.reason, out.stop = "no iterations requested", "none"
        x = out.x
        U = x if self._expand is None else self._expand(x)
        info = self._info(out)
        if out.best_iteration is not None:
            # a failed stop: U is this iterate, the traces go on to where it stopped
            info = {**info, "best_iteration": out.best_iteration}
        residual = float(np.linalg.norm(x[self.H] - self.C, axis=1).max(initial=0.0))
        converged, reason, stop = out.converged, out.reason, out.stop
        # judged when the run has ended (stop "" is a run in progress: just retargeted, its
        # handles are where the old targets were until its next global step)
        if (self.hard_scale is not None and stop not in ("diverging", "non-finite", "")
                and not residual <= HARD_TOL * self.hard_scale):
            # a hard constraint the method promised is not met: that is a failed solve
            # whatever its energy did (a broken basis, a singular system solved in least squares)
            converged, stop = False, "handles-missed"
            reason = (f"hard handles missed: the farthest is {residual:.3g} from its target "
                      f"({residual / self.hard_scale:.2g} of the diagonal, more than {HARD_TOL:g}); "
                      f"the iteration had stopped: {out.reason}")
        return EditResult(U=U, energies=self._energies(out), handle_residual=residual,
                          iterations=out.iterations, converged=converged, reason=reason,
                          stop=stop, residuals=self._residuals(out), moves=list(out.moves),
                          info=info)


class DirectRun:
    """A run of a direct method: ``compute()`` → EditResult, done in its first step."""

    def __init__(self, compute, U0):
        self._compute, self._U0, self._res = compute, U0, None

    @property
    def U(self) -> np.ndarray:
        return self._U0 if self._res is None else self._res.U

    @property
    def done(self) -> bool:
        return self._res is not None

    def step(self, iterations=1, seconds=None) -> int:
        if self._res is None and iterations > 0:
            self._res = self._compute()
            return 1
        return 0

    def run(self) -> EditResult:
        self.step()
        return self._res

    def result(self) -> EditResult:
        return self.run()
