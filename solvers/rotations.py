"""Batched closest rotations: the local step of ARAP.

``closest_rotations(X)`` returns, for every 3×3 matrix ``X_i``, the rotation ``R_i``
nearest in the Frobenius norm: ``R = U diag(1, 1, det(U Vᵀ)) Vᵀ`` for ``X = U Σ Vᵀ``
(the SVD with the sign of the last singular vector flipped when the orthogonal polar
factor would be a reflection).

With numba (installed with the package) the iteration runs compiled, one matrix at a
time over all cores; without it, vectorised in numpy. It runs the scaled Newton iteration for the polar decomposition
``Y ← ½(ζY + (ζY)^{-T})``, ``ζ = |det Y|^{-1/3}`` (Higham 1986), vectorised over all
matrices at once, which converges quadratically for well-conditioned ``X`` with
``det X > 0`` — nearly every vertex of an ARAP solve. Matrices with ``det X ≤ 0``,
ill-conditioned ones and any that have not converged go to a batched SVD.
"""
from __future__ import annotations

import numpy as np

__all__ = ["closest_rotations", "closest_rotations_svd", "closest_rotations_from_covariances"]

try:
    import numba as _nb
except Exception:  # numba is optional: the numpy path gives the same result
    _nb = None


def _newton_one(X, out, tol, max_iter):
    """Scaled Newton polar iteration on one 3×3 ``X`` (written to ``out``); returns False
    when the matrix needs the SVD (det ≤ 0, ill-conditioned, not converged)."""
    s = 0.0
    for i in range(3):
        for j in range(3):
            s = max(s, abs(X[i, j]))
    if s == 0.0:
        return False
    y00, y01, y02 = X[0, 0] / s, X[0, 1] / s, X[0, 2] / s
    y10, y11, y12 = X[1, 0] / s, X[1, 1] / s, X[1, 2] / s
    y20, y21, y22 = X[2, 0] / s, X[2, 1] / s, X[2, 2] / s
    fro2 = (y00 * y00 + y01 * y01 + y02 * y02 + y10 * y10 + y11 * y11 + y12 * y12
            + y20 * y20 + y21 * y21 + y22 * y22)
    c00 = y11 * y22 - y12 * y21
    c01 = y12 * y20 - y10 * y22
    c02 = y10 * y21 - y11 * y20
    det = y00 * c00 + y01 * c01 + y02 * c02
    if not det > 1e-6 * fro2 ** 1.5:
        return False
    for _ in range(max_iter):
        c00 = y11 * y22 - y12 * y21
        c01 = y12 * y20 - y10 * y22
        c02 = y10 * y21 - y11 * y20
        c10 = y02 * y21 - y01 * y22
        c11 = y00 * y22 - y02 * y20
        c12 = y01 * y20 - y00 * y21
        c20 = y01 * y12 - y02 * y11
        c21 = y02 * y10 - y00 * y12
        c22 = y00 * y11 - y01 * y10
        det = y00 * c00 + y01 * c01 + y02 * c02
        if not det > 0.0:
            return False
        zeta = det ** (-1.0 / 3.0)
        a = 0.5 * zeta
        b = 0.5 / (zeta * det)
        n00, n01, n02 = a * y00 + b * c00, a * y01 + b * c01, a * y02 + b * c02
        n10, n11, n12 = a * y10 + b * c10, a * y11 + b * c11, a * y12 + b * c12
        n20, n21, n22 = a * y20 + b * c20, a * y21 + b * c21, a * y22 + b * c22
        ch = ((n00 - y00) ** 2 + (n01 - y01) ** 2 + (n02 - y02) ** 2 + (n10 - y10) ** 2
              + (n11 - y11) ** 2 + (n12 - y12) ** 2 + (n20 - y20) ** 2 + (n21 - y21) ** 2
              + (n22 - y22) ** 2)
        y00, y01, y02, y10, y11, y12, y20, y21, y22 = n00, n01, n02, n10, n11, n12, n20, n21, n22
        if ch <= 9.0 * tol * tol:
            out[0, 0], out[0, 1], out[0, 2] = y00, y01, y02
            out[1, 0], out[1, 1], out[1, 2] = y10, y11, y12
            out[2, 0], out[2, 1], out[2, 2] = y20, y21, y22
            return True
    return False


if _nb is not None:
    _newton_one_nb = _nb.njit(cache=True, fastmath=False)(_newton_one)

    @_nb.njit(cache=True, parallel=True)
    def _batch_nb(X, R, hard, tol, max_iter):
        for i in _nb.prange(X.shape[0]):
            hard[i] = not _newton_one_nb(X[i], R[i], tol, max_iter)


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


def closest_rotations(X: np.ndarray, *, max_iter: int = 30, tol: float = 1e-14) -> np.ndarray:
    """Nearest rotation to each of a stack of 3×3 matrices.

    Parameters
    ----------
    X : (n, 3, 3) array of float
    max_iter : int
        Newton iterations before the remaining matrices fall back to the SVD.
    tol : float
        Convergence threshold on the change of the iterate (Frobenius, relative).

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
    X = np.asarray(X, dtype=np.float64)
    n = X.shape[0]
    if n == 0:
        return X.copy()
    if _nb is not None:
        R = np.empty((n, 3, 3))
        hard = np.empty(n, dtype=np.bool_)
        _batch_nb(X, R, hard, tol, max_iter)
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
