"""One pass over a tall basis stored as several blocks, some weighted by a row weight.

The subspace step with handle regions (:mod:`arap_gle.methods.subspace`) spans

    B = [ ψ∘F_1 | … | ψ∘F_p | E_1 | … | E_q ]        (n × k, n ≫ k)

with ``F_j`` the handle-independent blocks (kept once per editor, hundreds of columns),
``ψ`` (n,) a row weight made per handle set and ``E_j`` a few small per-handle-set blocks.
Its two products per iteration are computed without forming ``ψ∘F`` (an n × k copy per
handle set: 0.5 GB at 164k × 391, and its first touch alone took seconds on a virtual
machine: docs/results/editor.md, session 9):

- :func:`project`: ``Bᵀ Y = [Fᵀ (ψ∘Y); Eᵀ Y]``, every row of every block read once,
  3 right-hand sides in one pass;
- :func:`expand`: ``B c = ψ∘(F c_F) + E c_E``, one pass, each row's dot products while the
  row is in L1.

Both exist serial and parallel with **bitwise equal results**: ``Bᵀ Y`` sums each slab of
:data:`SLAB` rows into its own partial (a slab is one thread's, in row order) and adds the
partials in slab order; ``B c`` computes every output row in one thread. So the number of
threads and the serial / parallel choice (:class:`solvers.local_step.PassChoice`, by
measurement: on a busy 2-core machine a parallel pass waits for the other core) change
only the time.

Blocks are float64, C-contiguous (a column slice is not: numba compiles it without vector
code). The measurements: docs/subspace_regions.md, "Scale" (session 10).
"""
from __future__ import annotations

import numba
import numpy as np
from numba.typed import List

__all__ = ["Blocks", "SLAB"]

#: rows per partial sum of :func:`project` (fixed, so that results are the same for any
#: number of threads and for the serial pass)
SLAB = 4096


# The parallel and serial versions are separate functions on purpose: numba's disk cache keys
# compiled code by the function's name (solvers/dense.py). Every block is read by a loop of
# its own over a run of rows with zero-based, contiguous coefficients and partial sums (an
# offset into a longer row, or a typed list looked up per row, kept LLVM from vectorising it:
# 2-4x slower, docs/subspace_regions.md, "Scale" (session 10)).
@numba.njit(fastmath=True, cache=True)
def _t_rows(E, Y, lo, hi, outT):
    # outT[q, j] += E[i, j] · Y[i, q], contiguous in j. The twin of solvers/dense.py's, kept
    # here on purpose: numba's disk cache of the passes below that inline it is invalidated by
    # this file's changes only, not by a change of a kernel imported from another file
    k = E.shape[1]
    m = Y.shape[1]
    for i in range(lo, hi):
        for q in range(m):
            y = Y[i, q]
            for j in range(k):
                outT[q, j] += E[i, j] * y


@numba.njit(fastmath=True, cache=True)
def _project_slab(blocks, weighted, offsets, Y, Yw, s, slab, parts):
    n, m = Y.shape
    lo, hi = s * slab, min(n, (s + 1) * slab)
    for b in range(len(blocks)):
        a, e = offsets[b], offsets[b + 1]
        out = parts[s, m * a:m * e].reshape((m, e - a))
        _t_rows(blocks[b], Yw if weighted[b] else Y, lo, hi, out)


@numba.njit(parallel=True, fastmath=True, cache=True)
def _project_parallel(blocks, weighted, offsets, Y, Yw, slab, parts):
    for s in numba.prange(parts.shape[0]):
        _project_slab(blocks, weighted, offsets, Y, Yw, s, slab, parts)


@numba.njit(fastmath=True, cache=True)
def _project_serial(blocks, weighted, offsets, Y, Yw, slab, parts):
    for s in range(parts.shape[0]):
        _project_slab(blocks, weighted, offsets, Y, Yw, s, slab, parts)


@numba.njit(fastmath=True, cache=True)
def _sum_slabs(parts, offsets, m, out):
    # the slabs' partial sums in slab order: the same for the serial and the parallel pass
    for b in range(offsets.size - 1):
        a, e = offsets[b], offsets[b + 1]
        kb = e - a
        for s in range(parts.shape[0]):
            for q in range(m):
                for j in range(kb):
                    out[a + j, q] += parts[s, m * a + q * kb + j]


@numba.njit(fastmath=True, cache=True)
def _acc3(E, lo, hi, C, acc):
    # acc[i - lo, :] += E[i, :] · C[:, :]ᵀ, three coefficient rows in one pass over the row
    k = E.shape[1]
    for i in range(lo, hi):
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        for j in range(k):
            p = E[i, j]
            s0 += p * C[0, j]
            s1 += p * C[1, j]
            s2 += p * C[2, j]
        acc[i - lo, 0] += s0
        acc[i - lo, 1] += s1
        acc[i - lo, 2] += s2


@numba.njit(fastmath=True, cache=True)
def _acc(E, lo, hi, C, acc):
    k = E.shape[1]
    for i in range(lo, hi):
        for q in range(C.shape[0]):
            s = 0.0
            for j in range(k):
                s += E[i, j] * C[q, j]
            acc[i - lo, q] += s


@numba.njit(fastmath=True, cache=True)
def _expand_chunk(blocks, weighted, offsets, psi, Cf, c, chunk, out):
    n, m = out.shape
    lo, hi = c * chunk, min(n, (c + 1) * chunk)
    aw = np.zeros((hi - lo, m))
    au = np.zeros((hi - lo, m))
    for b in range(len(blocks)):
        a, e = offsets[b], offsets[b + 1]
        C = Cf[m * a:m * e].reshape((m, e - a))
        acc = aw if weighted[b] else au
        if m == 3:
            _acc3(blocks[b], lo, hi, C, acc)
        else:
            _acc(blocks[b], lo, hi, C, acc)
    for i in range(lo, hi):
        w = psi[i]
        for q in range(m):
            out[i, q] = w * aw[i - lo, q] + au[i - lo, q]


@numba.njit(parallel=True, fastmath=True, cache=True)
def _expand_parallel(blocks, weighted, offsets, psi, Cf, chunk, out):
    for c in numba.prange((out.shape[0] + chunk - 1) // chunk):
        _expand_chunk(blocks, weighted, offsets, psi, Cf, c, chunk, out)


@numba.njit(fastmath=True, cache=True)
def _expand_serial(blocks, weighted, offsets, psi, Cf, chunk, out):
    for c in range((out.shape[0] + chunk - 1) // chunk):
        _expand_chunk(blocks, weighted, offsets, psi, Cf, c, chunk, out)


#: rows per chunk of :func:`Blocks.expand` (its per-chunk sums stay in L1; every row is one
#: chunk's, so the chunking does not change the result)
CHUNK = 1024


class Blocks:
    """Dense float64 blocks ``[ψ∘F_1 | … | E_1 | …]`` of one tall basis and its two passes.

    Parameters
    ----------
    blocks : list of (n, k_j) float64 C-contiguous arrays (kept, not copied)
    weighted : list of bool, per block: whether it stands for ``ψ∘block``
    psi : (n,) float64 row weight, or ``None`` (no block weighted)

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> F, E, psi = rng.random((10, 4)), rng.random((10, 2)), rng.random(10)
    >>> B = Blocks([F, E], [True, False], psi)
    >>> dense = np.hstack([psi[:, None] * F, E])
    >>> Y, c = rng.random((10, 3)), rng.random((6, 3))
    >>> bool(np.allclose(B.project(Y, parallel=False), dense.T @ Y))
    True
    >>> bool(np.allclose(B.expand(c, parallel=True), dense @ c))
    True
    """

    def __init__(self, blocks, weighted, psi=None):
        if len(blocks) != len(weighted) or not blocks:
            raise ValueError(f"{len(blocks)} blocks and {len(weighted)} weight flags")
        n = blocks[0].shape[0]
        for b in blocks:
            if b.dtype != np.float64 or not b.flags.c_contiguous or b.ndim != 2 or b.shape[0] != n:
                raise ValueError(f"a block of shape {b.shape}, dtype {b.dtype}: expected C-contiguous "
                                 f"float64 ({n}, k)")
        if psi is None:
            if any(weighted):
                raise ValueError("weighted blocks need the weight psi")
            psi = np.ones(n)
        self.psi = np.ascontiguousarray(psi, dtype=np.float64)
        if self.psi.shape != (n,):
            raise ValueError(f"psi of shape {self.psi.shape}; expected ({n},)")
        self.n, self.k = n, int(sum(b.shape[1] for b in blocks))
        self.arrays = List()
        for b in blocks:
            self.arrays.append(b)
        self.weighted = np.array([bool(w) for w in weighted], dtype=np.bool_)
        self.offsets = np.concatenate([[0], np.cumsum([b.shape[1] for b in blocks])]).astype(np.int64)

    def project(self, Y, parallel=False) -> np.ndarray:
        """(k, m) ``Bᵀ Y`` for ``Y`` (n, m): a weighted block's part is ``Fᵀ (ψ∘Y)``; per slab
        of :data:`SLAB` rows a partial sum, the partials added in slab order (serial and
        parallel: the same bits)."""
        Y = np.ascontiguousarray(Y, dtype=np.float64)
        if Y.ndim != 2 or Y.shape[0] != self.n:
            raise ValueError(f"Bᵀ Y needs Y ({self.n}, m); got {Y.shape}")
        m = Y.shape[1]
        Yw = np.multiply(self.psi[:, None], Y) if self.weighted.any() else Y
        slabs = max(1, -(-self.n // SLAB))
        parts = np.zeros((slabs, m * self.k))
        (_project_parallel if parallel else _project_serial)(
            self.arrays, self.weighted, self.offsets, Y, Yw, SLAB, parts)
        out = np.zeros((self.k, m))
        _sum_slabs(parts, self.offsets, m, out)
        return out

    def expand(self, c, parallel=False) -> np.ndarray:
        """(n, m) ``B c`` for ``c`` (k, m), ``ψ∘(F c_F) + E c_E``: every row by one thread
        (the same bits either way)."""
        c = np.asarray(c, dtype=np.float64)
        if c.ndim != 2 or c.shape[0] != self.k:
            raise ValueError(f"B c needs c ({self.k}, m); got {c.shape}")
        m = c.shape[1]
        # every block's coefficients (m, k_b), contiguous, one after the other
        Cf = np.concatenate([c[a:e].T.ravel() for a, e in zip(self.offsets[:-1], self.offsets[1:])])
        out = np.empty((self.n, m))
        (_expand_parallel if parallel else _expand_serial)(
            self.arrays, self.weighted, self.offsets, self.psi, Cf, CHUNK, out)
        return out

    def rows(self, H) -> np.ndarray:
        """(l, k) rows ``B_H``."""
        H = np.asarray(H, dtype=np.int64)
        w = self.psi[H][:, None]
        return np.hstack([w * b[H] if wt else b[H] for b, wt in zip(self.arrays, self.weighted)])
