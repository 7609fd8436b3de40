"""The pencil ``(A, M)`` with a diagonal ``M = D`` in standard form
``A~ = D^-1/2 A D^-1/2`` (``A phi = lam M phi``  <=>  ``A~ psi = lam psi``, ``psi = D^1/2 phi``)."""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

__all__ = ["diag_of", "scaled", "norm_est", "spmm"]


def diag_of(M):
    """Diagonal of M if M is diagonal, else None."""
    d = M.diagonal()
    off = M - sp.diags(d, format="csc")
    off.eliminate_zeros()
    return d if off.nnz == 0 else None


def scaled(A, d):
    """A~ = D^{-1/2} A D^{-1/2} (symmetrised, csc) and s = d^{-1/2}."""
    s = 1.0 / np.sqrt(d)
    S = sp.diags(s, format="csc")
    At = (S @ A @ S).tocsc()
    At = ((At + At.T) * 0.5).tocsc()
    At.sum_duplicates()
    At.sort_indices()
    return At, s


def norm_est(At):
    """Gershgorin bound >= ||A~||_2 (A~ symmetric)."""
    if At.nnz == 0:
        return 0.0
    return float(np.asarray(abs(At).sum(axis=0)).max())


def spmm(S, X):
    """S @ X for sparse S and a dense block X (scipy's kernels are several
    times faster on C-ordered blocks)."""
    return S @ np.ascontiguousarray(X)
