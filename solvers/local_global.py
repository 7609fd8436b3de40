"""The generic local/global loop, with optional Anderson acceleration.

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
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["local_global", "LoopResult"]


@dataclass
class LoopResult:
    x: np.ndarray
    aux: object
    energies: list = field(default_factory=list)
    monitors: list = field(default_factory=list)
    iterations: int = 0
    converged: bool = False
    reason: str = ""
    accepted: int = 0  # accelerated steps kept


def _anderson_combine(x, g, hist_f, hist_g):
    f = g - x
    if not hist_f:
        return g
    dF = np.stack([a.ravel() for a in hist_f], axis=1)
    dG = np.stack([a.ravel() for a in hist_g], axis=1)
    theta, *_ = np.linalg.lstsq(dF, f.ravel(), rcond=1e-10)
    return (g.ravel() - dG @ theta).reshape(g.shape)


def local_global(x0, local, global_, energy, *, iterations=100, tol=0.0, accelerate=None,
                 window=5, monitor=None, stop_on_increase=False, increase_rtol=1e-10,
                 callback=None) -> LoopResult:
    """Run local/global iterations from ``x0``.

    Parameters
    ----------
    x0 : ndarray
        Starting iterate.
    local, global_, energy : callables (module docstring).
    iterations : int
        Maximum number of global steps.
    tol : float
        Stop when the relative energy change ``|E_k − E_{k−1}| / max(|E_{k−1}|, tiny)`` is at
        most ``tol`` (``converged = True``); 0 runs all iterations.
    accelerate : None or "anderson"
    window : int
        Anderson history length ``m``.
    monitor : callable(x, aux) -> object, optional
        A value recorded after every iteration (e.g. the ARAP energy and handle residual).
    stop_on_increase : bool
        Stop with ``converged = False`` as soon as the energy grows by more than
        ``increase_rtol`` relative between two iterates (for fixed-point maps that minimise
        no single energy); the step away from ``x0`` itself is not judged.
    callback : callable(k, x, E), optional

    Returns
    -------
    LoopResult
    """
    if accelerate not in (None, "none", "anderson"):
        raise ValueError(f"unknown acceleration {accelerate!r}; expected None or 'anderson'")
    x = x0
    aux = local(x)
    E = energy(x, aux)
    res = LoopResult(x=x, aux=aux)
    hist_f, hist_g = [], []
    prev_f = prev_g = None
    res.reason = (f"iteration limit ({iterations}) reached" if tol > 0 else
                  f"ran the requested {iterations} iterations (tol = 0: no convergence test)")
    for k in range(iterations):
        g = global_(aux)
        if accelerate == "anderson":
            if not np.all(np.isfinite(g)):
                res.iterations = k + 1
                res.converged, res.reason = False, f"iterate became non-finite at iteration {k + 1}"
                break
            f = g - x
            if prev_f is not None:
                hist_f.append(f - prev_f)
                hist_g.append(g - prev_g)
                if len(hist_f) > window:
                    hist_f.pop(0)
                    hist_g.pop(0)
            prev_f, prev_g = f, g
            xa = _anderson_combine(x, g, hist_f, hist_g) if hist_f else g
            aux_a = local(xa)
            Ea = energy(xa, aux_a)
            if hist_f and not (Ea <= E):
                # safeguard: take the plain step and restart the history
                xa, hist_f, hist_g, prev_f, prev_g = g, [], [], None, None
                aux_a = local(xa)
                Ea = energy(xa, aux_a)
            elif hist_f:
                res.accepted += 1
            x_new, aux_new, E_new = xa, aux_a, Ea
        else:
            x_new = g
            if not np.all(np.isfinite(x_new)):
                res.iterations = k + 1
                res.converged, res.reason = False, f"iterate became non-finite at iteration {k + 1}"
                break
            aux_new = local(x_new)
            E_new = energy(x_new, aux_new)
        rel = abs(E_new - E) / max(abs(E), 1e-300)
        grew = E_new > E + increase_rtol * max(abs(E), 1e-300)
        E_prev = E
        x, aux, E = x_new, aux_new, E_new
        res.energies.append(float(E))
        if monitor is not None:
            res.monitors.append(monitor(x, aux))
        res.iterations = k + 1
        if callback is not None:
            callback(k, x, E)
        if not np.isfinite(E):
            res.converged, res.reason = False, f"energy became non-finite at iteration {k + 1}"
            break
        # the first step leaves the caller's starting point, which need not lie on the
        # method's path; growth is judged from the first iterate on
        if stop_on_increase and grew and k > 0:
            res.converged = False
            res.reason = (f"energy increased at iteration {k + 1} "
                          f"({E_prev:.6g} -> {E:.6g}): "
                          "the iteration is not minimising the ARAP energy")
            break
        if rel <= tol:
            res.converged = True
            res.reason = f"relative energy change {rel:.3g} <= tol {tol:g} at iteration {k + 1}"
            break
    else:
        if iterations == 0:
            res.reason = "no iterations requested"
    res.x, res.aux = x, aux
    return res
