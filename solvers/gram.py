"""Gram matrices over a subset of rows: the set-up of a handle set with handle regions.

A new handle set with regions needs ``Fᵀ D F`` (diagonal ``D``) and ``Fᵀ Z`` with
``Z = (A w F)_S`` over the rows ``S`` near the regions (``arap_gle.methods.subspace``,
``SubspaceBuilder._weighted_gram``): tens of thousands of rows of a few hundred columns.

- :func:`gram_sym`: ``Xᵀ diag(d) X`` with BLAS ``syrk`` (half the products of a ``gemm``) on
  slabs of :data:`~solvers.subspace.GRAM_SLAB` rows, one BLAS thread each, summed in slab
  order: the same sums for any number of threads (as :func:`solvers.subspace.gram_cross`).
- :func:`weighted_rows`: ``(A diag(w) F)_S`` for rows ``S`` of a CSR matrix and a dense
  ``F`` read in place (no gathered copy of the neighbours' rows, no ``A[S][:, U]``), on
  every core: scipy's CSR × dense product is single-threaded.
"""
from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numba
import numpy as np
from scipy.linalg.blas import dsyrk

from .threads import single_threaded_blas

__all__ = ["gram_sym", "weighted_rows"]

#: rows per slab (the same as solvers.subspace.GRAM_SLAB: fixed, so that the sums do not
#: depend on the thread count)
SLAB = 8192

_POOL = max(1, min(4, os.cpu_count() or 1))


def gram_sym(X, d=None) -> np.ndarray:
    """(k, k) float64 ``Xᵀ diag(d) X`` for ``X`` (n, k) and weights ``d`` (n,) ≥ 0 (``None``:
    ones), symmetric.

    ``syrk`` of ``√d · X`` per slab of :data:`SLAB` rows (each upcast to float64 and scaled
    in its own copy: no n × k temporary), slabs on a pool of one-thread BLAS calls and
    summed in slab order, so that the result does not depend on the thread count.

    Examples
    --------
    >>> X = np.arange(12.0).reshape(4, 3)
    >>> bool(np.allclose(gram_sym(X, np.array([1.0, 2.0, 0.0, 1.0])),
    ...                  X.T @ (np.array([1.0, 2.0, 0.0, 1.0])[:, None] * X)))
    True
    """
    n, k = X.shape
    if d is not None:
        d = np.asarray(d, dtype=np.float64)
        if d.shape != (n,) or np.any(d < 0):
            raise ValueError(f"weights of shape {d.shape} (all ≥ 0 needed); expected ({n},)")
        s = np.sqrt(d)

    def part(a):
        Xa = np.array(X[a:a + SLAB], dtype=np.float64, order="C")
        if d is not None:
            Xa *= s[a:a + SLAB, None]
        # Xaᵀ Xa from the transposed view (k × rows, Fortran order: no copy); upper triangle
        return dsyrk(1.0, Xa.T, trans=0, lower=0)

    with single_threaded_blas():
        if n <= SLAB:
            parts = [part(0)] if n else [np.zeros((k, k))]
        else:
            with ThreadPoolExecutor(max_workers=_POOL) as ex:
                parts = list(ex.map(part, range(0, n, SLAB)))
    out = np.array(parts[0], dtype=np.float64)
    for p in parts[1:]:
        out += p
    up = np.triu(out)
    return up + np.triu(up, 1).T


@numba.njit(parallel=True, cache=True)
def _weighted_rows(indptr, indices, data, rows, w, F, out, col):
    kb = F.shape[1]
    for r in numba.prange(rows.size):
        i = rows[r]
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            a = data[p] * w[j]
            for c in range(kb):
                out[r, col + c] += a * np.float64(F[j, c])


def weighted_rows(A, rows, w, blocks, out=None) -> np.ndarray:
    """(|rows|, Σ k_j) float64 ``(A diag(w) [F_1 | F_2 | …])_rows``: the rows ``rows`` of
    the product of a CSR matrix ``A`` (n, n) with the blocks ``F_j`` (n, k_j; float64 or
    float32, any layout) weighted per row by ``w`` (n,). Each block's rows are read where
    they are (a row's neighbours in place), the rows in parallel; every output entry is
    summed in ``A``'s column order, so the result does not depend on the thread count.

    Examples
    --------
    >>> import scipy.sparse as sp
    >>> A = sp.random(6, 6, density=0.5, random_state=0, format="csr")
    >>> F, w, r = np.arange(12.0).reshape(6, 2), np.linspace(0, 1, 6), np.array([4, 1])
    >>> bool(np.allclose(weighted_rows(A, r, w, [F]), (A @ (w[:, None] * F))[r]))
    True
    """
    rows = np.ascontiguousarray(rows, dtype=np.int64)
    w = np.ascontiguousarray(w, dtype=np.float64)
    k = sum(b.shape[1] for b in blocks)
    if out is None:
        out = np.zeros((rows.size, k))
    else:
        out[...] = 0.0
    indptr = np.asarray(A.indptr, dtype=np.int64)
    indices = np.asarray(A.indices, dtype=np.int64)
    data = np.asarray(A.data, dtype=np.float64)
    col = 0
    for b in blocks:
        _weighted_rows(indptr, indices, data, rows, w, b, out, col)
        col += b.shape[1]
    return out
