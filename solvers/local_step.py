"""The local step of ARAP-type energies, fused: covariances, closest rotations and the
right-hand side of the global step, each one pass over a compressed term list.

The energies this serves (ARAP with spokes, with spokes and rims, on a whole mesh or a
region of interest) all read

    E(U, R) = q(U) + const − 2 Σ_r tr(R_r S_r(U)),     S_r(U) = Σ_j c_rj U_jᵀ,

with one 3-vector ``c_rj`` for each rotation ``r`` and vertex ``j`` it sees: the rows
``(a, r)`` of a covariance scatter matrix ``CSM`` (``3·n_rot × n_vert``, ``S[a, r, b] =
(CSM U)[(a, r), b]``) regrouped by rotation. Written that way, one rotation's covariance
is one short loop over its vertices, the rotation is fitted while the covariance is still in
registers, and ``CSMᵀ R̃`` (the global step's ``b(R)``, up to the energy's multiplicity) is
one gather per vertex over the rotations that see it: ``b_j = Σ_r R_r c_rj``. Compared with
``CSM @ U``, ``closest_rotations`` and ``CSMᵀ @ R̃`` through scipy (three passes, two
re-layouts, single-threaded sparse products with three columns) this is several times
faster on large meshes (``arap-gle bench arap``, its local-step table in
``docs/results/arap.md``; the thresholds below: its "Thresholds in the code").

Every output row is computed by one thread from its own inputs in a fixed order, so the
results do not depend on the number of threads, and every pass exists serial and parallel
with bitwise equal results. Which one runs is measured (:class:`PassChoice`): on a busy
machine a parallel pass waits for a time slice of the other core (16–24 ms per pass at
4.5k–43k rows, load 3–5, against 0.1–9 ms serial: docs/results/editor.md, session 9).
"""
from __future__ import annotations

import time

import numba
import numpy as np
import scipy.sparse as sp

from .rotation_kernels import rotation_one
from .rotations import closest_rotations_svd

__all__ = ["LocalStep", "LocalStep2", "csr_quadratic", "csr_quadratic2"]

DEFAULT_TOL, DEFAULT_MAX_ITER = 1e-14, 30

#: passes over at least this many rows may use all cores (:class:`PassChoice` decides).
#: Lower than the batched fit's (solvers.rotations.PARALLEL_MIN): a fused pass does more
#: per row. Below it, waiting for a time slice of a busy second core costs more than the
#: second core gives.
PARALLEL_MIN = 4096

#: every this many calls a :class:`PassChoice` times the variant it does not use again
PROBE_EVERY, PROBE_MAX = 8, 256

#: timed calls per variant that a :class:`PassChoice` compares (their mean)
SAMPLES = 3

#: ``None``: passes of at least :data:`PARALLEL_MIN` rows run the measured faster variant;
#: ``"serial"`` / ``"parallel"``: always that one (tests, benchmarks)
FORCE = None


class PassChoice:
    """Serial or parallel for one pass of a given size, by measurement: the variant with the
    lower mean time of its last :data:`SAMPLES` timed calls runs (the mean, not the best:
    on a busy machine the parallel pass is fast when it finds both cores free and slow, a
    scheduler tick or more, most of the time: what a run pays is the mean), and the other
    one is timed again after :data:`PROBE_EVERY` calls (the load of a shared machine
    changes), after twice as many each time it loses again (up to :data:`PROBE_MAX`: a
    probe of the slow variant can cost 20 times a serial pass). The first call of each variant (numba's cache load)
    is not counted. Both variants give bitwise equal results, so the choice changes only
    the time.

    Examples
    --------
    >>> import time
    >>> c = PassChoice()
    >>> slow = lambda: time.sleep(0.02) or 1       # a "parallel" variant that always waits
    >>> [c.run(lambda: 1, slow) for _ in range(6)]
    [1, 1, 1, 1, 1, 1]
    >>> c.seen                        # two calls of each first (one a warm-up), then the faster
    [4, 2]
    """

    __slots__ = ("seconds", "calls", "seen", "interval", "probe", "best")

    def __init__(self):
        self.seconds = ([], [])  # last timed calls: serial, parallel
        self.calls = 0
        self.seen = [0, 0]
        self.interval = PROBE_EVERY  # calls between probes of the other variant
        self.probe = PROBE_EVERY  # the call of the next probe
        self.best = None

    def pick(self) -> int:
        """0 (serial) or 1 (parallel) for the next call."""
        self.calls += 1
        if FORCE is not None:
            return int(FORCE == "parallel")
        for mode in (1, 0):
            if self.seen[mode] < 2:  # the first call of each is a warm-up
                return mode
        best = int(sum(self.seconds[1]) / len(self.seconds[1])
                   < sum(self.seconds[0]) / len(self.seconds[0]))
        if self.best is not None and best == self.best and self.calls > self.probe:
            # the last probe lost: probe less often
            self.interval = min(2 * self.interval, PROBE_MAX)
            self.probe = self.calls + self.interval
        elif best != self.best:
            self.interval = PROBE_EVERY
            self.probe = self.calls + self.interval
        self.best = best
        return 1 - best if self.calls == self.probe else best

    def run(self, serial, parallel):
        """Run ``serial()`` or ``parallel()`` (:meth:`pick`) and time it."""
        mode = self.pick()
        t = time.perf_counter()
        out = (parallel if mode else serial)()
        dt = time.perf_counter() - t
        if self.seen[mode]:
            last = self.seconds[mode]
            last.append(dt)
            if len(last) > SAMPLES:
                del last[0]
        self.seen[mode] += 1
        return out


#: the choices of the module-level passes (csr_quadratic), per (pass, rows)
_CHOICES: dict = {}


def _run_pass(choices, key, size, ser, par, *args):
    """``ser(*args)`` below :data:`PARALLEL_MIN` rows, else the variant that the
    :class:`PassChoice` ``choices[key]`` (made on first use) picks."""
    if size < PARALLEL_MIN:
        return ser(*args)
    c = choices.get(key)
    if c is None:
        if len(choices) > 256:  # module-level passes of many sizes: forget old ones
            choices.clear()
        c = choices[key] = PassChoice()
    return c.run(lambda: ser(*args), lambda: par(*args))


def _regroup(CSM, n_rot):
    """``(indptr, indices, coef, rotations)``: the rows ``(a, r)`` of ``CSM`` regrouped by
    rotation, one 3-vector ``coef[p] = c_rj`` per (rotation, vertex) pair that any of the
    three rows holds (sorted by rotation, then vertex), and the rotation of every pair."""
    if CSM.shape[0] != 3 * n_rot:
        raise ValueError(f"CSM has {CSM.shape[0]} rows; expected 3·n_rot = {3 * n_rot}")
    n_vert = CSM.shape[1]
    X = sp.csr_matrix(CSM, copy=True)
    X.sum_duplicates()  # canonical: sorted, unique column indices in every row
    blocks = [slice(X.indptr[a * n_rot], X.indptr[(a + 1) * n_rot]) for a in range(3)]
    ptr = [X.indptr[a * n_rot:(a + 1) * n_rot + 1] - X.indptr[a * n_rot] for a in range(3)]
    if all(np.array_equal(ptr[0], p) for p in ptr[1:]) and \
            all(np.array_equal(X.indices[blocks[0]], X.indices[b]) for b in blocks[1:]):
        # the three row blocks share one pattern (covariance_scatter stores every term for
        # every a, zeros included): a stack of their values, no sort (the general path's
        # sort dominated the set-up of large meshes)
        indptr = ptr[0].astype(np.int64)
        cols = X.indices[blocks[0]].astype(np.int64)
        coef = np.stack([X.data[b] for b in blocks], axis=1)
        rots = np.repeat(np.arange(n_rot, dtype=np.int64), np.diff(indptr))
        return indptr, cols, coef, rots
    C = X.tocoo()
    a, r = np.divmod(C.row.astype(np.int64), n_rot)
    key = r * n_vert + C.col.astype(np.int64)
    keys, inv = np.unique(key, return_inverse=True)
    coef = np.zeros((keys.size, 3))
    coef[inv, a] = C.data  # summed: every (a, r, j) once
    rr, cols = np.divmod(keys, n_vert)
    indptr = np.zeros(n_rot + 1, np.int64)
    np.cumsum(np.bincount(rr, minlength=n_rot), out=indptr[1:])
    return indptr, cols.astype(np.int64), coef, rr.astype(np.int64)


class LocalStep:
    """Fused local step of ``E(U, R)`` (module docstring) for a covariance scatter matrix.

    Parameters
    ----------
    CSM : (3·n_rot, n_vert) sparse matrix
        Rows ``(a, r)`` (``a``-major): ``S[a, r, b] = (CSM @ U)[a·n_rot + r, b]``.
    n_rot : int
        Number of rotations.
    rhs_rows : int, optional
        ``rhs`` returns the first ``rhs_rows`` vertices only (an ROI's own vertices, when
        the sub-mesh's other vertices are fixed); default all ``n_vert``.

    Examples
    --------
    One rotation seeing two vertices; a rotated copy of its rest edges gives that rotation:

    >>> import numpy as np, scipy.sparse as sp
    >>> e = np.array([[1.0, 0, 0], [0, 1.0, 0]])        # rest edges v_j − v_0
    >>> rows = np.repeat(np.arange(3), 3)
    >>> cols = np.tile([0, 1, 2], 3)
    >>> vals = np.stack([-e.sum(0), e[0], e[1]], axis=1).ravel()  # c_r0 = −Σe, c_rj = e_j
    >>> step = LocalStep(sp.csr_matrix((vals, (rows, cols)), shape=(3, 3)), 1)
    >>> c, s = np.cos(0.4), np.sin(0.4)
    >>> Q = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    >>> V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    >>> R, X = step.fit(V @ Q.T)
    >>> bool(np.allclose(R[0], Q))
    True
    """

    def __init__(self, CSM, n_rot: int, rhs_rows: int | None = None):
        self.n_rot = int(n_rot)
        self.n_vert = int(CSM.shape[1])
        self.rhs_rows = self.n_vert if rhs_rows is None else int(rhs_rows)
        self._setup(*_regroup(CSM, self.n_rot))

    @classmethod
    def from_elements(cls, E, coef, n_vert: int, rhs_rows: int | None = None) -> "LocalStep":
        """The local step of one rotation per element, from the elements' own coefficients
        instead of a covariance scatter matrix: rotation ``r`` sees the vertices ``E[r]``
        with the 3-vectors ``coef[r]`` (``S_r = Σ_i coef[r, i] U[E[r, i]]ᵀ``, i.e.
        ``c_rj = coef[r, i]`` for ``j = E[r, i]``). No sparse matrix is formed (for m tets
        a CSM holds 36·m entries; this 4·m pairs), the pairs stay in element order.

        Parameters
        ----------
        E : (m, k) int array, distinct vertex ids per row (a tet: k = 4)
        coef : (m, k, 3) float array
        n_vert : int, the number of vertices
        rhs_rows : int, optional, as in :class:`LocalStep`

        >>> import numpy as np
        >>> E = np.array([[0, 1, 2]])
        >>> e = np.array([[1.0, 0, 0], [0, 1.0, 0]])
        >>> coef = np.stack([-e.sum(0), e[0], e[1]])[None]   # the example of LocalStep
        >>> V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
        >>> R, X = LocalStep.from_elements(E, coef, 3).fit(V)
        >>> bool(np.allclose(R[0], np.eye(3)))
        True
        """
        E = np.asarray(E, dtype=np.int64)
        coef = np.asarray(coef, dtype=np.float64)
        if E.ndim != 2 or coef.shape != E.shape + (3,):
            raise ValueError(f"E must be (m, k) and coef (m, k, 3); got {E.shape} and {coef.shape}")
        self = cls.__new__(cls)
        m, k = E.shape
        self.n_rot, self.n_vert = int(m), int(n_vert)
        self.rhs_rows = self.n_vert if rhs_rows is None else int(rhs_rows)
        indptr = np.arange(0, m * k + 1, k, dtype=np.int64)
        self._setup(indptr, E.ravel(), np.ascontiguousarray(coef.reshape(m * k, 3)),
                    np.repeat(np.arange(m, dtype=np.int64), k))
        return self

    def _setup(self, indptr, cols, coef, rots):
        self._rows = (indptr, cols, coef)
        # the same pairs grouped by vertex, for b_j = Σ_r R_r c_rj (first rhs_rows vertices)
        order = np.lexsort((rots, cols))
        tcols = cols[order]
        keep = tcols < self.rhs_rows
        order = order[keep]
        tptr = np.zeros(self.rhs_rows + 1, np.int64)
        np.cumsum(np.bincount(tcols[keep], minlength=self.rhs_rows), out=tptr[1:])
        self._cols = (tptr, rots[order], np.ascontiguousarray(coef[order]))
        self.nnz = cols.size

    # ------------------------------------------------------------------ public
    def covariances(self, U) -> np.ndarray:
        """(n_rot, 3, 3) ``X_r = S_rᵀ = Σ_j U_j c_rjᵀ`` for positions ``U`` (n_vert, 3)."""
        U = self._positions(U)
        X = np.empty((self.n_rot, 3, 3))
        R = np.empty((self.n_rot, 3, 3))
        hard = np.empty(self.n_rot, np.bool_)
        self._pass("fit", *self._rows, U, X, R, hard, DEFAULT_TOL, DEFAULT_MAX_ITER, False)
        return X

    def fit(self, U, tol: float = DEFAULT_TOL, max_iter: int = DEFAULT_MAX_ITER):
        """``(R, X)``: rotations ``R_r`` (n_rot, 3, 3) maximising ``tr(R_r S_r)`` — the
        rotation nearest to ``X_r = S_rᵀ``, fitted as :func:`solvers.rotations.closest_rotations`
        does: Horn's quaternion method, the scaled polar Newton iteration where its top
        eigenvalue is not well separated, a Jacobi fit where that fails (``det X ≤ 0``, ill
        conditioned), the SVD for rank ≤ 1 — and the covariances ``X``."""
        U = self._positions(U)
        X = np.empty((self.n_rot, 3, 3))
        R = np.empty((self.n_rot, 3, 3))
        hard = np.empty(self.n_rot, np.bool_)
        self._pass("fit", *self._rows, U, X, R, hard, float(tol), int(max_iter), True)
        idx = np.flatnonzero(hard)
        if idx.size:
            R[idx] = closest_rotations_svd(X[idx])
        return R, X

    def rhs(self, R) -> np.ndarray:
        """(rhs_rows, 3) ``CSMᵀ R̃``: ``b_j = Σ_r R_r c_rj``, ``R`` (n_rot, 3, 3)."""
        R = np.ascontiguousarray(R, dtype=np.float64)
        if R.shape != (self.n_rot, 3, 3):
            raise ValueError(f"R has shape {R.shape}; expected ({self.n_rot}, 3, 3)")
        b = np.empty((self.rhs_rows, 3))
        self._pass("rhs", *self._cols, R, b)
        return b

    # ------------------------------------------------------------------ internals
    def _positions(self, U):
        U = np.ascontiguousarray(U, dtype=np.float64)
        if U.shape != (self.n_vert, 3):
            raise ValueError(f"U has shape {U.shape}; expected ({self.n_vert}, 3)")
        return U

    def _pass(self, name, *args):
        """Run the pass ``name`` ("fit": rows are rotations, "rhs": vertices) serial or
        parallel (:class:`PassChoice`, one per pass of this step)."""
        size = self.n_rot if name == "fit" else self.rhs_rows
        return _run_pass(self.__dict__.setdefault("_choices", {}), name, size, _SER[name],
                         _PAR[name], *args)


def csr_quadratic(A, U) -> float:
    """``Σ_b U[:, b]ᵀ A U[:, b]`` = ``tr(UᵀAU)`` for a CSR matrix ``A`` (n × n) and ``U``
    (n, 3): one pass over ``A`` (rows in parallel for large ``n``), the row terms summed in
    a fixed order (the value does not depend on the number of threads)."""
    A = A if sp.isspmatrix_csr(A) or isinstance(A, sp.csr_array) else sp.csr_matrix(A)
    U = np.ascontiguousarray(U, dtype=np.float64)
    rows = np.empty(A.shape[0])
    _run_pass(_CHOICES, ("quad", A.shape[0]), A.shape[0], _quad_ser, _quad_par, A.indptr,
              A.indices, A.data, U, rows)
    return float(np.sum(rows))


# ---------------------------------------------------------------------- kernels
@numba.njit(cache=True, inline="always")
def _fit_row(r, indptr, indices, coef, U, X, R, hard, tol, max_iter, rotations):
    x00 = x01 = x02 = x10 = x11 = x12 = x20 = x21 = x22 = 0.0
    for p in range(indptr[r], indptr[r + 1]):
        j = indices[p]
        u0, u1, u2 = U[j, 0], U[j, 1], U[j, 2]
        c0, c1, c2 = coef[p, 0], coef[p, 1], coef[p, 2]
        x00 += u0 * c0
        x01 += u0 * c1
        x02 += u0 * c2
        x10 += u1 * c0
        x11 += u1 * c1
        x12 += u1 * c2
        x20 += u2 * c0
        x21 += u2 * c1
        x22 += u2 * c2
    Xr = X[r]
    Xr[0, 0], Xr[0, 1], Xr[0, 2] = x00, x01, x02
    Xr[1, 0], Xr[1, 1], Xr[1, 2] = x10, x11, x12
    Xr[2, 0], Xr[2, 1], Xr[2, 2] = x20, x21, x22
    if rotations:
        hard[r] = not rotation_one(Xr, R[r], tol, max_iter)


@numba.njit(cache=True, inline="always")
def _rhs_row(j, indptr, rots, coef, R, b):
    b0 = b1 = b2 = 0.0
    for p in range(indptr[j], indptr[j + 1]):
        Rr = R[rots[p]]
        c0, c1, c2 = coef[p, 0], coef[p, 1], coef[p, 2]
        b0 += Rr[0, 0] * c0 + Rr[0, 1] * c1 + Rr[0, 2] * c2
        b1 += Rr[1, 0] * c0 + Rr[1, 1] * c1 + Rr[1, 2] * c2
        b2 += Rr[2, 0] * c0 + Rr[2, 1] * c1 + Rr[2, 2] * c2
    b[j, 0], b[j, 1], b[j, 2] = b0, b1, b2


@numba.njit(cache=True, inline="always")
def _quad_row(i, indptr, indices, data, U, out):
    a0 = a1 = a2 = 0.0
    for p in range(indptr[i], indptr[i + 1]):
        k = indices[p]
        d = data[p]
        a0 += d * U[k, 0]
        a1 += d * U[k, 1]
        a2 += d * U[k, 2]
    out[i] = U[i, 0] * a0 + U[i, 1] * a1 + U[i, 2] * a2


# serial and parallel loops are separate functions: numba's disk cache keys code by name
@numba.njit(cache=True)
def _fit_ser(indptr, indices, coef, U, X, R, hard, tol, max_iter, rotations):
    for r in range(indptr.size - 1):
        _fit_row(r, indptr, indices, coef, U, X, R, hard, tol, max_iter, rotations)


@numba.njit(cache=True, parallel=True)
def _fit_par(indptr, indices, coef, U, X, R, hard, tol, max_iter, rotations):
    for r in numba.prange(indptr.size - 1):
        _fit_row(r, indptr, indices, coef, U, X, R, hard, tol, max_iter, rotations)


@numba.njit(cache=True)
def _rhs_ser(indptr, rots, coef, R, b):
    for j in range(indptr.size - 1):
        _rhs_row(j, indptr, rots, coef, R, b)


@numba.njit(cache=True, parallel=True)
def _rhs_par(indptr, rots, coef, R, b):
    for j in numba.prange(indptr.size - 1):
        _rhs_row(j, indptr, rots, coef, R, b)


@numba.njit(cache=True)
def _quad_ser(indptr, indices, data, U, out):
    for i in range(indptr.size - 1):
        _quad_row(i, indptr, indices, data, U, out)


@numba.njit(cache=True, parallel=True)
def _quad_par(indptr, indices, data, U, out):
    for i in numba.prange(indptr.size - 1):
        _quad_row(i, indptr, indices, data, U, out)


_SER = {"fit": _fit_ser, "rhs": _rhs_ser}
_PAR = {"fit": _fit_par, "rhs": _rhs_par}


# ------------------------------------------------------------------ planar (2 x 2) step
class LocalStep2:
    """The fused local step of a planar ARAP-type energy: ``S_r(U) = Σ_j c_rj U_jᵀ`` with
    2-vectors ``c_rj`` and 2 × 2 rotations (:func:`solvers.rotations.closest_rotations_2d`,
    in closed form inside the pass).

    Parameters
    ----------
    CSM : (2·n_rot, n_vert) sparse matrix
        Rows ``(a, r)`` (``a``-major, ``a`` ∈ {0, 1}): ``S[a, r, b] = (CSM @ U)[a·n_rot + r, b]``.
    n_rot : int

    Examples
    --------
    >>> import numpy as np, scipy.sparse as sp
    >>> e = np.array([[1.0, 0], [0, 1.0]])             # rest edges v_j − v_0
    >>> rows, cols = np.repeat(np.arange(2), 3), np.tile([0, 1, 2], 2)
    >>> vals = np.stack([-e.sum(0), e[0], e[1]], axis=1).ravel()
    >>> step = LocalStep2(sp.csr_matrix((vals, (rows, cols)), shape=(2, 3)), 1)
    >>> c, s = np.cos(0.4), np.sin(0.4)
    >>> V = np.array([[0.0, 0], [1, 0], [0, 1]])
    >>> R, X = step.fit(V @ np.array([[c, -s], [s, c]]).T)
    >>> bool(np.allclose(R[0], [[c, -s], [s, c]]))
    True
    """

    def __init__(self, CSM, n_rot: int):
        self.n_rot = int(n_rot)
        self.n_vert = int(CSM.shape[1])
        if CSM.shape[0] != 2 * self.n_rot:
            raise ValueError(f"CSM has {CSM.shape[0]} rows; expected 2·n_rot = {2 * self.n_rot}")
        X = sp.csr_matrix(CSM, copy=True)
        X.sum_duplicates()
        B = [X[a * self.n_rot:(a + 1) * self.n_rot] for a in range(2)]
        if np.array_equal(B[0].indptr, B[1].indptr) and np.array_equal(B[0].indices, B[1].indices):
            # one pattern for both rows of every rotation (as the planar energy builds it):
            # a stack of their values, the vertex grouping from one transpose
            indptr, cols = B[0].indptr.astype(np.int64), B[0].indices.astype(np.int64)
            coef = np.stack([B[0].data, B[1].data], axis=1)
        else:
            C = X.tocoo()
            a, r = np.divmod(C.row.astype(np.int64), self.n_rot)
            key = r * self.n_vert + C.col.astype(np.int64)
            keys, inv = np.unique(key, return_inverse=True)
            coef = np.zeros((keys.size, 2))
            np.add.at(coef, (inv, a), C.data)
            rr, cols = np.divmod(keys, self.n_vert)
            indptr = np.zeros(self.n_rot + 1, np.int64)
            np.cumsum(np.bincount(rr, minlength=self.n_rot), out=indptr[1:])
        rots = np.repeat(np.arange(self.n_rot, dtype=np.int64), np.diff(indptr))
        self._rows = (indptr, cols, coef)
        # the same pairs grouped by vertex (a stable sort keeps the rotations in order)
        order = np.argsort(cols, kind="stable")
        tptr = np.zeros(self.n_vert + 1, np.int64)
        np.cumsum(np.bincount(cols, minlength=self.n_vert), out=tptr[1:])
        self._cols = (tptr, rots[order], np.ascontiguousarray(coef[order]))
        self.nnz = cols.size

    def _positions(self, U):
        U = np.asarray(U, dtype=np.float64)
        if U.ndim != 2 or U.shape[0] != self.n_vert or U.shape[1] not in (2, 3):
            raise ValueError(f"U has shape {U.shape}; expected ({self.n_vert}, 2) or ({self.n_vert}, 3)")
        return np.ascontiguousarray(U[:, :2])

    def fit(self, U):
        """``(R, X)``: the 2 × 2 rotations nearest to ``X_r = S_rᵀ = Σ_j U_j c_rjᵀ`` (n_rot, 2, 2)
        and the ``X_r``; ``U`` (n_vert, 2), or (n_vert, 3) read in its first two columns."""
        U = self._positions(U)
        X = np.empty((self.n_rot, 2, 2))
        R = np.empty((self.n_rot, 2, 2))
        _run_pass(self.__dict__.setdefault("_choices", {}), "fit", self.n_rot, _fit2_ser,
                  _fit2_par, *self._rows, U, X, R)
        return R, X

    def covariances(self, U) -> np.ndarray:
        """(n_rot, 2, 2) ``X_r``."""
        return self.fit(U)[1]

    def rhs(self, R, rows=None, scale=1.0, minus=None) -> np.ndarray:
        """(n_vert, 2) ``b_j = Σ_r R_r c_rj``, ``R`` (n_rot, 2, 2); with ``rows`` (k,) only
        those vertices, in that order, (k, 2): ``scale · b_rows − minus`` (``minus`` (k, 2),
        optional) in the same pass — the global step's right-hand side of the free vertices."""
        R = np.ascontiguousarray(R, dtype=np.float64)
        if R.shape != (self.n_rot, 2, 2):
            raise ValueError(f"R has shape {R.shape}; expected ({self.n_rot}, 2, 2)")
        if rows is None:
            rows = np.arange(self.n_vert, dtype=np.int64)
        rows = np.ascontiguousarray(rows, dtype=np.int64)
        sub = np.zeros((0, 2)) if minus is None else np.ascontiguousarray(minus, dtype=np.float64)
        if minus is not None and sub.shape != (rows.size, 2):
            raise ValueError(f"minus has shape {sub.shape}; expected ({rows.size}, 2)")
        b = np.empty((rows.size, 2))
        _run_pass(self.__dict__.setdefault("_choices", {}), ("rhs", rows.size), rows.size,
                  _rhs2_ser, _rhs2_par, *self._cols, R, rows, float(scale), sub,
                  minus is not None, b)
        return b


@numba.njit(cache=True, inline="always")
def _fit2_row(r, indptr, indices, coef, U, X, R):
    x00 = x01 = x10 = x11 = 0.0
    for p in range(indptr[r], indptr[r + 1]):
        j = indices[p]
        u0, u1 = U[j, 0], U[j, 1]
        c0, c1 = coef[p, 0], coef[p, 1]
        x00 += u0 * c0
        x01 += u0 * c1
        x10 += u1 * c0
        x11 += u1 * c1
    X[r, 0, 0], X[r, 0, 1], X[r, 1, 0], X[r, 1, 1] = x00, x01, x10, x11
    # the rotation by atan2(s, c): (c, s) normalised, no trigonometry (identity for X = 0)
    c, s = x00 + x11, x10 - x01
    h = np.hypot(c, s)
    if h > 0.0:
        c, s = c / h, s / h
    else:
        c, s = 1.0, 0.0
    R[r, 0, 0], R[r, 0, 1], R[r, 1, 0], R[r, 1, 1] = c, -s, s, c


@numba.njit(cache=True)
def _fit2_ser(indptr, indices, coef, U, X, R):
    for r in range(indptr.size - 1):
        _fit2_row(r, indptr, indices, coef, U, X, R)


@numba.njit(cache=True, parallel=True)
def _fit2_par(indptr, indices, coef, U, X, R):
    for r in numba.prange(indptr.size - 1):
        _fit2_row(r, indptr, indices, coef, U, X, R)


@numba.njit(cache=True, inline="always")
def _rhs2_row(i, indptr, rots, coef, R, rows, scale, sub, has_sub, b):
    j = rows[i]
    b0 = b1 = 0.0
    for p in range(indptr[j], indptr[j + 1]):
        Rr = R[rots[p]]
        c0, c1 = coef[p, 0], coef[p, 1]
        b0 += Rr[0, 0] * c0 + Rr[0, 1] * c1
        b1 += Rr[1, 0] * c0 + Rr[1, 1] * c1
    b0 *= scale
    b1 *= scale
    if has_sub:
        b0 -= sub[i, 0]
        b1 -= sub[i, 1]
    b[i, 0], b[i, 1] = b0, b1


@numba.njit(cache=True)
def _rhs2_ser(indptr, rots, coef, R, rows, scale, sub, has_sub, b):
    for i in range(rows.size):
        _rhs2_row(i, indptr, rots, coef, R, rows, scale, sub, has_sub, b)


@numba.njit(cache=True, parallel=True)
def _rhs2_par(indptr, rots, coef, R, rows, scale, sub, has_sub, b):
    for i in numba.prange(rows.size):
        _rhs2_row(i, indptr, rots, coef, R, rows, scale, sub, has_sub, b)


def csr_quadratic2(A, U) -> float:
    """``tr(U₂ᵀ A U₂)`` of the first two columns of ``U`` (n, 2) or (n, 3): :func:`csr_quadratic`
    for planar positions (one pass, row terms summed in a fixed order)."""
    A = A if sp.isspmatrix_csr(A) or isinstance(A, sp.csr_array) else sp.csr_matrix(A)
    U = np.asarray(U, dtype=np.float64)
    if not U.flags.c_contiguous:
        U = np.ascontiguousarray(U)
    rows = np.empty(A.shape[0])
    _run_pass(_CHOICES, ("quad2", A.shape[0]), A.shape[0], _quad2_ser, _quad2_par, A.indptr,
              A.indices, A.data, U, rows)
    return float(np.sum(rows))


@numba.njit(cache=True, inline="always")
def _quad2_row(i, indptr, indices, data, U, out):
    a0 = a1 = 0.0
    for p in range(indptr[i], indptr[i + 1]):
        k = indices[p]
        d = data[p]
        a0 += d * U[k, 0]
        a1 += d * U[k, 1]
    out[i] = U[i, 0] * a0 + U[i, 1] * a1


@numba.njit(cache=True)
def _quad2_ser(indptr, indices, data, U, out):
    for i in range(indptr.size - 1):
        _quad2_row(i, indptr, indices, data, U, out)


@numba.njit(cache=True, parallel=True)
def _quad2_par(indptr, indices, data, U, out):
    for i in numba.prange(indptr.size - 1):
        _quad2_row(i, indptr, indices, data, U, out)
