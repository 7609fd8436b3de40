"""Batched closest rotations: the local step of ARAP.

``closest_rotations(X)`` returns, for every 3×3 matrix ``X_i``, the rotation ``R_i``
nearest in the Frobenius norm: ``R = U diag(1, 1, det(U Vᵀ)) Vᵀ`` for ``X = U Σ Vᵀ``
(the SVD with the sign of the last singular vector flipped when the orthogonal polar
factor would be a reflection).

Each matrix is fitted by compiled code (numba), one at a time
(:mod:`solvers.rotation_kernels`): first Horn's quaternion method (the top eigenvector of a
4×4 symmetric matrix, its eigenvalue by Newton's method on the characteristic polynomial;
3× faster than the polar iteration on ARAP covariances and well conditioned for the flat,
rank-2 covariances of smooth surfaces); matrices whose top eigenvalue is not well separated
take the scaled Newton iteration for the polar decomposition ``Y ← ½(ζY + (ζY)^{-T})``,
``ζ = |det Y|^{-1/3}`` (Higham 1986), and those with ``det X ≤ 0`` or ill conditioned a
Jacobi fit of the two leading singular vectors; only matrices of rank ≤ 1 go to a batched
SVD.
"""
from __future__ import annotations

import numba
import numpy as np

from .rotation_kernels import rotation_one

__all__ = ["closest_rotations", "closest_rotations_svd", "closest_rotations_2d"]


# Small batches serial: waking numba's thread pool costs more than the fit on a loaded
# machine (docs/results/arap.md, "Thresholds in the code"); large ones (PARALLEL_MIN and
# up) in parallel, a separate function since numba's disk cache keys code by name.
@numba.njit(cache=True)
def _batch_nb(X, R, hard, tol, max_iter, quaternion):
    for i in range(X.shape[0]):
        hard[i] = not rotation_one(X[i], R[i], tol, max_iter, quaternion)


@numba.njit(cache=True, parallel=True)
def _batch_nb_parallel(X, R, hard, tol, max_iter, quaternion):
    for i in numba.prange(X.shape[0]):
        hard[i] = not rotation_one(X[i], R[i], tol, max_iter, quaternion)


#: batches of at least this many matrices use all cores
PARALLEL_MIN = 20_000


def closest_rotations_svd(X: np.ndarray) -> np.ndarray:
    """Reference implementation by batched SVD; ``X`` (n, 3, 3) → (n, 3, 3)."""
    X = np.asarray(X, dtype=np.float64)
    U, _, Vt = np.linalg.svd(X)
    d = np.sign(np.linalg.det(U @ Vt))
    d[d == 0] = 1.0
    U = U.copy()
    U[:, :, 2] *= d[:, None]
    return U @ Vt


#: the first method tried on each matrix (module docstring)
METHODS = ("quaternion", "polar")


def closest_rotations(X: np.ndarray, *, max_iter: int = 30, tol: float = 1e-14,
                      method: str = "quaternion") -> np.ndarray:
    """Nearest rotation to each of a stack of 3×3 matrices.

    Parameters
    ----------
    X : (n, 3, 3) array of float
    max_iter : int
        Polar Newton iterations before a matrix goes on to the Jacobi fit (then the SVD).
    tol : float
        Convergence threshold on the change of the iterate (Frobenius, relative).
    method : {"quaternion", "polar"}
        The first method tried on each matrix: Horn's quaternion (default) or the scaled
        polar Newton iteration (the former default, kept for comparison); the results agree
        to rounding.

    Returns
    -------
    R : (n, 3, 3) array of float, rotations (``RᵀR = I``, ``det R = +1``).

    Examples
    --------
    >>> import numpy as np
    >>> c, s = np.cos(0.3), np.sin(0.3)
    >>> Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    >>> X = (Rz @ np.diag([2.0, 1.0, 0.5]))[None]
    >>> np.allclose(closest_rotations(X)[0], Rz)
    True
    """
    if method not in METHODS:
        raise ValueError(f"unknown rotation method {method!r}; expected one of {METHODS}")
    X = np.asarray(X, dtype=np.float64)
    n = X.shape[0]
    if n == 0:
        return X.copy()
    R = np.empty((n, 3, 3))
    hard = np.empty(n, dtype=np.bool_)
    (_batch_nb_parallel if n >= PARALLEL_MIN else _batch_nb)(X, R, hard, tol, max_iter,
                                                                  method == "quaternion")
    idx = np.flatnonzero(hard)
    if idx.size:
        R[idx] = closest_rotations_svd(X[idx])
    return R


# ----------------------------------------------------------------- planar (2 x 2) rotations
def closest_rotations_2d(X: np.ndarray) -> np.ndarray:
    """Nearest 2×2 rotation to each of a stack of 2×2 matrices (the local step of planar ARAP).

    For ``X = [[a, b], [c, d]]`` the rotation by ``θ`` maximises ``tr(R(θ)ᵀ X) = (a + d) cos θ
    + (c − b) sin θ``, so ``θ = atan2(c − b, a + d)``: the orthogonal polar factor of ``X`` with
    the reflection case resolved as libigl's ``fit_rotations_planar`` does (the last singular
    vector flipped), in closed form. A zero matrix gives the identity.

    Parameters
    ----------
    X : (n, 2, 2) array of float

    Returns
    -------
    R : (n, 2, 2) array of float, ``RᵀR = I``, ``det R = +1``.

    Examples
    --------
    >>> import numpy as np
    >>> c, s = np.cos(0.3), np.sin(0.3)
    >>> Q = np.array([[c, -s], [s, c]])
    >>> bool(np.allclose(closest_rotations_2d((Q @ np.diag([2.0, 0.5]))[None])[0], Q))
    True
    """
    X = np.asarray(X, dtype=np.float64)
    if X.ndim != 3 or X.shape[1:] != (2, 2):
        raise ValueError(f"X must have shape (n, 2, 2), got {X.shape}")
    c, s = X[:, 0, 0] + X[:, 1, 1], X[:, 1, 0] - X[:, 0, 1]
    h = np.hypot(c, s)
    zero = h == 0
    h[zero] = 1.0
    c, s = np.where(zero, 1.0, c / h), s / h
    R = np.empty_like(X)
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1] = c, -s, s, c
    return R
