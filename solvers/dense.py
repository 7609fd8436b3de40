"""Products of a tall basis with a few vectors, at the speed of reading the basis.

``E @ C`` with ``E`` n×k (n ≫ k, e.g. 164k × 300 eigenvectors) and ``C`` k×m, m ≤ 8, is
what every re-solve of a basis kernel ends with (``Φ (diag(1/μ) Φ_Hᵀ a)``). BLAS ``gemm``
is poor at this shape: it takes about twice as long as reading ``E`` once. :func:`tall_matmul`
reads every row of ``E`` once and forms its m dot products while the row is in L1
(for m = 3 in one pass with three accumulators), as fast as ``E.sum()`` reads it, in
float64 or from a float32 copy of ``E`` (summed in float32). That is the floor of any
re-solve that must touch all of ``E``. The measurements behind this and the thresholds
below: ``docs/results/gle.md``, "Thresholds in the code".
"""
from __future__ import annotations

import numba
import numpy as np

__all__ = ["tall_matmul", "tall_tmatmul"]

#: below this many entries of E the serial loop wins: waking the second thread can cost a
#: scheduler tick when the other core is busy, more than a 41k × 300 pass
PARALLEL_MIN = 16_000_000

#: from this many entries of E :func:`tall_tmatmul` runs on all threads (its slabs make
#: waking them cheaper than for :func:`tall_matmul`)
T_PARALLEL_MIN = 4_000_000

#: rows per partial sum of :func:`tall_tmatmul` (fixed, so that results are the same for
#: any number of threads)
T_SLAB = 4096


# The column loop runs over the whole row so that LLVM vectorises it (dropped columns get
# zero coefficients; an offset into the row is slower). The parallel and serial versions
# are separate functions on purpose: numba's disk cache keys compiled code by the
# function's name, so two variants made by one factory would share one (the "parallel" one
# then ran serially).
@numba.njit(parallel=True, fastmath=True, cache=True)
def _three_parallel(E, c0, c1, c2, out):
    n, k = E.shape
    for i in numba.prange(n):
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        for j in range(k):
            p = np.float64(E[i, j])
            s0 += p * c0[j]
            s1 += p * c1[j]
            s2 += p * c2[j]
        out[i, 0] = s0
        out[i, 1] = s1
        out[i, 2] = s2


@numba.njit(fastmath=True, cache=True)
def _three_serial(E, c0, c1, c2, out):
    n, k = E.shape
    for i in range(n):
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        for j in range(k):
            p = np.float64(E[i, j])
            s0 += p * c0[j]
            s1 += p * c1[j]
            s2 += p * c2[j]
        out[i, 0] = s0
        out[i, 1] = s1
        out[i, 2] = s2


@numba.njit(parallel=True, fastmath=True, cache=True)
def _three_parallel32(E, c0, c1, c2, out):
    # float32 basis: float32 products and sums (8 lanes instead of 4), relative error ~2e-7
    # against ~3e-8 with float64 sums
    n, k = E.shape
    for i in numba.prange(n):
        s0 = np.float32(0.0)
        s1 = np.float32(0.0)
        s2 = np.float32(0.0)
        for j in range(k):
            p = E[i, j]
            s0 += p * c0[j]
            s1 += p * c1[j]
            s2 += p * c2[j]
        out[i, 0] = s0
        out[i, 1] = s1
        out[i, 2] = s2


@numba.njit(parallel=True, fastmath=True, cache=True)
def _few_parallel(E, Ct, out):
    n, k = E.shape
    for i in numba.prange(n):
        for c in range(Ct.shape[0]):
            s = 0.0
            for j in range(k):
                s += np.float64(E[i, j]) * Ct[c, j]
            out[i, c] = s


@numba.njit(fastmath=True, cache=True)
def _few_serial(E, Ct, out):
    n, k = E.shape
    for i in range(n):
        for c in range(Ct.shape[0]):
            s = 0.0
            for j in range(k):
                s += np.float64(E[i, j]) * Ct[c, j]
            out[i, c] = s



def tall_matmul(E, C, start: int = 0, parallel: bool | None = None) -> np.ndarray:
    """``E[:, start:start + k] @ C`` in float64 for a tall ``E`` and a thin ``C`` (k×m).

    Parameters
    ----------
    E : (n, K) float64 or float32 array (C order is fastest: pass the whole basis and
        ``start`` rather than a column slice, which numba compiles without vector code)
    C : (k,) or (k, m) array, converted to float64; ``start + k <= K``
    start : first column of ``E`` used
    parallel : run on all threads; ``None`` (default): when ``E`` has at least
        :data:`PARALLEL_MIN` entries. A caller making several products in a row (the blocks
        of a subspace) decides for all of them at once.

    Returns
    -------
    (n,) or (n, m) float64: float64 sums of ``E[i, j] C[j, c]``, except for a large float32
    ``E`` with m = 3 (the interactive path of a float32 basis), summed in float32 (relative
    error ~2e-7, the order of the float32 storage itself).

    Examples
    --------
    >>> import numpy as np
    >>> E = np.arange(12.0).reshape(4, 3)
    >>> tall_matmul(E, np.array([1.0, 0.0, -1.0])).tolist()
    [-2.0, -2.0, -2.0, -2.0]
    """
    C = np.asarray(C, dtype=np.float64)
    vec = C.ndim == 1
    C2 = C[:, None] if vec else C
    k = C2.shape[0]
    if E.ndim != 2 or not 0 <= start <= E.shape[1] - k:
        raise ValueError(f"columns {start}..{start + k} of a basis of shape {E.shape}")
    if E.dtype not in (np.float64, np.float32) or not E.flags.c_contiguous or C2.shape[1] > 8:
        out = np.asarray(E[:, start:start + k] @ C2, dtype=np.float64)
    else:
        if start or k != E.shape[1]:  # zero coefficients for the columns not used
            Cf = np.zeros((E.shape[1], C2.shape[1]))
            Cf[start:start + k] = C2
            C2 = Cf
        out = np.empty((E.shape[0], C2.shape[1]))
        par = E.size >= PARALLEL_MIN if parallel is None else bool(parallel)
        if C2.shape[1] == 3 and E.dtype == np.float32 and E.size >= PARALLEL_MIN and par:
            c0, c1, c2 = (np.ascontiguousarray(C2[:, i], dtype=np.float32) for i in range(3))
            _three_parallel32(E, c0, c1, c2, out)
        elif C2.shape[1] == 3:
            c0, c1, c2 = (np.ascontiguousarray(C2[:, i]) for i in range(3))
            (_three_parallel if par else _three_serial)(E, c0, c1, c2, out)
        else:
            (_few_parallel if par else _few_serial)(E, np.ascontiguousarray(C2.T), out)
    return out[:, 0] if vec else out


@numba.njit(fastmath=True, cache=True)
def _t_rows(E, Y, lo, hi, outT):
    # outT[q, :] += E[i, :] * Y[i, q]: contiguous in j, so LLVM vectorises the row
    k = E.shape[1]
    m = Y.shape[1]
    for i in range(lo, hi):
        for q in range(m):
            y = Y[i, q]
            for j in range(k):
                outT[q, j] += np.float64(E[i, j]) * y


@numba.njit(parallel=True, fastmath=True, cache=True)
def _t_parallel(E, Y, out, chunks):
    # one private m × k sum per slab of rows (no races), added up after in slab order
    n = E.shape[0]
    size = (n + chunks - 1) // chunks
    for c in numba.prange(chunks):
        _t_rows(E, Y, c * size, min(n, (c + 1) * size), out[c])


@numba.njit(fastmath=True, cache=True)
def _t_serial(E, Y, outT):
    _t_rows(E, Y, 0, E.shape[0], outT)


def tall_tmatmul(E, Y, parallel: bool | None = None) -> np.ndarray:
    """``Eᵀ Y`` in float64 for a tall ``E`` (n×k, float64 or float32) and a thin ``Y`` (n×m,
    m ≤ 8): one pass over ``E``, float64 sums, no float64 copy of a float32 ``E`` (which
    ``E.T @ Y`` would make). The transpose of :func:`tall_matmul`; the subspace step's
    ``Bᵀ b`` (:mod:`solvers.subspace`). ``parallel``: on all threads (in slabs, so the
    result is the same either way); ``None``: when ``E`` has at least :data:`T_PARALLEL_MIN`
    entries.

    Examples
    --------
    >>> import numpy as np
    >>> E = np.arange(12.0).reshape(4, 3)
    >>> tall_tmatmul(E, np.ones((4, 1))).ravel().tolist()
    [18.0, 22.0, 26.0]
    """
    Y = np.asarray(Y, dtype=np.float64)
    vec = Y.ndim == 1
    Y2 = np.ascontiguousarray(Y[:, None] if vec else Y)
    if E.ndim != 2 or Y2.shape[0] != E.shape[0]:
        raise ValueError(f"Eᵀ Y needs E (n, k) and Y (n, m); got {E.shape} and {Y.shape}")
    if E.dtype not in (np.float64, np.float32) or not E.flags.c_contiguous or Y2.shape[1] > 8:
        out = np.asarray(E.T @ Y2.astype(E.dtype, copy=False), dtype=np.float64)
    elif not (E.size >= T_PARALLEL_MIN if parallel is None else parallel):
        outT = np.zeros((Y2.shape[1], E.shape[1]))
        _t_serial(E, Y2, outT)
        out = outT.T
    else:
        # slabs of a fixed height, summed in order: the result does not depend on the
        # number of threads
        chunks = max(1, -(-E.shape[0] // T_SLAB))
        part = np.zeros((chunks, Y2.shape[1], E.shape[1]))
        _t_parallel(E, Y2, part, chunks)
        out = part.sum(axis=0).T
    return out[:, 0] if vec else out
