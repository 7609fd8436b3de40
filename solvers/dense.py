"""Products of a tall basis with a few vectors, at the speed of reading the basis.

``E @ C`` with ``E`` n×k (n ≫ k, e.g. 164k × 300 eigenvectors) and ``C`` k×m, m ≤ 8, is
what every re-solve of a basis kernel ends with (``Φ (diag(1/μ) Φ_Hᵀ a)``). BLAS ``gemm``
is poor at this shape: numpy took 57 ms at 164k × 300 × 3 on this project's 2-core machine,
where reading the 393 MB of ``E`` once takes 25 ms (``E.sum()``). :func:`tall_matmul`
reads every row of ``E`` once and forms its m dot products while the row is in L1: 22 ms
in float64 and 12.5 ms from a float32 copy of ``E`` (accumulated in float64), measured in
the same run. That is the floor of any re-solve that must touch all of ``E``.
"""
from __future__ import annotations

import numba
import numpy as np

__all__ = ["tall_matmul"]

#: below this many entries of E the serial loop wins: waking the second thread can cost a
#: scheduler tick (4–16 ms measured when the other core is busy), more than a 41k × 300 pass
PARALLEL_MIN = 16_000_000


def _kernel(parallel):
    @numba.njit(parallel=parallel, fastmath=True, cache=True)
    def run(E, start, Ct, out):
        n = E.shape[0]
        m, k = Ct.shape
        for i in numba.prange(n):
            row = E[i, start:start + k]
            for c in range(m):
                col = Ct[c]
                s = 0.0
                for j in range(k):
                    s += np.float64(row[j]) * col[j]
                out[i, c] = s
    return run


_serial, _parallel = _kernel(False), _kernel(True)


def tall_matmul(E, C, start: int = 0) -> np.ndarray:
    """``E[:, start:start + k] @ C`` in float64 for a tall ``E`` and a thin ``C`` (k×m).

    Parameters
    ----------
    E : (n, K) float64 or float32 array (C order is fastest: pass the whole basis and
        ``start`` rather than a column slice, which numba compiles without vector code)
    C : (k,) or (k, m) array, converted to float64; ``start + k <= K``
    start : first column of ``E`` used

    Returns
    -------
    (n,) or (n, m) float64; every entry is a float64 sum of ``E[i, j] C[j, c]`` (a float32
    ``E`` is widened entry by entry, not rounded further).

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
        out = np.empty((E.shape[0], C2.shape[1]))
        run = _parallel if E.shape[0] * k >= PARALLEL_MIN else _serial
        run(E, start, np.ascontiguousarray(C2.T), out)
    return out[:, 0] if vec else out
