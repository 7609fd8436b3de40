"""Batched closest rotations: the local step of ARAP.

``closest_rotations(X)`` returns, for every 3×3 matrix ``X_i``, the rotation ``R_i``
nearest in the Frobenius norm: ``R = U diag(1, 1, det(U Vᵀ)) Vᵀ`` for ``X = U Σ Vᵀ``
(the SVD with the sign of the last singular vector flipped when the orthogonal polar
factor would be a reflection).

With numba (installed with the package) each matrix is fitted compiled, one at a time
(:mod:`solvers.rotation_kernels`): first Horn's quaternion method (the top eigenvector of a
4×4 symmetric matrix, its eigenvalue by Newton's method on the characteristic polynomial;
3× faster than the polar iteration on ARAP covariances and well conditioned for the flat,
rank-2 covariances of smooth surfaces); matrices whose top eigenvalue is not well separated
take the scaled Newton iteration for the polar decomposition ``Y ← ½(ζY + (ζY)^{-T})``,
``ζ = |det Y|^{-1/3}`` (Higham 1986), and those with ``det X ≤ 0`` or ill conditioned a
Jacobi fit of the two leading singular vectors; only matrices of rank ≤ 1 go to a batched
SVD. Without numba, the polar iteration runs vectorised in numpy over all matrices at once
(the same results to rounding).
"""
from __future__ import annotations

import numpy as np

__all__ = ["closest_rotations", "closest_rotations_svd"]

from .rotation_kernels import NUMBA as _nb, rotation_one

if _nb is not None:
    # Small batches serial: 0.3 ms for 2.6k matrices on one thread, 7.9 ms with numba's
    # thread pool on a loaded 2-core machine (measured). Large ones (PARALLEL_MIN and up)
    # in parallel; a separate function, since numba's disk cache keys code by name.
    @_nb.njit(cache=True)
    def _batch_nb(X, R, hard, tol, max_iter, quaternion):
        for i in range(X.shape[0]):
            hard[i] = not rotation_one(X[i], R[i], tol, max_iter, quaternion)

    @_nb.njit(cache=True, parallel=True)
    def _batch_nb_parallel(X, R, hard, tol, max_iter, quaternion):
        for i in _nb.prange(X.shape[0]):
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


def _det(a):
    return (a[0, 0] * (a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1])
            - a[0, 1] * (a[1, 0] * a[2, 2] - a[1, 2] * a[2, 0])
            + a[0, 2] * (a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]))


def _cofactor(a):
    # cof(a) = det(a) a^{-T}
    c = np.empty_like(a)
    c[0, 0] = a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1]
    c[0, 1] = a[1, 2] * a[2, 0] - a[1, 0] * a[2, 2]
    c[0, 2] = a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]
    c[1, 0] = a[0, 2] * a[2, 1] - a[0, 1] * a[2, 2]
    c[1, 1] = a[0, 0] * a[2, 2] - a[0, 2] * a[2, 0]
    c[1, 2] = a[0, 1] * a[2, 0] - a[0, 0] * a[2, 1]
    c[2, 0] = a[0, 1] * a[1, 2] - a[0, 2] * a[1, 1]
    c[2, 1] = a[0, 2] * a[1, 0] - a[0, 0] * a[1, 2]
    c[2, 2] = a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]
    return c


#: the first method tried on each matrix (module docstring)
METHODS = ("quaternion", "polar")


def closest_rotations(X: np.ndarray, *, max_iter: int = 30, tol: float = 1e-14,
                      method: str = "quaternion") -> np.ndarray:
    """Nearest rotation to each of a stack of 3×3 matrices.

    Parameters
    ----------
    X : (n, 3, 3) array of float
    max_iter : int
        Newton iterations before the remaining matrices fall back to the SVD.
    tol : float
        Convergence threshold on the change of the iterate (Frobenius, relative).
    method : {"quaternion", "polar"}
        The first method tried on each matrix with numba: Horn's quaternion (default) or the
        scaled polar Newton iteration (the former default, kept for comparison); the
        results agree to rounding. Without numba the polar iteration runs in numpy.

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
    if _nb is not None:
        R = np.empty((n, 3, 3))
        hard = np.empty(n, dtype=np.bool_)
        (_batch_nb_parallel if n >= PARALLEL_MIN else _batch_nb)(X, R, hard, tol, max_iter,
                                                                      method == "quaternion")
        idx = np.flatnonzero(hard)
        if idx.size:
            R[idx] = closest_rotations_svd(X[idx])
        return R
    return _closest_rotations_numpy(X, max_iter=max_iter, tol=tol)


def _closest_rotations_numpy(X, *, max_iter=30, tol=1e-14):
    n = X.shape[0]
    scale = np.abs(X).reshape(n, 9).max(axis=1)
    scale[scale == 0] = 1.0
    Y = np.ascontiguousarray((X / scale[:, None, None]).transpose(1, 2, 0))  # (3, 3, n)
    det = _det(Y)
    fro2 = np.einsum("ijn,ijn->n", Y, Y)
    # det ≤ 0 needs the reflection fix; a tiny det relative to |Y|³ means slow Newton.
    hard = ~(det > 1e-6 * fro2 ** 1.5)
    easy = np.flatnonzero(~hard)
    Z = Y[:, :, easy] if easy.size < n else Y
    converged = False
    for _ in range(max_iter):
        d = _det(Z)
        zeta = np.abs(d) ** (-1.0 / 3.0)
        # Y_new = ½(ζ Y + ζ^{-1} Y^{-T}) with Y^{-T} = cof(Y)/det(Y)
        Zn = _cofactor(Z)
        Zn /= zeta * d
        Zn += zeta * Z
        Zn *= 0.5
        diff = Zn - Z
        change2 = np.einsum("ijn,ijn->n", diff, diff)
        Z = Zn
        if change2.max() <= (3.0 * tol) ** 2:
            converged = True
            break
    if not converged:
        bad = change2 > (3.0 * tol) ** 2
        hard[easy[bad]] = True
    if easy.size < n:
        Y[:, :, easy] = Z
    else:
        Y = Z
    R = np.ascontiguousarray(Y.transpose(2, 0, 1))
    idx = np.flatnonzero(hard)
    if idx.size:
        R[idx] = closest_rotations_svd(X[idx])
    return R
