"""The linear baselines: naive (bi-)Laplacian editing and gradient (Poisson) editing of
the displacement field (paper §4; NOTES.md §2).

Both minimise, for every coordinate of the displacement ``f = U − V`` separately,

    Σ_i w_i (f(p_i) − d_i)² + γ fᵀ Q f,     d = targets − V_H,

with ``Q = L M⁻¹ L`` (naive Laplacian editing, ∫(Δf)²) or ``Q = A = −L`` (gradient
editing, ∫|∇f|²). ``γ = 0`` means hard constraints ``f_H = d``, whose solution is libigl's
``V + igl.harmonic(V, F, b, bc − V_b, k)`` with ``k = 2`` and ``k = 1``.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from solvers.cholesky import cholesky

from ..cache import array_key, memo
from ..handles import check_handles, check_weights
from ..validate import check_gamma

__all__ = ["naive_laplacian", "gradient_editing", "energy_matrix"]


def energy_matrix(mesh, kind: str) -> sp.csc_matrix:
    """The (n, n) quadratic form ``Q``: ``"bilaplacian"`` → ``L M⁻¹ L``, ``"gradient"`` → ``A``."""
    if kind == "gradient":
        return mesh.A
    if kind == "bilaplacian":
        return memo(mesh, ("Q_bilaplacian",),
                    lambda: (mesh.L @ sp.diags(1.0 / mesh.mass) @ mesh.L).tocsc())
    raise ValueError(f"unknown energy {kind!r}; expected 'gradient' or 'bilaplacian'")


def _edit(mesh, kind, handles, targets, gamma, weights):
    """The edited positions ``V + f``; with hard constraints the handles are exactly their
    targets (``V_H + (C − V_H)`` can differ from ``C`` in the last bit)."""
    H, C = check_handles(mesh, handles, targets)
    gamma = check_gamma(gamma)
    U = mesh.V + _solve(mesh, kind, H, C, gamma, weights)
    if gamma == 0.0:
        U[H] = C
    return U


def _solve(mesh, kind, H, C, gamma, weights):
    gamma = check_gamma(gamma)
    w = check_weights(weights, H.size)
    mesh.require_pinned(H, "linear editing")
    Q = energy_matrix(mesh, kind)
    D = C - mesh.V[H]
    n = mesh.n
    if gamma == 0.0:
        free = np.setdiff1d(np.arange(n), H)
        f = np.zeros((n, 3))
        f[H] = D
        if free.size:
            fac = memo(mesh, (f"linear_hard_{kind}", array_key(H)),
                       lambda: cholesky(Q[free][:, free]))
            f[free] = fac(-(Q[free][:, H] @ D))
        return f
    # (Sᵀ diag(w) S + γ Q) f = Sᵀ diag(w) D
    def make():
        P = sp.csc_matrix((w, (H, H)), shape=(n, n))
        return cholesky((P + gamma * Q).tocsc())
    fac = memo(mesh, (f"linear_soft_{kind}", gamma, array_key(H, w)), make)
    rhs = np.zeros((n, 3))
    rhs[H] = w[:, None] * D
    return fac(rhs)


def naive_laplacian(mesh, handles, targets, gamma: float = 0.0, weights=None) -> np.ndarray:
    """Naive Laplacian editing: bi-Laplacian editing of the displacement (paper §4,
    ``L = Δ²``; NOTES.md §2).

    Parameters
    ----------
    mesh : Mesh
    handles : (l,) array_like of int
        Handle vertex indices.
    targets : (l, 3) array_like of float
        Handle target positions.
    gamma : float, default 0
        Regularisation weight γ ≥ 0; 0 means hard constraints.
    weights : (l,) array_like of float, optional
        Handle weights ``w_i > 0`` of the soft constraints (ignored when γ = 0).

    Returns
    -------
    U : (n, 3) float64 array of deformed positions.

    Examples
    --------
    >>> import numpy as np, arap_gle
    >>> mesh = arap_gle.shapes.icosphere(2)
    >>> south, north = mesh.V[:, 2].argmin(), mesh.V[:, 2].argmax()
    >>> U = arap_gle.naive_laplacian(mesh, [south, north], mesh.V[[south, north]] + [[0, 0, 0], [0, 0, 1]])
    >>> bool(np.allclose(U[north], mesh.V[north] + [0, 0, 1]))
    True
    """
    return _edit(mesh, "bilaplacian", handles, targets, gamma, weights)


def gradient_editing(mesh, handles, targets, gamma: float = 0.0, weights=None) -> np.ndarray:
    """Gradient (Poisson) editing of the displacement: the same as
    :func:`naive_laplacian` with the Dirichlet energy ``fᵀ A f`` (paper §4, ``L = Δ``).

    Parameters and return value as :func:`naive_laplacian`.
    """
    return _edit(mesh, "gradient", handles, targets, gamma, weights)
