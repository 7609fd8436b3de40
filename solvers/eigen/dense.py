"""The dense path: LAPACK ``eigh`` of the whole pencil, and the size it refuses."""
from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from .checks import residuals_scaled, snap_and_check
from .pencil import norm_est, scaled

__all__ = ["DENSE_MAX_N", "DENSE_LIMIT_N", "check_dense_memory", "dense_eigenpairs"]

#: ``method="auto"`` takes the dense path up to this n
DENSE_MAX_N = 2000

#: largest n the dense path accepts (3 dense n×n float64 arrays: about 2.4 GiB)
DENSE_LIMIT_N = 10_000


def check_dense_memory(n, r):
    """``ValueError`` when the dense path would need more than :data:`DENSE_LIMIT_N` allows."""
    if n > DENSE_LIMIT_N:
        # a dense n×n pencil needs about 3·8·n² bytes: refuse before running out of memory
        raise ValueError(
            f"{r} eigenpairs of a {n}-vertex pencil would need the dense solver "
            f"({3 * 8 * n * n / 2**30:.1f} GiB); ask for r <= n/3 = {n // 3} "
            f"(the banded solver) or use a smaller mesh")


def dense_eigenpairs(A, M, d, r, tol):
    """The ``r`` smallest pairs of ``A phi = lam M phi`` by dense ``eigh``; ``d`` the
    diagonal of ``M`` (standard form, ``subset_by_index``) or ``None`` (generalised
    ``eigh`` of the consistent mass matrix). Residuals checked against ``tol``."""
    n = A.shape[0]
    if d is not None:
        At, s = scaled(A, d)
        normA = norm_est(At)
        Ad = At.toarray()
        Ad = 0.5 * (Ad + Ad.T)
        if r < n:
            lam, Psi = sla.eigh(Ad, subset_by_index=[0, r - 1], driver="evr")
        else:  # "evd" computes every pair and takes no subset
            lam, Psi = sla.eigh(Ad, driver="evd")
        lam = np.asarray(lam, dtype=np.float64)
        res = residuals_scaled(At, lam, Psi, normA)
        Phi = Psi * s[:, None]
    else:
        Ad = A.toarray()
        Ad = 0.5 * (Ad + Ad.T)
        Md = M.toarray()
        Md = 0.5 * (Md + Md.T)
        try:
            lam, Phi = sla.eigh(Ad, Md, subset_by_index=[0, r - 1])
        except np.linalg.LinAlgError as e:
            raise ValueError(f"M must be symmetric positive definite ({e})") from None
        mdiag = np.diag(Md)
        normA = float(np.abs(Ad).sum(axis=0).max() / max(mdiag.min(), np.finfo(float).tiny))
        R = Ad @ Phi - (Md @ Phi) * lam[None, :]
        res = np.linalg.norm(R, axis=0) / (
            max(float(np.abs(Ad).sum(axis=0).max()), np.finfo(float).tiny) * np.linalg.norm(Phi, axis=0))
    if not np.all(np.isfinite(lam)) or np.max(res, initial=0.0) > max(tol, 1e-11):
        raise RuntimeError(f"dense eigh failed: max relative residual {np.max(res):.3e} > tol={tol:.1e}")
    lam = snap_and_check(lam, normA, "dense eigh")
    return lam, Phi
