"""Input validation and result checks of :func:`solvers.eigen.smallest_eigenpairs`."""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .pencil import spmm

__all__ = ["ZERO_TOL", "as_csc", "check_inputs", "snap_and_check", "residuals_scaled"]

# |lam| <= ZERO_TOL * ||M^-1/2 A M^-1/2|| is returned as exactly 0.0
ZERO_TOL = 1e-12


def as_csc(X, name):
    """``X`` (sparse or dense, square) as a float64 CSC matrix without duplicates or zeros;
    never ``X`` itself (the caller's matrix keeps its pattern)."""
    if sp.issparse(X):
        # a copy: sum_duplicates / eliminate_zeros work in place, and a CSC input would
        # otherwise share its arrays with the result. Dropping the caller's explicit zeros
        # changed an ROI's A under the scatter positions computed for its pattern, and the
        # next scatter wrote past the end of A.data (heap corruption, an abort later).
        X = sp.csc_matrix(X, dtype=np.float64, copy=True)
    else:
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 2:
            raise ValueError(f"{name} must be a 2-D matrix, got shape {X.shape}")
        X = sp.csc_matrix(X)
    if X.shape[0] != X.shape[1]:
        raise ValueError(f"{name} must be square, got shape {X.shape}")
    X.sum_duplicates()
    X.eliminate_zeros()
    return X


def check_inputs(A, M, r):
    """``(A, M, n, r)`` validated: same square shape, ``1 <= r <= n``, finite, symmetric."""
    A = as_csc(A, "A")
    M = as_csc(M, "M")
    n = A.shape[0]
    if M.shape != A.shape:
        raise ValueError(f"A and M must have the same shape, got {A.shape} and {M.shape}")
    if isinstance(r, (bool, np.bool_)) or int(r) != r:
        raise ValueError(f"r must be an integer, got {r!r}")
    r = int(r)
    if r < 1:
        raise ValueError(f"r must be >= 1, got r={r}")
    if r > n:
        raise ValueError(f"r={r} eigenpairs requested but the matrices are only {n}x{n} (need r <= n)")
    if not (np.all(np.isfinite(A.data)) and np.all(np.isfinite(M.data))):
        raise ValueError("A and M must have finite entries")
    amax = abs(A).max() if A.nnz else 0.0
    asym = abs(A - A.T).max() if A.nnz else 0.0
    if asym > 1e-10 * max(amax, np.finfo(float).tiny):
        raise ValueError(f"A must be symmetric (max |A - A^T| = {asym:.3e}, max |A| = {amax:.3e})")
    mmax = abs(M).max() if M.nnz else 0.0
    msym = abs(M - M.T).max() if M.nnz else 0.0
    if msym > 1e-12 * max(mmax, np.finfo(float).tiny):
        raise ValueError(f"M must be symmetric (max |M - M^T| = {msym:.3e})")
    return A, M, n, r


def snap_and_check(lam, normA, what):
    """Eigenvalues within ``ZERO_TOL ||A~||`` of 0 set to exactly 0; ``ValueError`` if one
    is clearly negative (``A`` not positive semidefinite)."""
    zt = ZERO_TOL * max(normA, np.finfo(float).tiny)
    if lam.size and lam[0] < -max(1e3 * zt, 1e-9 * normA):
        raise ValueError(
            f"A is not positive semidefinite: {what} found the eigenvalue {lam[0]:.6e} "
            f"(||M^-1/2 A M^-1/2|| ~ {normA:.3e})")
    lam = lam.copy()
    lam[np.abs(lam) <= zt] = 0.0
    # tiny negatives above the PSD threshold are roundoff: clamp them to 0
    lam[lam < 0.0] = 0.0
    return lam


def residuals_scaled(At, lam, Psi, normA):
    """||A~ psi - lam psi|| / (||A~|| ||psi||) for every column."""
    R = spmm(At, Psi) - Psi * lam[None, :]
    den = max(normA, np.finfo(float).tiny) * np.maximum(np.linalg.norm(Psi, axis=0), np.finfo(float).tiny)
    return np.linalg.norm(R, axis=0) / den
