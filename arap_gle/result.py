"""The result object every iterative editing method returns."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["EditResult", "STOPS", "FAILED_STOPS", "CONVERGED_STOPS", "HARD_TOL"]

#: Why a solve ended (``EditResult.stop``), one word each:
#: ``"energy"`` / ``"moves"``: converged (relative energy change / largest move below ``tol``);
#: ``"direct"``: a one-shot linear solve (nothing to converge);
#: ``"no-tolerance"``: ran the requested iterations with ``tol = 0`` (no convergence test);
#: ``"iterations"``: the iteration budget ran out before ``tol`` was met (not converged);
#: ``"diverging"``: stopped because the energy kept growing (the result is the best iterate);
#: ``"non-finite"``: an iterate or the energy became inf/NaN (the result is the best iterate);
#: ``"handles-missed"``: a solve with hard handles ended with a handle farther from its target
#: than :data:`HARD_TOL` of the bounding-box diagonal (the constraints it promised are not met);
#: ``"none"``: no iterations were requested (the result is the start).
STOPS = ("energy", "moves", "direct", "no-tolerance", "iterations", "diverging", "non-finite",
         "handles-missed", "none")
#: the stops of a solve that failed: its shape must not be reported as a result
FAILED_STOPS = ("diverging", "non-finite", "handles-missed")
#: how far (relative to the bounding-box diagonal) a hard handle may end from its target before
#: the solve counts as failed (``stop = "handles-missed"``): far above round-off (1e-12 and
#: below on every exact path), far below anything visible
HARD_TOL = 1e-6
#: the stops of a solve that met its criterion
CONVERGED_STOPS = ("energy", "moves", "direct")


@dataclass
class EditResult:
    """Outcome of an editing solve.

    Attributes
    ----------
    U : (n, 3) ndarray
        Deformed positions. After a failed stop (``failed``: diverging, non-finite) the best
        iterate of the run (the lowest objective; the start when every step made it worse:
        ``info["best_iteration"]``, 0 for the start), never the diverged one; the traces
        (``energies``, ``residuals``, ``moves``) still record every iteration.
    energies : list of float
        ARAP energy ``min_R E(U, R)`` after every iteration (one value for linear methods).
    handle_residual : float
        Largest distance of a handle vertex from its target.
    iterations : int
    converged : bool
        Whether the stopping criterion (``tol``) was met.
    reason : str
        Why the iteration stopped, in words (for people; code reads ``stop``).
    stop : str
        Why it stopped, one of :data:`STOPS` (``""`` while a run is still going).
    residuals : list of float
        Handle residual after every iteration.
    moves : list of float
        Largest vertex move between consecutive iterates, relative to the bounding-box
        diagonal, after every iteration (iterative methods).
    info : dict
        Method-specific extras (e.g. accepted Anderson steps, timing).

    Examples
    --------
    >>> import numpy as np
    >>> from arap_gle import EditResult
    >>> r = EditResult(U=np.zeros((4, 3)), energies=[3.0, 2.5], iterations=2)
    >>> r.energy, EditResult(U=np.zeros((4, 3))).energy
    (2.5, nan)
    """

    U: np.ndarray
    energies: list = field(default_factory=list)
    handle_residual: float = 0.0
    iterations: int = 0
    converged: bool = False
    reason: str = ""
    stop: str = ""
    residuals: list = field(default_factory=list)
    moves: list = field(default_factory=list)
    info: dict = field(default_factory=dict)

    @property
    def failed(self) -> bool:
        """The solve diverged, went non-finite or missed its hard handles (``stop`` in
        :data:`FAILED_STOPS`)."""
        return self.stop in FAILED_STOPS

    @property
    def energy(self) -> float:
        """The last energy (NaN when there is none)."""
        return self.energies[-1] if self.energies else float("nan")
