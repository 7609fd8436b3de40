"""Sparse Cholesky factorisation of symmetric positive-definite matrices, one interface
over CHOLMOD (scikit-sparse, when installed), cholespy and SciPy's SuperLU.

The default backend was picked by measurement (grounded cotangent matrix of an icosphere,
medians of 3, this project's 2-core machine): at 41k vertices cholespy factors in 0.56 s
and solves 3 right-hand sides in 10.6 ms, CHOLMOD 0.48 s / 25.8 ms, SuperLU 30 s / 470 ms;
at 164k cholespy 3.3 s / 103 ms, CHOLMOD 2.7 s / 104 ms. Back-substitution is the hot
path (every ARAP iteration), and cholespy installs from a wheel everywhere, so it comes
first; CHOLMOD is used when asked for (``backend="cholmod"``); SuperLU is the last resort.
Which backends are usable is decided in :mod:`solvers.backends`.

Every n×n factorisation is counted inside :func:`count_factorizations` blocks, so that
tests and the editor's ``stats`` can check an operation reuses one.
"""
from __future__ import annotations

import contextlib
import threading

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .backends import available_backends, has_cholmod

__all__ = ["Factor", "cholesky", "available_backends", "FactorizationError",
           "count_factorizations", "note_factorization", "FactorizationCount"]

#: Counts every n×n factorisation made in this process; tests read it to check that an
#: operation reuses a factorisation instead of making a new one. Kept for the callers
#: that read it; new code uses :func:`count_factorizations`.

_LOCK = threading.Lock()
_OPEN = []  # the counters of the count_factorizations blocks now open


class FactorizationError(ValueError):
    """The matrix is not (numerically) symmetric positive definite."""


class FactorizationCount:
    """Number of n×n factorisations made while a :func:`count_factorizations` block was
    open (any thread); ``.count``, or the object itself as an int."""

    def __init__(self):
        self.count = 0

    def __int__(self):
        return self.count

    __index__ = __int__

    def __repr__(self):
        return f"FactorizationCount({self.count})"


@contextlib.contextmanager
def count_factorizations():
    """Count the n×n factorisations (:class:`Factor`, :class:`solvers.triangular.
    LowerCholesky`) made inside the block; blocks may be nested.

    Examples
    --------
    >>> import scipy.sparse as sp
    >>> with count_factorizations() as c:
    ...     f = cholesky(sp.identity(3, format="csc"))
    >>> c.count
    1
    """
    c = FactorizationCount()
    with _LOCK:
        _OPEN.append(c)
    try:
        yield c
    finally:
        with _LOCK:
            _OPEN.remove(c)


def note_factorization():
    """Record one n×n factorisation in every open :func:`count_factorizations` block;
    called by whoever factors."""
    with _LOCK:
        for c in _OPEN:
            c.count += 1


class Factor:
    """A factorisation of an SPD matrix ``Q`` (n×n); ``factor(b)`` solves ``Q x = b``
    for ``b`` of shape (n,) or (n, k)."""

    def __init__(self, Q, backend: str | None = None):
        Q = sp.csc_matrix(Q, dtype=np.float64)
        if Q.shape[0] != Q.shape[1]:
            raise ValueError(f"matrix must be square, got {Q.shape}")
        self.n = Q.shape[0]
        self.backend = backend or available_backends()[0]
        if self.n == 0 and self.backend in ("cholmod", "cholespy", "superlu"):
            # nothing to factor (e.g. every vertex a handle): the empty solve. The backends
            # must not see it: cholespy fails with "Failed to resize matrix arrays!" and
            # corrupts the heap, so that a later call aborts the process.
            self._f = None
            self._solve = np.zeros_like
            return
        note_factorization()
        if self.backend == "cholmod":
            if not has_cholmod():
                raise ImportError("backend 'cholmod' needs scikit-sparse (CHOLMOD), which is "
                                  "not installed or hidden by ARAP_GLE_NO_CHOLMOD")
            from sksparse.cholmod import CholmodNotPositiveDefiniteError, cholesky as _chol
            try:
                self._f = _chol(Q)
            except CholmodNotPositiveDefiniteError as exc:
                raise FactorizationError(f"matrix is not positive definite: {exc}") from exc
            self._solve = self._f
        elif self.backend == "cholespy":
            from cholespy import CholeskySolverD, MatrixType
            if self.n and np.any(Q.diagonal() <= 0):
                raise FactorizationError("matrix is not positive definite (non-positive diagonal)")
            C = sp.tril(Q).tocoo()
            C = (C + sp.triu(C.T, 1)).tocsc()  # cholespy wants the full symmetric pattern
            C.sort_indices()
            self._f = CholeskySolverD(self.n, C.indptr.astype(np.int32), C.indices.astype(np.int32),
                                      C.data.astype(np.float64), MatrixType.CSC)
            self._solve = self._solve_cholespy
            self._check(Q)
        elif self.backend == "superlu":
            self._f = spla.splu(Q, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                                options={"SymmetricMode": True})
            self._solve = self._f.solve
            self._check(Q)
        else:
            raise ValueError(f"unknown Cholesky backend {self.backend!r}; "
                             f"available: {available_backends()}")

    def _check(self, Q):
        # cholespy and SuperLU do not report indefiniteness: verify on a random vector.
        if self.n == 0:
            return
        rng = np.random.default_rng(0)
        x = rng.standard_normal(self.n)
        b = Q @ x
        y = self._solve(b)
        if not np.all(np.isfinite(y)) or np.linalg.norm(y - x) > 1e-6 * np.linalg.norm(x) * max(1.0, 1e-6 * self.n):
            raise FactorizationError("matrix is singular or not positive definite "
                                     "(factorisation failed its residual check)")

    def _solve_cholespy(self, b):
        b = np.ascontiguousarray(b, dtype=np.float64)
        x = np.empty_like(b)
        self._f.solve(b, x)
        return x

    def __call__(self, b):
        b = np.asarray(b, dtype=np.float64)
        if b.shape[0] != self.n:
            raise ValueError(f"right-hand side has {b.shape[0]} rows, factor has {self.n}")
        if b.size == 0:
            return np.zeros_like(b)
        return np.asarray(self._solve(b))

    solve = __call__


def cholesky(Q, backend: str | None = None) -> Factor:
    """Factor the sparse SPD matrix ``Q``; returns a :class:`Factor`.

    Examples
    --------
    >>> import scipy.sparse as sp, numpy as np
    >>> Q = sp.diags([2.0, 3.0, 4.0]).tocsc()
    >>> cholesky(Q)(np.array([2.0, 3.0, 4.0]))
    array([1., 1., 1.])
    """
    return Factor(Q, backend)
