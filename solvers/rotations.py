"""Batched closest rotations: the local step of ARAP.

``closest_rotations(X)`` returns, for every 3×3 matrix ``X_i``, the rotation ``R_i``
nearest in the Frobenius norm: ``R = U diag(1, 1, det(U Vᵀ)) Vᵀ`` for ``X = U Σ Vᵀ``
(the SVD with the sign of the last singular vector flipped when the orthogonal polar
factor would be a reflection).

With numba (installed with the package) the iteration runs compiled, one matrix at a
time; without it, vectorised in numpy. It runs the scaled Newton iteration for the polar decomposition
``Y ← ½(ζY + (ζY)^{-T})``, ``ζ = |det Y|^{-1/3}`` (Higham 1986), vectorised over all
matrices at once, which converges quadratically for well-conditioned ``X`` with
``det X > 0`` — nearly every vertex of an ARAP solve. Matrices with ``det X ≤ 0``,
ill-conditioned ones and any that have not converged take a Jacobi fit of the two leading
singular vectors (exact for rank-2 matrices, i.e. flat neighbourhoods); only matrices of
rank ≤ 1 go to a batched SVD.
"""
from __future__ import annotations

import numpy as np

__all__ = ["closest_rotations", "closest_rotations_svd"]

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


def _jacobi_cs(app, aqq, apq):
    theta = (aqq - app) / (2.0 * apq)
    t = (1.0 if theta >= 0 else -1.0) / (abs(theta) + np.sqrt(theta * theta + 1.0))
    c = 1.0 / np.sqrt(t * t + 1.0)
    return c, t * c, t


def _top2_one(X, out):
    """Nearest rotation from the two leading right singular vectors (Jacobi on XᵀX):
    ``R = u₁v₁ᵀ + u₂v₂ᵀ + (u₁×u₂)(v₁×v₂)ᵀ``, which equals ``U diag(1, 1, det UVᵀ) Vᵀ`` and
    is well defined for rank-2 ``X`` (flat neighbourhoods) and for det X < 0. Returns
    False when the second singular value vanishes too (then the SVD decides).
    Scalars only: no allocation inside the parallel loop."""
    x00, x01, x02 = X[0, 0], X[0, 1], X[0, 2]
    x10, x11, x12 = X[1, 0], X[1, 1], X[1, 2]
    x20, x21, x22 = X[2, 0], X[2, 1], X[2, 2]
    b00 = x00 * x00 + x10 * x10 + x20 * x20
    b11 = x01 * x01 + x11 * x11 + x21 * x21
    b22 = x02 * x02 + x12 * x12 + x22 * x22
    b01 = x00 * x01 + x10 * x11 + x20 * x21
    b02 = x00 * x02 + x10 * x12 + x20 * x22
    b12 = x01 * x02 + x11 * x12 + x21 * x22
    v00, v01, v02, v10, v11, v12, v20, v21, v22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
    for _ in range(30):
        off = b01 * b01 + b02 * b02 + b12 * b12
        if off <= 1e-32 * (b00 * b00 + b11 * b11 + b22 * b22):
            break
        if b01 != 0.0:  # (p, q, r) = (0, 1, 2)
            c, s, t = _jacobi_cs(b00, b11, b01)
            b00, b11, b01 = b00 - t * b01, b11 + t * b01, 0.0
            b02, b12 = c * b02 - s * b12, s * b02 + c * b12
            v00, v01 = c * v00 - s * v01, s * v00 + c * v01
            v10, v11 = c * v10 - s * v11, s * v10 + c * v11
            v20, v21 = c * v20 - s * v21, s * v20 + c * v21
        if b02 != 0.0:  # (0, 2, 1)
            c, s, t = _jacobi_cs(b00, b22, b02)
            b00, b22, b02 = b00 - t * b02, b22 + t * b02, 0.0
            b01, b12 = c * b01 - s * b12, s * b01 + c * b12
            v00, v02 = c * v00 - s * v02, s * v00 + c * v02
            v10, v12 = c * v10 - s * v12, s * v10 + c * v12
            v20, v22 = c * v20 - s * v22, s * v20 + c * v22
        if b12 != 0.0:  # (1, 2, 0)
            c, s, t = _jacobi_cs(b11, b22, b12)
            b11, b22, b12 = b11 - t * b12, b22 + t * b12, 0.0
            b01, b02 = c * b01 - s * b02, s * b01 + c * b02
            v01, v02 = c * v01 - s * v02, s * v01 + c * v02
            v11, v12 = c * v11 - s * v12, s * v11 + c * v12
            v21, v22 = c * v21 - s * v22, s * v21 + c * v22
    # the two largest eigenvalues of XᵀX and their vectors
    if b00 >= b11 and b00 >= b22:
        l1, p0, p1, p2 = b00, v00, v10, v20
        if b11 >= b22:
            l2, q0, q1, q2 = b11, v01, v11, v21
        else:
            l2, q0, q1, q2 = b22, v02, v12, v22
    elif b11 >= b22:
        l1, p0, p1, p2 = b11, v01, v11, v21
        if b00 >= b22:
            l2, q0, q1, q2 = b00, v00, v10, v20
        else:
            l2, q0, q1, q2 = b22, v02, v12, v22
    else:
        l1, p0, p1, p2 = b22, v02, v12, v22
        if b00 >= b11:
            l2, q0, q1, q2 = b00, v00, v10, v20
        else:
            l2, q0, q1, q2 = b11, v01, v11, v21
    if not (l1 > 0.0 and l2 > 1e-20 * l1):
        return False
    d = p0 * q0 + p1 * q1 + p2 * q2
    q0, q1, q2 = q0 - d * p0, q1 - d * p1, q2 - d * p2
    nq = np.sqrt(q0 * q0 + q1 * q1 + q2 * q2)
    q0, q1, q2 = q0 / nq, q1 / nq, q2 / nq
    a0 = x00 * p0 + x01 * p1 + x02 * p2
    a1 = x10 * p0 + x11 * p1 + x12 * p2
    a2 = x20 * p0 + x21 * p1 + x22 * p2
    na = np.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    a0, a1, a2 = a0 / na, a1 / na, a2 / na
    e0 = x00 * q0 + x01 * q1 + x02 * q2
    e1 = x10 * q0 + x11 * q1 + x12 * q2
    e2 = x20 * q0 + x21 * q1 + x22 * q2
    d = a0 * e0 + a1 * e1 + a2 * e2
    e0, e1, e2 = e0 - d * a0, e1 - d * a1, e2 - d * a2
    ne = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
    if not ne > 0.0:
        return False
    e0, e1, e2 = e0 / ne, e1 / ne, e2 / ne
    # u3 = u1 × u2, v3 = v1 × v2
    f0, f1, f2 = a1 * e2 - a2 * e1, a2 * e0 - a0 * e2, a0 * e1 - a1 * e0
    g0, g1, g2 = p1 * q2 - p2 * q1, p2 * q0 - p0 * q2, p0 * q1 - p1 * q0
    out[0, 0] = a0 * p0 + e0 * q0 + f0 * g0
    out[0, 1] = a0 * p1 + e0 * q1 + f0 * g1
    out[0, 2] = a0 * p2 + e0 * q2 + f0 * g2
    out[1, 0] = a1 * p0 + e1 * q0 + f1 * g0
    out[1, 1] = a1 * p1 + e1 * q1 + f1 * g1
    out[1, 2] = a1 * p2 + e1 * q2 + f1 * g2
    out[2, 0] = a2 * p0 + e2 * q0 + f2 * g0
    out[2, 1] = a2 * p1 + e2 * q1 + f2 * g1
    out[2, 2] = a2 * p2 + e2 * q2 + f2 * g2
    return True


if _nb is not None:
    _newton_one_nb = _nb.njit(cache=True)(_newton_one)
    _jacobi_cs = _nb.njit(cache=True)(_jacobi_cs)
    _top2_one_nb = _nb.njit(cache=True)(_top2_one)

    # Small batches serial: 0.3 ms for 2.6k matrices on one thread, 7.9 ms with numba's
    # thread pool on a loaded 2-core machine (measured). Large ones (PARALLEL_MIN and up)
    # in parallel; a separate function, since numba's disk cache keys code by name.
    @_nb.njit(cache=True)
    def _batch_nb(X, R, hard, tol, max_iter):
        for i in range(X.shape[0]):
            ok = _newton_one_nb(X[i], R[i], tol, max_iter)
            if not ok:
                ok = _top2_one_nb(X[i], R[i])
            hard[i] = not ok

    @_nb.njit(cache=True, parallel=True)
    def _batch_nb_parallel(X, R, hard, tol, max_iter):
        for i in _nb.prange(X.shape[0]):
            ok = _newton_one_nb(X[i], R[i], tol, max_iter)
            if not ok:
                ok = _top2_one_nb(X[i], R[i])
            hard[i] = not ok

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
        (_batch_nb_parallel if n >= PARALLEL_MIN else _batch_nb)(X, R, hard, tol, max_iter)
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
