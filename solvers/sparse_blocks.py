"""Products of subspace blocks that may be sparse (:mod:`solvers.subspace`).

A block of the subspace ``x = x0 + B c`` is a dense (n, k) array or a **sparse** one
(``scipy.sparse``, kept as one CSR matrix for all its functions): functions supported on a
small part of the mesh, e.g. the localised heat frame of a handle set
(:class:`arap_gle.kernels.localized.LocalWaveletKernel`), whose ``r`` functions at 164k
vertices have ~3.4·10^5 nonzeros against ``n·r`` = 5.4·10^7 entries dense. Every product
the subspace step makes with a block goes through this module:

- ``Bᵀ Y`` (:func:`tmatmul`: the right-hand side's projection, every iteration),
- ``B c`` (:func:`matmul`: the expansion, every iteration),
- ``B_H`` (:func:`rows`: the constraint rows),
- ``Fᵀ Y`` (:func:`cross`: the Gram cross terms ``Fᵀ A X``, ``Fᵀ M X`` of two blocks, once
  per handle set, and the rows of an enrichment).

A sparse block costs O(nnz) per product instead of O(n·k), and nothing n × k is formed
from it (its Gram terms with another sparse block are a sparse-sparse product; with a
dense block only the rows where the sparse one is nonzero are read). scipy's CSR products
are single-threaded, which at these sizes (a few 10^5 nonzeros, m = 3 columns: ~1 ms) is
far below the dense blocks' cost, so no threaded kernel is used. Dense blocks go to the
same functions as before (:func:`solvers.dense.tall_tmatmul`, :func:`tall_matmul`, and
``solvers.subspace.gram_cross`` for two dense blocks): their results do not change by a bit.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .dense import tall_matmul, tall_tmatmul

__all__ = ["is_sparse", "as_sparse_block", "dense_columns", "rows", "tmatmul", "matmul",
           "cross", "gram_rhs", "weighted"]


def is_sparse(b) -> bool:
    """Whether the block ``b`` is a sparse matrix."""
    return sp.issparse(b)


def as_sparse_block(B) -> sp.csr_matrix:
    """(n, k) float64 CSR copy of ``B`` (dense or sparse) without explicit zeros: the one
    matrix a sparse block is stored as (rows, ``B c`` and ``Bᵀ Y`` all read it).

    >>> as_sparse_block(np.array([[0.0, 1.0], [2.0, 0.0]])).nnz
    2
    """
    S = sp.csr_matrix(B, dtype=np.float64, copy=True)
    S.eliminate_zeros()
    S.sort_indices()
    return S


def dense_columns(blocks) -> int:
    """Columns of the dense blocks among ``blocks`` (what sets the dense products'
    threading)."""
    return int(sum(b.shape[1] for b in blocks if not sp.issparse(b)))


def rows(b, H) -> np.ndarray:
    """(l, k) float64 rows ``b[H]`` of a dense or sparse block."""
    if sp.issparse(b):
        return sp.csr_matrix(b)[H].toarray()
    return np.asarray(b[H], dtype=np.float64)


def tmatmul(b, Y, parallel=None) -> np.ndarray:
    """(k, m) float64 ``bᵀ Y`` for a block ``b`` (n, k) and a dense ``Y`` (n, m)
    (:func:`solvers.dense.tall_tmatmul` for a dense block: one pass, float64 sums).

    >>> B = np.arange(6.0).reshape(3, 2); Y = np.ones((3, 1))
    >>> bool(np.array_equal(tmatmul(as_sparse_block(B), Y), B.T @ Y))
    True
    """
    if sp.issparse(b):
        Y = np.asarray(Y, dtype=np.float64)
        return np.asarray(b.T @ Y)
    return tall_tmatmul(b, Y, parallel=parallel)


def matmul(b, c, parallel=None) -> np.ndarray:
    """(n, m) float64 ``b c`` for a block ``b`` (n, k) and coefficients ``c`` (k, m)."""
    if sp.issparse(b):
        return np.asarray(b @ np.asarray(c, dtype=np.float64))
    return tall_matmul(b, c, parallel=parallel)


def cross(F, Y) -> np.ndarray:
    """(k, m) float64 ``Fᵀ Y``: ``F`` a block (n, k), ``Y`` (n, m) dense or sparse (a sparse
    block's ``[A X | M X]``, :func:`gram_rhs`). ``F`` sparse: one sparse product; ``F`` dense
    and ``Y`` sparse: only the rows of ``F`` where ``Y`` has entries are read. (Both dense:
    ``solvers.subspace`` uses its ``gram_cross``, whose sums do not depend on the thread
    count; here a plain product.)

    >>> F = np.arange(6.0).reshape(3, 2); Y = as_sparse_block(np.eye(3)[:, :1])
    >>> cross(F, Y).ravel().tolist(), cross(as_sparse_block(F), Y).ravel().tolist()
    ([0.0, 1.0], [0.0, 1.0])
    """
    if sp.issparse(F):
        out = F.T @ Y
        return out.toarray() if sp.issparse(out) else np.asarray(out)
    if sp.issparse(Y):
        Y = sp.csr_matrix(Y)
        used = np.flatnonzero(np.diff(Y.indptr))
        return np.asarray(Y[used].T @ np.asarray(F[used], dtype=np.float64)).T
    return np.asarray(np.asarray(F, dtype=np.float64).T @ np.asarray(Y, dtype=np.float64))


def gram_rhs(X, A, mass, stiffness=True):
    """``[A X | M X]`` (or ``M X`` alone when ``stiffness`` is false: the block's stiffness
    is known), the right factors of a block's Gram terms ``Fᵀ A X`` and ``Fᵀ M X``:
    dense for a dense ``X`` (as before), sparse CSR for a sparse one (O(nnz(A X))).

    >>> import scipy.sparse as sp
    >>> A = sp.eye(3, format="csr"); X = as_sparse_block(np.eye(3)[:, :1])
    >>> gram_rhs(X, A, np.full(3, 2.0)).toarray()[:, 1].tolist()
    [2.0, 0.0, 0.0]
    """
    if sp.issparse(X):
        MX = sp.diags(np.asarray(mass, dtype=np.float64)) @ X
        Y = sp.hstack([sp.csr_matrix(A @ X), MX], format="csr") if stiffness else sp.csr_matrix(MX)
        Y.sort_indices()
        return Y
    X64 = np.asarray(X, dtype=np.float64)
    MX = np.asarray(mass, dtype=np.float64)[:, None] * X64
    return np.hstack([np.asarray(A @ X64), MX]) if stiffness else MX


def weighted(e, psi):
    """``ψ·e`` (rows scaled by the weight ``ψ``, (n,)) without the columns that vanish (a
    function inside a region, where ``ψ = 0``); ``None`` when all vanish. A sparse ``e``
    stays sparse (CSR), a dense one becomes a C-contiguous array.

    >>> weighted(as_sparse_block(np.eye(3)[:, :2]), np.array([0.0, 1.0, 1.0])).shape
    (3, 1)
    """
    psi = np.asarray(psi, dtype=np.float64)
    if sp.issparse(e):
        W = sp.csc_matrix(sp.diags(psi) @ e)
        W.eliminate_zeros()
        keep = np.flatnonzero(np.diff(W.indptr))
        return as_sparse_block(W[:, keep]) if keep.size else None
    e = psi[:, None] * e
    keep = np.any(e != 0, axis=0)   # a function inside a region vanishes with ψ
    return np.ascontiguousarray(e[:, keep]) if keep.any() else None
