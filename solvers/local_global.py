"""The generic local/global loop, resumable, with optional Anderson acceleration.

The loop knows nothing about meshes. The caller gives

- ``local(x) -> aux``: the local step (ARAP: the rotations and covariances of ``x``);
- ``global_(aux) -> x``: the global step; the fixed-point map is ``G(x) = global_(local(x))``;
- ``energy(x, aux) -> float``: the objective at ``x`` with ``aux = local(x)``.

Anderson acceleration (type II, window ``m``; Walker & Ni 2011) of the fixed point
``x = G(x)``, with the energy safeguard of Peng et al. 2018 ("Anderson Acceleration for
Geometry Optimization and Physics Simulation", Alg. 2): an accelerated iterate is kept
only if its energy does not exceed that of the current iterate; otherwise the plain step
``G(x)`` is taken and the history is cleared. With a monotone plain step (ARAP with its own
global step) the energy trace therefore never increases.

Stopping (``criterion``):

- ``"energy"``: the relative change of the objective is at most ``tol`` — for steps that
  minimise the objective (local and global steps of one energy);
- ``"moves"``: the largest move of a row of ``x`` between iterates, relative to
  ``scale``, is at most ``tol`` — for fixed-point maps that minimise no single energy. Such
  a run also stops (not converged) when the moves grew in each of ``grow_limit``
  consecutive iterations, or when one move exceeds ``max_move`` (after the first
  iteration, which leaves the caller's starting point): the iteration is diverging.

Every run stops on a non-finite iterate or objective, with the reason. A run that stops as
diverging or non-finite hands back its **best iterate** (the lowest objective seen, the
start itself when every step made it worse), never the diverged one; the traces keep every
iteration. Why a run ended is also one word, ``LoopResult.stop`` (:data:`STOPS`, the
vocabulary of :class:`arap_gle.result.EditResult`). :class:`LocalGlobal`
keeps its state between calls of :meth:`LocalGlobal.step`, so an interactive caller can
spend a time budget per frame and go on where it left off.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

__all__ = ["local_global", "LocalGlobal", "LoopResult", "CRITERIA", "STOPS", "check_iterations"]

CRITERIA = ("energy", "moves")

#: why a loop ended (``LoopResult.stop``; ``""`` while it has not): converged on the
#: ``"energy"`` or ``"moves"`` criterion; ``"no-tolerance"``: ran the iterations asked with
#: ``tol = 0``; ``"iterations"``: the limit came before ``tol``; ``"diverging"`` /
#: ``"non-finite"``: stopped, the result is the best iterate; ``"none"``: no iterations asked
STOPS = ("energy", "moves", "no-tolerance", "iterations", "diverging", "non-finite", "none")


@dataclass
class LoopResult:
    x: np.ndarray
    aux: object
    energies: list = field(default_factory=list)
    monitors: list = field(default_factory=list)
    moves: list = field(default_factory=list)
    iterations: int = 0
    converged: bool = False
    reason: str = ""
    stop: str = ""  # one of STOPS ("" while running)
    accepted: int = 0  # accelerated steps kept
    #: the iteration whose iterate ``x`` is after a failed stop (0: the start); ``None``
    #: when ``x`` is the last iterate
    best_iteration: int | None = None


def _anderson_combine(x, g, hist_f, hist_g):
    f = g - x
    if not hist_f:
        return g
    dF = np.stack([a.ravel() for a in hist_f], axis=1)
    dG = np.stack([a.ravel() for a in hist_g], axis=1)
    theta, *_ = np.linalg.lstsq(dF, f.ravel(), rcond=1e-10)
    return (g.ravel() - dG @ theta).reshape(g.shape)


def _largest_move(a, b, scale):
    d = a - b
    if d.ndim == 1:
        return float(np.max(np.abs(d), initial=0.0)) / scale
    return float(np.sqrt(np.max(np.einsum("ij,ij->i", d, d), initial=0.0))) / scale


class LocalGlobal:
    """Local/global iterations from ``x0``, advanced by :meth:`step` (module docstring).

    Parameters
    ----------
    x0 : ndarray
        Starting iterate; rows are points when it is 2-D (moves are row norms).
    local, global_, energy : callables (module docstring).
    tol : float
        Tolerance of ``criterion``; 0 never stops on it.
    criterion : {"energy", "moves"}
    scale : float
        Unit of the moves (e.g. the bounding-box diagonal).
    accelerate : None or "anderson"
    window : int
        Anderson history length ``m``.
    monitor : callable(x, aux) -> object, optional
        A value recorded after every iteration (e.g. the ARAP energy and handle residual).
    stop_on_increase : bool
        Stop (not converged) as soon as the objective grows by more than
        ``increase_rtol`` relative between two iterates; the step away from ``x0`` itself
        is not judged.
    grow_limit : int
        With ``criterion="moves"``: stop after this many consecutive growing moves.
    max_move : float
        With ``criterion="moves"``: stop when a move (relative to ``scale``) exceeds this
        after the first iteration (default: no limit).
    """

    def __init__(self, x0, local, global_, energy, *, tol=0.0, criterion="energy", scale=1.0,
                 accelerate=None, window=5, monitor=None, stop_on_increase=False,
                 increase_rtol=1e-10, grow_limit=8, max_move=np.inf, callback=None):
        if accelerate not in (None, "none", "anderson"):
            raise ValueError(f"unknown acceleration {accelerate!r}; expected None or 'anderson'")
        if criterion not in CRITERIA:
            raise ValueError(f"criterion must be one of {CRITERIA}, got {criterion!r}")
        self.local, self.global_, self.energy = local, global_, energy
        self.tol, self.criterion, self.scale = float(tol), criterion, float(scale) or 1.0
        self.accelerate = None if accelerate == "none" else accelerate
        self.window, self.monitor, self.callback = int(window), monitor, callback
        self.stop_on_increase, self.increase_rtol = stop_on_increase, increase_rtol
        self.grow_limit = int(grow_limit)
        self.max_move = float(max_move)
        aux = local(x0)
        self.E = energy(x0, aux)
        self.res = LoopResult(x=x0, aux=aux)
        self._hist_f, self._hist_g = [], []
        self._prev_f = self._prev_g = None
        self._grew = 0
        self._pending = None  # an iterate whose local step was deferred
        self._known = None  # (aux, objective) Anderson already computed for the new iterate
        self._move = 0.0
        # the lowest objective so far: (iterate, its aux, objective, iteration); a failed
        # stop hands it back
        self._best = (x0, aux, self.E if np.isfinite(self.E) else np.inf, 0)
        self.done = False

    # ---------------------------------------------------------------- state
    @property
    def x(self):
        """The current iterate (with ``defer_local``, possibly before its local step)."""
        return self.res.x

    def result(self, limit_reached=True) -> LoopResult:
        """The result so far; its ``reason`` says why it stopped (or that it has not)."""
        self._finish_pending()
        res = self.res
        if not self.done and not res.reason:
            k = res.iterations
            res.reason = (f"iteration limit ({k}) reached" if self.tol > 0 else
                          f"ran the requested {k} iterations (tol = 0: no convergence test)") \
                if limit_reached else f"stopped after {k} iterations (not finished)"
        if not self.done:
            res.stop = ("iterations" if self.tol > 0 else "no-tolerance") if limit_reached else ""
        return res

    def restart(self, new_trace=False):
        """The caller changed the problem (e.g. new handle targets read by ``global_``):
        go on from the current iterate and its local step (the last rotations), forget
        the acceleration history and any stop. The next iteration is then one global step
        away from new positions, with no local step in between; its objective change is
        not judged (the previous objective belongs to the old problem).

        With ``new_trace`` the result's traces (energies, monitors, moves, iterations,
        accepted steps) also start afresh: the loop then reads as one begun at the current
        iterate with its rotations, and an iteration limit counts from here."""
        self._finish_pending()
        self.done = False
        self.res.converged, self.res.reason, self.res.stop = False, "", ""
        self.res.best_iteration = None
        if new_trace:
            res = self.res
            res.energies, res.monitors, res.moves = [], [], []
            res.iterations, res.accepted = 0, 0
        self._hist_f, self._hist_g, self._prev_f, self._prev_g = [], [], None, None
        self._grew = 0
        self.E = np.inf
        # the objective of the new problem at the current iterate is not known: any
        # finite iterate of the new problem is better, the current one the fallback
        self._best = (self.res.x, self.res.aux, np.inf, self.res.iterations)

    def forget(self):
        """Forget the acceleration history (nothing else): the caller changed the
        fixed-point map (e.g. the subspace step's span grew), so the differences of the old
        map's iterates would extrapolate along the wrong directions. Called from inside
        ``global_``, the current step is then the plain one."""
        self._hist_f, self._hist_g, self._prev_f, self._prev_g = [], [], None, None

    def _stop(self, stop, reason):
        """End the run with ``stop`` (one of :data:`STOPS`); a failed stop (diverging,
        non-finite) puts the best iterate back as the result."""
        self.done = True
        res = self.res
        res.converged, res.reason, res.stop = stop in ("energy", "moves"), reason, stop
        if stop in ("diverging", "non-finite"):
            res.x, res.aux, _, res.best_iteration = self._best
            res.reason = (f"{reason}; the result is the best iterate ("
                          + ("the start" if res.best_iteration == 0 else
                             f"iteration {res.best_iteration}") + ")")

    # ----------------------------------------------------------------- step
    def step(self, iterations=1, seconds=None, defer_local=False):
        """Run up to ``iterations`` more iterations (and at most ``seconds`` of wall time,
        checked after each); returns the number run. Nothing happens once :attr:`done`.

        With ``defer_local`` (no Anderson), the last iteration ends after its global step:
        :attr:`x` holds the new positions at once, and that iterate's local step, objective
        and stopping tests run at the start of the next call (or in :meth:`result`), which
        needs them anyway. An interactive caller shows new positions one local step sooner.
        """
        t0 = time.perf_counter()
        ran = 0
        self._finish_pending()
        while ran < iterations and not self.done:
            last = ran + 1 >= iterations or (seconds is not None and
                                            time.perf_counter() - t0 >= seconds)
            x_new = self._global_half()
            ran += 1
            if x_new is None:
                break
            if defer_local and last and self.accelerate is None:
                self._pending = x_new
                break
            self._local_half(x_new)
            if seconds is not None and time.perf_counter() - t0 >= seconds:
                break
        if not self.done:
            self.res.reason = ""  # result() words it
        return ran

    def _finish_pending(self):
        if self._pending is not None:
            x_new, self._pending = self._pending, None
            self._local_half(x_new)

    def _global_half(self):
        """The global step (and Anderson's combination); ``None`` when it stopped."""
        res, x, aux = self.res, self.res.x, self.res.aux
        k = res.iterations
        g = self.global_(aux)
        if not np.all(np.isfinite(g)):
            res.iterations = k + 1
            self._stop("non-finite", f"iterate became non-finite at iteration {k + 1}")
            return None
        self._move = _largest_move(g, x, self.scale)
        if self.accelerate != "anderson":
            res.x = g
            res.iterations = k + 1
            return g
        E = self.E
        f = g - x
        if self._prev_f is not None:
            self._hist_f.append(f - self._prev_f)
            self._hist_g.append(g - self._prev_g)
            if len(self._hist_f) > self.window:
                self._hist_f.pop(0)
                self._hist_g.pop(0)
        self._prev_f, self._prev_g = f, g
        xa = _anderson_combine(x, g, self._hist_f, self._hist_g) if self._hist_f else g
        aux_a = self.local(xa)
        Ea = self.energy(xa, aux_a)
        if self._hist_f and not (Ea <= E):
            # safeguard: take the plain step and restart the history
            xa, self._hist_f, self._hist_g, self._prev_f, self._prev_g = g, [], [], None, None
            aux_a = self.local(xa)
            Ea = self.energy(xa, aux_a)
        elif self._hist_f:
            res.accepted += 1
        self._move = _largest_move(xa, x, self.scale)
        res.x = xa
        self._known = (aux_a, Ea)
        res.iterations = k + 1
        return xa

    def _local_half(self, x_new):
        """The local step of the new iterate, its objective and the stopping tests."""
        res, E = self.res, self.E
        k = res.iterations - 1
        if self._known is not None:
            (aux_new, E_new), self._known = self._known, None
        else:
            aux_new = self.local(x_new)
            E_new = self.energy(x_new, aux_new)
        rel = abs(E_new - E) / max(abs(E), 1e-300) if np.isfinite(E) else np.inf
        grew = np.isfinite(E) and E_new > E + self.increase_rtol * max(abs(E), 1e-300)
        move = self._move
        prev_move = res.moves[-1] if res.moves else None
        res.aux, self.E = aux_new, E_new
        if E_new < self._best[2]:  # NaN compares False
            self._best = (x_new, aux_new, E_new, k + 1)
        res.energies.append(float(E_new))
        res.moves.append(move)
        if self.monitor is not None:
            res.monitors.append(self.monitor(x_new, aux_new))
        if self.callback is not None:
            self.callback(k, x_new, E_new)
        if not np.isfinite(E_new):
            return self._stop("non-finite", f"energy became non-finite at iteration {k + 1}")
        # the first step leaves the caller's starting point, which need not lie on the
        # method's path; growth is judged from the first iterate on
        if self.stop_on_increase and grew and k > 0:
            return self._stop("diverging", f"energy increased at iteration {k + 1} ({E:.6g} -> {E_new:.6g}): "
                                     "the iteration is not minimising the ARAP energy")
        if self.criterion == "energy":
            if rel <= self.tol:
                return self._stop("energy", f"relative energy change {rel:.3g} <= tol {self.tol:g} "
                                        f"at iteration {k + 1}")
        else:
            if move <= self.tol:
                return self._stop("moves", f"largest move {move:.3g} <= tol {self.tol:g} (of the "
                                        f"diagonal) at iteration {k + 1}")
            if k > 0 and move > self.max_move:
                return self._stop("diverging", f"diverging: the largest move was {move:.3g} (of the "
                                         f"diagonal; limit {self.max_move:g}) at iteration {k + 1}")
            self._grew = self._grew + 1 if (prev_move is not None and move > prev_move) else 0
            if self._grew >= self.grow_limit:
                first = res.moves[-self.grow_limit - 1]
                return self._stop("diverging", f"diverging: the largest move grew for {self._grew} "
                                         f"iterations in a row ({first:.3g} -> {move:.3g} of the "
                                         f"diagonal) at iteration {k + 1}")

    def run(self, iterations) -> LoopResult:
        """Run to ``iterations`` in all (or until stopped) and return the result;
        ``ValueError`` for a negative count."""
        iterations = check_iterations(iterations)
        if iterations == 0 and self.res.iterations == 0:
            self.done = True
            self.res.reason, self.res.stop = "no iterations requested", "none"
            return self.res
        self.step(max(0, int(iterations) - self.res.iterations))
        return self.result()


def check_iterations(iterations, what="iterations") -> int:
    """``iterations`` as an int ≥ 0; ``ValueError`` naming ``what`` otherwise (a negative
    count is a mistake, not "none")."""
    if isinstance(iterations, (bool, np.bool_)) or not isinstance(iterations, (int, np.integer, float, np.floating)) \
            or not float(iterations).is_integer() or iterations < 0:
        raise ValueError(f"{what} must be an integer >= 0, got {iterations!r}")
    return int(iterations)


def local_global(x0, local, global_, energy, *, iterations=100, tol=0.0, accelerate=None,
                 window=5, monitor=None, stop_on_increase=False, increase_rtol=1e-10,
                 callback=None, criterion="energy", scale=1.0) -> LoopResult:
    """Run local/global iterations from ``x0`` (see :class:`LocalGlobal` for the parameters;
    ``iterations`` is the maximum number of global steps).

    Examples
    --------
    The map ``x ↦ (x + 1) / 2`` (local: pass ``x`` on; global: halve the distance to 1),
    objective ``(x − 1)²``, stopped when a move falls below 1e-3:

    >>> import numpy as np
    >>> out = local_global(np.zeros(1), lambda x: x, lambda x: (x + 1) / 2,
    ...                    lambda x, aux: float((x[0] - 1) ** 2), iterations=50, tol=1e-3,
    ...                    criterion="moves")
    >>> out.iterations, out.converged, round(float(out.x[0]), 4)
    (10, True, 0.999)
    """
    check_iterations(iterations)
    return LocalGlobal(x0, local, global_, energy, tol=tol, criterion=criterion, scale=scale,
                       accelerate=accelerate, window=window, monitor=monitor,
                       stop_on_increase=stop_on_increase, increase_rtol=increase_rtol,
                       callback=callback).run(iterations)
