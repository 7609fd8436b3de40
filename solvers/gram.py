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
- :func:`row_grams`: both at once, per slab of rows on a pool of threads (the region
  set-up's two Gram matrices with no |S| × k temporary).
- :func:`rows_cross`: the Gram rows of a function supported on a few rows against blocks
  that may be row-scaled (a region's functions against ``ψ∘F``), gathered per slab.
"""
from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numba
import numpy as np
import scipy.sparse as sp
from scipy.linalg.blas import dsyrk

from .threads import single_threaded_blas

__all__ = ["gram_sym", "weighted_rows", "row_grams", "rows_cross"]

#: rows per slab (the same as solvers.subspace.GRAM_SLAB: fixed, so that the sums do not
#: depend on the thread count)
SLAB = 8192

_POOL = max(1, min(4, os.cpu_count() or 1))


def _syrk(a) -> np.ndarray:
    """The upper triangle of ``a aᵀ`` (``a`` (k, m)) by BLAS ``syrk``; zeros when ``a`` has no
    rows or columns (BLAS refuses a leading dimension of 0 and prints to stderr)."""
    if a.shape[0] == 0 or a.shape[1] == 0:
        return np.zeros((a.shape[0], a.shape[0]))
    return dsyrk(1.0, a, trans=0, lower=0)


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
        return _syrk(Xa.T)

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


# parallel and serial versions are separate functions (numba's disk cache keys compiled code
# by the function's name); the serial one releases the GIL for the slabs of row_grams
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


@numba.njit(nogil=True, cache=True)
def _weighted_rows_serial(indptr, indices, data, rows, w, F, out, col):
    kb = F.shape[1]
    for r in range(rows.size):
        i = rows[r]
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            a = data[p] * w[j]
            for c in range(kb):
                out[r, col + c] += a * np.float64(F[j, c])


def _csr_arrays(A):
    return (np.asarray(A.indptr, dtype=np.int64), np.asarray(A.indices, dtype=np.int64),
            np.asarray(A.data, dtype=np.float64))


def weighted_rows(A, rows, w, blocks, out=None, parallel=True, arrays=None) -> np.ndarray:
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
    indptr, indices, data = _csr_arrays(A) if arrays is None else arrays
    kernel = _weighted_rows if parallel else _weighted_rows_serial
    col = 0
    for b in blocks:
        kernel(indptr, indices, data, rows, w, b, out, col)
        col += b.shape[1]
    return out


#: rows per slab of :func:`row_grams` (fixed: the sums do not depend on the thread count;
#: small enough that a slab's three temporaries stay a few MB at a few hundred columns)
ROW_SLAB = 2048


def row_grams(A, rows, u, w, d, blocks):
    """The two Gram matrices of a handle set's region set-up over the rows ``rows``:

        Gc = Σ_{i ∈ rows} u_i F_iᵀ (A diag(w) F)_i        (k, k), not symmetric
        Wc = Σ_{i ∈ rows} d_i F_iᵀ F_i                    (k, k), symmetric

    for ``F = [F_1 | F_2 | …]`` (the blocks, n × k_j, float64 or float32, any layout),
    ``A`` CSR (n, n) and per-row weights ``u``, ``d`` (|rows|,; ``d`` ≥ 0) and ``w`` (n,).

    Per slab of :data:`ROW_SLAB` rows, on a pool of threads: the slab's rows of ``F``
    gathered (float64), ``(A diag(w) F)`` of those rows with their neighbours' rows read in
    place, one ``gemm`` and one ``syrk``; the slabs' sums are added in slab order, so the
    result does not depend on the thread count, and no |rows| × k temporary is made.

    Examples
    --------
    >>> import scipy.sparse as sp
    >>> A = sp.random(8, 8, density=0.4, random_state=1, format="csr")
    >>> F, r = np.arange(16.0).reshape(8, 2), np.array([0, 3, 5])
    >>> u, w, d = np.array([1.0, 2.0, 0.5]), np.linspace(0, 1, 8), np.array([1.0, 0.0, 3.0])
    >>> Gc, Wc = row_grams(A, r, u, w, d, [F])
    >>> bool(np.allclose(Gc, (u[:, None] * F[r]).T @ (A @ (w[:, None] * F))[r]))
    True
    >>> bool(np.allclose(Wc, F[r].T @ (d[:, None] * F[r])))
    True
    """
    rows = np.ascontiguousarray(rows, dtype=np.int64)
    u, d = np.asarray(u, dtype=np.float64), np.asarray(d, dtype=np.float64)
    w = np.ascontiguousarray(w, dtype=np.float64)
    if u.shape != rows.shape or d.shape != rows.shape or np.any(d < 0):
        raise ValueError(f"row weights of shapes {u.shape}, {d.shape} (d ≥ 0); expected {rows.shape}")
    k = sum(b.shape[1] for b in blocks)
    arrays = _csr_arrays(A)
    sd = np.sqrt(d)

    def part(a):
        r = rows[a:a + ROW_SLAB]
        Z = weighted_rows(A, r, w, blocks, parallel=False, arrays=arrays)
        X = np.empty((r.size, k))
        c = 0
        for b in blocks:
            X[:, c:c + b.shape[1]] = b[r]
            c += b.shape[1]
        X *= sd[a:a + ROW_SLAB, None]
        Wp = _syrk(X.T)
        # u F = (u / √d) (√d F) where d > 0; rows with d = 0 scaled afresh
        dz = sd[a:a + ROW_SLAB] > 0
        if dz.all():
            X *= (u[a:a + ROW_SLAB] / sd[a:a + ROW_SLAB])[:, None]
        else:
            c = 0
            for b in blocks:
                X[:, c:c + b.shape[1]] = b[r]
                c += b.shape[1]
            X *= u[a:a + ROW_SLAB, None]
        return X.T @ Z, Wp

    with single_threaded_blas():
        if rows.size <= ROW_SLAB:
            parts = [part(0)] if rows.size else [(np.zeros((k, k)), np.zeros((k, k)))]
        else:
            with ThreadPoolExecutor(max_workers=_POOL) as ex:
                parts = list(ex.map(part, range(0, rows.size, ROW_SLAB)))
    Gc = np.array(parts[0][0], dtype=np.float64)
    Wc = np.array(parts[0][1], dtype=np.float64)
    for g, wp in parts[1:]:
        Gc += g
        Wc += wp
    up = np.triu(Wc)
    return Gc, up + np.triu(up, 1).T



def rows_cross(blocks, scales, rows, Y) -> np.ndarray:
    """(Σ k_j, m) float64 ``Σ_{i ∈ rows} (s_j ∘ F_j)_iᵀ Y_i`` stacked over the blocks: the
    Gram rows of a function supported on ``rows`` (``Y`` (|rows|, m): its ``[A X | M X]``
    there) against blocks ``F_j`` (n, k_j; dense in any layout, or sparse) whose rows are scaled by
    ``s_j`` (n,) or not (``None``).

    Per slab of :data:`ROW_SLAB` rows: the slab's rows of every block gathered (scaled) into
    one (slab, Σ k_j) buffer, one ``gemm``; slabs on a pool of one-thread BLAS calls,
    summed in slab order (the same sums for any thread count), and no |rows| × Σ k_j copy.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> F, E, s = rng.random((9, 3)), rng.random((9, 2)), rng.random(9)
    >>> r, Y = np.array([1, 4, 7]), rng.random((3, 2))
    >>> ref = np.hstack([s[:, None] * F, E])[r].T @ Y
    >>> bool(np.allclose(rows_cross([F, E], [s, None], r, Y), ref))
    True
    """
    rows = np.ascontiguousarray(rows, dtype=np.int64)
    Y = np.asarray(Y, dtype=np.float64)
    if Y.shape[0] != rows.size or len(scales) != len(blocks):
        raise ValueError(f"Y of shape {Y.shape} for {rows.size} rows, {len(scales)} scales for "
                         f"{len(blocks)} blocks")
    k = sum(b.shape[1] for b in blocks)

    def part(a):
        r = rows[a:a + ROW_SLAB]
        X = np.empty((r.size, k))
        c = 0
        for b, s in zip(blocks, scales):
            w = b.shape[1]
            X[:, c:c + w] = b[r].toarray() if sp.issparse(b) else b[r]
            if s is not None:
                X[:, c:c + w] *= s[r][:, None]
            c += w
        return X.T @ Y[a:a + ROW_SLAB]

    with single_threaded_blas():
        if rows.size <= ROW_SLAB:
            return part(0) if rows.size else np.zeros((k, Y.shape[1]))
        with ThreadPoolExecutor(max_workers=_POOL) as ex:
            parts = list(ex.map(part, range(0, rows.size, ROW_SLAB)))
    out = np.array(parts[0], dtype=np.float64)
    for p in parts[1:]:
        out += p
    return out
