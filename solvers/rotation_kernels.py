"""Scalar kernels of the batched closest-rotation fit (:mod:`solvers.rotations`): one 3×3
matrix at a time, scalars only (no allocation inside numba's parallel loops), compiled with
numba (a dependency)."""
from __future__ import annotations

import numba
import numpy as np

#: relative gap below which the quaternion method hands a matrix to the polar iteration
#: (measured on 20,000 Gaussian matrices: 1.3% handed over, the rest within 5.7e-14 of the SVD)
QUAT_GAP = 0.1


@numba.njit(cache=True, inline="always")
def _det3(a00, a01, a02, a10, a11, a12, a20, a21, a22):
    return (a00 * (a11 * a22 - a12 * a21) - a01 * (a10 * a22 - a12 * a20)
            + a02 * (a10 * a21 - a11 * a20))


@numba.njit(cache=True)
def _quat_one(X, out):
    """Nearest rotation to one 3×3 ``X`` by Horn's quaternion method (written to ``out``).

    ``tr(RᵀX) = qᵀ N q`` for the unit quaternion ``q`` of ``R`` and a symmetric traceless
    4×4 ``N`` made of ``X``'s entries (Horn 1987); the best rotation is the eigenvector of
    ``N``'s largest eigenvalue ``λ = σ₁ + σ₂ + sign(det X) σ₃``, found by Newton's method
    on the characteristic polynomial ``λ⁴ − 2‖X‖²λ² − 8 det(X) λ + det N`` from above
    (``√3 ‖X‖_F ≥ λ``; the polynomial is convex there, so the iterates decrease
    monotonically to λ — the "QCP" scheme of Theobald 2005) and the largest column of
    ``adj(N − λI) = Π(λᵢ − λ) q qᵀ``. Reflections need no special case (only proper
    rotations are parametrised) and flat neighbourhoods (rank-2 ``X``) are well conditioned
    here, unlike for the polar Newton iteration. Returns False when the gap
    ``2(σ₂ + sign σ₃)`` below λ is under ``GAP·λ`` (the vector's error grows as 1/gap²):
    those matrices go to the polar iteration."""
    x00, x01, x02 = X[0, 0], X[0, 1], X[0, 2]
    x10, x11, x12 = X[1, 0], X[1, 1], X[1, 2]
    x20, x21, x22 = X[2, 0], X[2, 1], X[2, 2]
    s = max(abs(x00), abs(x01), abs(x02), abs(x10), abs(x11), abs(x12), abs(x20), abs(x21), abs(x22))
    if not s > 0.0:
        return False
    x00, x01, x02 = x00 / s, x01 / s, x02 / s  # scaled: no overflow in the quartic
    x10, x11, x12 = x10 / s, x11 / s, x12 / s
    x20, x21, x22 = x20 / s, x21 / s, x22 / s
    # N = [[a, e, f, g], [e, b, h, i], [f, h, c, j], [g, i, j, d]]: qᵀNq = tr(R(q)ᵀ X)
    a = x00 + x11 + x22
    b = x00 - x11 - x22
    c = -x00 + x11 - x22
    d = -x00 - x11 + x22
    e = x21 - x12
    f = x02 - x20
    g = x10 - x01
    h = x01 + x10
    i = x02 + x20
    j = x12 + x21
    fro2 = (x00 * x00 + x01 * x01 + x02 * x02 + x10 * x10 + x11 * x11 + x12 * x12
            + x20 * x20 + x21 * x21 + x22 * x22)
    c2 = -2.0 * fro2
    c1 = -8.0 * _det3(x00, x01, x02, x10, x11, x12, x20, x21, x22)
    # det N by Laplace expansion along the first two rows (products of 2×2 minors)
    m01, m02, m03 = a * b - e * e, a * h - f * e, a * i - g * e
    m12, m13, m23 = e * h - f * b, e * i - g * b, f * i - g * h
    n01, n02, n03 = f * i - h * g, f * j - c * g, f * d - j * g
    n12, n13, n23 = h * j - c * i, h * d - j * i, c * d - j * j
    c0 = m01 * n23 - m02 * n13 + m03 * n12 + m12 * n03 - m13 * n02 + m23 * n01
    lam = np.sqrt(3.0 * fro2)
    for _ in range(50):
        l2 = lam * lam
        p = (l2 + c2) * l2 + c1 * lam + c0
        dp = (4.0 * l2 + 2.0 * c2) * lam + c1
        if not dp > 0.0:
            return False
        step = p / dp
        lam -= step
        # quadratic convergence: after a step below 1e-8·λ the error is ~1e-16·λ (and the
        # refinement below corrects the rotation to first order anyway)
        if abs(step) <= 1e-8 * lam:
            break
    A, B, Cc, D = a - lam, b - lam, c - lam, d - lam
    # the diagonal of adj(N − λI): its principal 3×3 minors
    d0 = _det3(B, h, i, h, Cc, j, i, j, D)
    d1 = _det3(A, f, g, f, Cc, j, g, j, D)
    d2 = _det3(A, e, g, e, B, i, g, i, D)
    d3 = _det3(A, e, f, e, B, h, f, h, Cc)
    a0, a1, a2, a3 = abs(d0), abs(d1), abs(d2), abs(d3)
    if a0 >= a1 and a0 >= a2 and a0 >= a3:
        big = a0
        q0 = d0
        q1 = -_det3(e, h, i, f, Cc, j, g, j, D)
        q2 = _det3(e, B, i, f, h, j, g, i, D)
        q3 = -_det3(e, B, h, f, h, Cc, g, i, j)
    elif a1 >= a2 and a1 >= a3:
        big = a1
        q0 = -_det3(e, f, g, h, Cc, j, i, j, D)
        q1 = d1
        q2 = -_det3(A, e, g, f, h, j, g, i, D)
        q3 = _det3(A, e, f, f, h, Cc, g, i, j)
    elif a2 >= a3:
        big = a2
        q0 = _det3(e, f, g, B, h, i, i, j, D)
        q1 = -_det3(A, f, g, e, h, i, g, j, D)
        q2 = d2
        q3 = -_det3(A, e, f, e, B, h, g, i, j)
    else:
        big = a3
        q0 = -_det3(e, f, g, B, h, i, h, Cc, j)
        q1 = _det3(A, f, g, e, h, i, f, Cc, j)
        q2 = -_det3(A, e, g, e, B, i, f, h, j)
        q3 = d3
    nq2 = q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3
    # column k of the adjugate is Π q_k q and its diagonal entry Π q_k²: nq2/big = |Π|, and
    # |Π| ≥ 4·GAP·λ³ bounds the smallest gap below by GAP·λ/4 (the other two are ≤ 4λ)
    if not (big > 0.0 and nq2 > 4.0 * QUAT_GAP * lam * lam * lam * big):
        return False
    nq = np.sqrt(nq2)
    w, x, y, z = q0 / nq, q1 / nq, q2 / nq, q3 / nq
    r00 = w * w + x * x - y * y - z * z
    r01 = 2.0 * (x * y - w * z)
    r02 = 2.0 * (x * z + w * y)
    r10 = 2.0 * (x * y + w * z)
    r11 = w * w - x * x + y * y - z * z
    r12 = 2.0 * (y * z - w * x)
    r20 = 2.0 * (x * z - w * y)
    r21 = 2.0 * (y * z + w * x)
    r22 = w * w - x * x - y * y + z * z
    # One Newton step on the optimality condition "RᵀX symmetric": the eigenvector's error
    # grows as 1/gap², the refined rotation's as 1/gap (that of the SVD). With R exp([ω])
    # optimal and P = sym(RᵀX): [ω]P + P[ω] = [(tr P·I − P) ω] = skew part of RᵀX.
    y00 = r00 * x00 + r10 * x10 + r20 * x20
    y01 = r00 * x01 + r10 * x11 + r20 * x21
    y02 = r00 * x02 + r10 * x12 + r20 * x22
    y10 = r01 * x00 + r11 * x10 + r21 * x20
    y11 = r01 * x01 + r11 * x11 + r21 * x21
    y12 = r01 * x02 + r11 * x12 + r21 * x22
    y20 = r02 * x00 + r12 * x10 + r22 * x20
    y21 = r02 * x01 + r12 * x11 + r22 * x21
    y22 = r02 * x02 + r12 * x12 + r22 * x22
    s0, s1, s2 = y21 - y12, y02 - y20, y10 - y01  # vee(Y − Yᵀ)
    t = y00 + y11 + y22
    p01, p02, p12 = 0.5 * (y01 + y10), 0.5 * (y02 + y20), 0.5 * (y12 + y21)
    m00, m11, m22 = t - y00, t - y11, t - y22
    c00 = m11 * m22 - p12 * p12
    c01 = p02 * p12 + p01 * m22
    c02 = p01 * p12 + p02 * m11
    c11 = m00 * m22 - p02 * p02
    c12 = m00 * p12 + p01 * p02
    c22 = m00 * m11 - p01 * p01
    dm = m00 * c00 - p01 * c01 - p02 * c02
    if dm > 0.0:
        o0 = (c00 * s0 + c01 * s1 + c02 * s2) / dm
        o1 = (c01 * s0 + c11 * s1 + c12 * s2) / dm
        o2 = (c02 * s0 + c12 * s1 + c22 * s2) / dm
        # R (I + [ω]): ω is of the size of the rounding, so I + [ω] is a rotation to ~|ω|²
        r00, r01, r02 = r00 + r01 * o2 - r02 * o1, r01 + r02 * o0 - r00 * o2, r02 + r00 * o1 - r01 * o0
        r10, r11, r12 = r10 + r11 * o2 - r12 * o1, r11 + r12 * o0 - r10 * o2, r12 + r10 * o1 - r11 * o0
        r20, r21, r22 = r20 + r21 * o2 - r22 * o1, r21 + r22 * o0 - r20 * o2, r22 + r20 * o1 - r21 * o0
    out[0, 0], out[0, 1], out[0, 2] = r00, r01, r02
    out[1, 0], out[1, 1], out[1, 2] = r10, r11, r12
    out[2, 0], out[2, 1], out[2, 2] = r20, r21, r22
    return True


@numba.njit(cache=True)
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


@numba.njit(cache=True)
def _jacobi_cs(app, aqq, apq):
    theta = (aqq - app) / (2.0 * apq)
    t = (1.0 if theta >= 0 else -1.0) / (abs(theta) + np.sqrt(theta * theta + 1.0))
    c = 1.0 / np.sqrt(t * t + 1.0)
    return c, t * c, t


@numba.njit(cache=True)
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


@numba.njit(cache=True)
def rotation_one(X, out, tol, max_iter, quaternion=True):
    """Nearest rotation to one 3×3 ``X``: quaternion (unless ``quaternion`` is False), else
    polar Newton, else the Jacobi fit; False when only the SVD can decide (rank ≤ 1)."""
    if quaternion and _quat_one(X, out):
        return True
    if _newton_one(X, out, tol, max_iter):
        return True
    return _top2_one(X, out)
