"""The lower Cholesky factor of a sparse SPD matrix, for right-hand sides that are sparse.

``P Q Pᵀ = L Lᵀ`` (CHOLMOD's fill-reducing permutation ``P``). The forward solve
``L y = P e_h`` of a unit vector only touches the ancestors of ``P e_h`` in the
elimination tree of ``L`` (Gilbert's reach: the path from that row to the root), so

    y_h = L^{-1} P e_h       costs  Σ_{j on the path} nnz(L[:, j])

instead of ``nnz(L)`` — for a 2-D mesh of 164k vertices ~0.8M multiply-adds against 9.7M
(measured: path of ~1600 of the 164k columns). Gram blocks of the inverse are then products
of these sparse vectors: ``(Q^{-1})_{HH} = (L^{-1} P E_H)ᵀ (L^{-1} P E_H)``, with no full
back-substitution at all.

:class:`LowerFactor` does this for any lower-triangular CSC factor ``L`` with its
permutation; :class:`LowerCholesky` gets them from CHOLMOD (scikit-sparse) when it is
installed, otherwise from qdldl (a wheel: ``P Q Pᵀ = L̂ D L̂ᵀ`` with a unit ``L̂`` and AMD's
ordering, so ``L = L̂ D^{1/2}``; the same elimination tree, the same paths), and
:func:`lower_cholesky` returns ``None`` without either (:func:`solvers.backends.factor_backend`).
"""
from __future__ import annotations

import numba
import numpy as np
import scipy.sparse as sp

from .backends import factor_backend, has_cholmod, has_qdldl
from .cholesky import FactorizationError, note_factorization

__all__ = ["LowerFactor", "LowerCholesky", "lower_cholesky", "qdldl_factors", "unit_ldlt_solve"]


@numba.njit(cache=True)
def _union_of_paths(parent, start, mark):
    """Sorted union of the etree paths from every ``start`` to its root (``mark``: zeros,
    left as found)."""
    cnt = 0
    for k in range(start.size):
        p = start[k]
        while p >= 0 and mark[p] == 0:
            mark[p] = 1
            cnt += 1
            p = parent[p]
    out = np.empty(cnt, np.int64)
    q = 0
    for k in range(start.size):
        p = start[k]
        while p >= 0 and mark[p] == 1:
            mark[p] = 0
            out[q] = p
            q += 1
            p = parent[p]
    out.sort()
    return out


@numba.njit(cache=True)
def _forward_unit_block(indptr, indices, data, U, pos, start, W):
    """``W[:, k] = (L^{-1} e_{start[k]})[U]``. ``U`` is closed under etree parents, so every
    row a column of ``L`` in ``U`` touches is in ``U``; the columns near the root, shared by
    all paths, are read once for all right-hand sides."""
    l = start.size
    for k in range(l):
        W[pos[start[k]], k] = 1.0
    for t in range(U.size):
        j = U[t]
        d = data[indptr[j]]
        r = W[t]
        for c in range(l):
            r[c] /= d
        for s in range(indptr[j] + 1, indptr[j + 1]):
            v = data[s]
            ri = W[pos[indices[s]]]
            for c in range(l):
                ri[c] -= v * r[c]


@numba.njit(cache=True)
def _path_lengths(parent):
    """Number of nodes on the etree path from every node to its root (itself included);
    a parent always comes after its child, so one backward pass suffices."""
    n = parent.size
    depth = np.ones(n, np.int64)
    for j in range(n - 1, -1, -1):
        p = parent[j]
        if p >= 0:
            depth[j] = depth[p] + 1
    return depth


@numba.njit(cache=True)
def _forward_dense(indptr, indices, data, X):
    n, k = X.shape
    for j in range(n):
        d = data[indptr[j]]
        for c in range(k):
            X[j, c] /= d
        for s in range(indptr[j] + 1, indptr[j + 1]):
            i, v = indices[s], data[s]
            for c in range(k):
                X[i, c] -= v * X[j, c]


@numba.njit(cache=True)
def _unit_ldlt_solve(indptr, indices, data, d, X):
    """``X ← (L̂ D L̂ᵀ)^{-1} X`` in place, ``L̂`` unit lower triangular given by its strictly
    lower part (CSC), ``d`` its pivots."""
    n, k = X.shape
    for j in range(n):
        for s in range(indptr[j], indptr[j + 1]):
            i, v = indices[s], data[s]
            for c in range(k):
                X[i, c] -= v * X[j, c]
    for j in range(n):
        for c in range(k):
            X[j, c] /= d[j]
    for j in range(n - 1, -1, -1):
        for s in range(indptr[j], indptr[j + 1]):
            i, v = indices[s], data[s]
            for c in range(k):
                X[j, c] -= v * X[i, c]


@numba.njit(cache=True)
def _unit_ldlt_solve1(indptr, indices, data, d, x):
    """:func:`_unit_ldlt_solve` of one right-hand side (a vector: half the time of the
    (n, 1) block, whose inner loop does not vectorise)."""
    n = x.size
    for j in range(n):
        xj = x[j]
        for s in range(indptr[j], indptr[j + 1]):
            x[indices[s]] -= data[s] * xj
    for j in range(n):
        x[j] /= d[j]
    for j in range(n - 1, -1, -1):
        acc = x[j]
        for s in range(indptr[j], indptr[j + 1]):
            acc -= data[s] * x[indices[s]]
        x[j] = acc


def unit_ldlt_solve(Lu, d, perm, B) -> np.ndarray:
    """``x`` with ``Q x = B`` from ``Q[perm][:, perm] = (I + Lu) diag(d) (I + Lu)ᵀ``.

    Parameters
    ----------
    Lu : (n, n) sparse strictly lower-triangular CSC (the unit factor without its diagonal)
    d : (n,) pivots
    perm : (n,) int, the ordering (``(P x)[i] = x[perm[i]]``)
    B : (n,) or (n, k) right-hand sides

    Examples
    --------
    >>> import numpy as np, scipy.sparse as sp
    >>> Lu = sp.csc_matrix(np.array([[0.0, 0.0], [0.5, 0.0]]))
    >>> Q = np.array([[2.0, 1.0], [1.0, -1.5]])   # (I + Lu) diag(2, -2) (I + Lu)ᵀ
    >>> bool(np.allclose(Q @ unit_ldlt_solve(Lu, np.array([2.0, -2.0]), np.arange(2), [1.0, 2.0]), [1, 2]))
    True
    """
    B = np.asarray(B, dtype=np.float64)
    n = B.shape[0]
    X = np.ascontiguousarray(B[perm].reshape(n, -1))
    d = np.ascontiguousarray(d, dtype=np.float64)
    if X.shape[1] == 1:
        _unit_ldlt_solve1(Lu.indptr, Lu.indices, Lu.data, d, X[:, 0])
    else:
        _unit_ldlt_solve(Lu.indptr, Lu.indices, Lu.data, d, X)
    out = np.empty_like(X)
    out[perm] = X
    return out.reshape(B.shape)


def qdldl_factors(Q):
    """``(Lu, d, perm)`` with ``Q[perm][:, perm] = (I + Lu) diag(d) (I + Lu)ᵀ`` by qdldl
    (AMD ordering, no pivoting: for an indefinite ``Q`` the signs of ``d`` are its inertia
    by Sylvester's law, when the factorisation does not break down). ``Lu``: strictly lower
    CSC with sorted indices; its pattern is the symbolic factor's (qdldl stores what the
    elimination tree gives). ``RuntimeError`` / ``ValueError`` from qdldl when a pivot is
    exactly zero."""
    import qdldl

    Q = sp.csc_matrix(Q, dtype=np.float64)
    # qdldl reads the upper triangle and needs every diagonal entry stored
    n = Q.shape[0]
    C = sp.triu(Q, 1).tocoo()
    idx = np.arange(n)
    # coo → csc sums duplicates and keeps explicit zeros: a zero diagonal stays stored
    U = sp.csc_matrix((np.concatenate([C.data, Q.diagonal()]),
                       (np.concatenate([C.row, idx]), np.concatenate([C.col, idx]))), shape=(n, n))
    U.sort_indices()
    solver = qdldl.Solver(U, upper=True)
    Lu, d, perm = solver.factors()
    Lu = sp.csc_matrix(Lu)
    if not Lu.has_sorted_indices:
        Lu.sort_indices()
    return Lu, np.asarray(d, dtype=np.float64), np.asarray(perm, dtype=np.int64).reshape(n)


@numba.njit(cache=True)
def _first_unclosed(indptr, indices, parent, mark):
    """First column ``j`` whose rows below the diagonal are not all in ``{parent(j)} ∪
    rows(parent(j))``, or −1 (``mark``: zeros, left as found)."""
    n = parent.size
    for j in range(n):
        p = parent[j]
        if p < 0:
            continue
        for s in range(indptr[p], indptr[p + 1]):
            mark[indices[s]] = 1
        bad = False
        for s in range(indptr[j] + 2, indptr[j + 1]):  # below the first subdiagonal row
            if mark[indices[s]] == 0:
                bad = True
                break
        for s in range(indptr[p], indptr[p + 1]):
            mark[indices[s]] = 0
        if bad:
            return j
    return -1


class LowerFactor:
    """``P Q Pᵀ = L Lᵀ`` given ``L`` and ``P``, with the elimination tree of ``L``; see the
    module docstring.

    Parameters
    ----------
    L : (n, n) sparse lower-triangular matrix (CSC), nonzero diagonal. Its pattern must be
        that of a Cholesky factor: every column's rows below its first subdiagonal row
        ``parent(j)`` are rows of column ``parent(j)`` (the elimination tree reaches
        everything a forward solve touches). A sparse Cholesky factor with its structural
        zeros stored has it; an exact zero dropped from such a factor can break it, which is
        checked.
    perm : (n,) int, ``(P x)[i] = x[perm[i]]``, i.e. ``L Lᵀ = Q[perm][:, perm]``.
    check : verify the shapes, ``perm`` and the pattern of ``L`` (one pass over it).

    Attributes
    ----------
    perm : (n,) int, ``(P x)[i] = x[perm[i]]``
    iperm : (n,) int, inverse of ``perm``: vertex ``h`` sits at row ``iperm[h]`` of ``L``
    parent : (n,) int, elimination-tree parent of every column (−1 at a root)

    Examples
    --------
    >>> import numpy as np, scipy.sparse as sp
    >>> Q = np.array([[4.0, 1.0, 0.0], [1.0, 3.0, 1.0], [0.0, 1.0, 2.0]])
    >>> perm = np.array([2, 0, 1])
    >>> L = sp.csc_matrix(np.linalg.cholesky(Q[np.ix_(perm, perm)]))
    >>> bool(np.allclose(LowerFactor(L, perm).inverse_block([0, 2]),
    ...                  np.linalg.inv(Q)[np.ix_([0, 2], [0, 2])]))
    True
    """

    def __init__(self, L, perm, check: bool = True):
        L = sp.csc_matrix(L, dtype=np.float64)
        if not L.has_sorted_indices:
            L = L.sorted_indices()  # a copy: the caller's L stays as it was
        n = L.shape[0]
        perm = np.asarray(perm, dtype=np.int64).ravel()
        if check:
            if L.shape != (n, n):
                raise ValueError(f"L must be square, got shape {L.shape}")
            if perm.size != n or not np.array_equal(np.sort(perm), np.arange(n)):
                raise ValueError(f"perm must be a permutation of 0..{n - 1}")
        self.n = n
        self.perm = perm
        self.iperm = np.empty_like(self.perm)
        self.iperm[self.perm] = np.arange(self.n)
        self._ip = L.indptr.astype(np.int64)
        self._ix = L.indices.astype(np.int32)  # 4 bytes per entry of L: 39 MB less at 164k
        self._dx = np.ascontiguousarray(L.data)
        self.nnz = int(L.nnz)
        self.parent = np.full(self.n, -1, np.int64)
        below = np.diff(self._ip) > 1
        self.parent[below] = self._ix[self._ip[:-1][below] + 1]  # first subdiagonal row
        self._mark = np.zeros(self.n, np.int8)
        self._pos = np.zeros(self.n, np.int64)
        self._depth = None
        if check:
            self._check_pattern()

    def _check_pattern(self):
        """``ValueError`` unless ``L`` is lower triangular (its diagonal first in every
        sorted column) with the pattern of a Cholesky factor (see the class docstring)."""
        ip, ix = self._ip, self._ix
        has = np.diff(ip) > 0
        if not np.all(has) or np.any(ix[ip[:-1][has]] != np.arange(self.n)[has]):
            raise ValueError("L must be lower triangular with a stored diagonal")
        if np.any(self._dx[ip[:-1]] == 0):
            raise ValueError("L has a zero on its diagonal")
        j = _first_unclosed(ip, ix, self.parent, self._mark)
        if j >= 0:
            raise ValueError(
                f"column {j} of L has rows outside its elimination-tree parent's column "
                f"{int(self.parent[j])}: not the pattern of a Cholesky factor (store the "
                "structural zeros)")

    #: right-hand sides solved together (bounds the dense |union of paths| × chunk block)
    chunk = 64

    def path_lengths(self) -> np.ndarray:
        """(n,) number of columns on the etree path from every column of ``L`` to its root
        (the nonzeros of ``L^{-1} e_j``, at most), computed once."""
        if self._depth is None:
            self._depth = _path_lengths(self.parent)
        return self._depth

    def forward_unit_nnz(self, rows) -> int:
        """Upper bound of the nonzeros of :meth:`forward_unit` ``(rows)``: the summed etree
        path lengths (what its memory grows with)."""
        rows = np.asarray(rows, dtype=np.int64).ravel()
        return int(self.path_lengths()[self.iperm[rows]].sum())

    def forward_unit(self, rows) -> sp.csc_matrix:
        """``L^{-1} P E_rows`` (n × len(rows), rows of ``L``'s ordering), sparse: column
        ``k`` is supported on the etree path from ``iperm[rows[k]]`` to the root."""
        rows = np.asarray(rows, dtype=np.int64).ravel()
        parts = []
        for c0 in range(0, rows.size, self.chunk):
            start = self.iperm[rows[c0:c0 + self.chunk]]
            U = _union_of_paths(self.parent, start, self._mark)
            self._pos[U] = np.arange(U.size)
            W = np.zeros((U.size, start.size))
            _forward_unit_block(self._ip, self._ix, self._dx, U, self._pos, start, W)
            ptr = np.arange(0, (start.size + 1) * U.size, U.size, dtype=np.int64)
            part = sp.csc_matrix((W.T.ravel(), np.tile(U, start.size), ptr),
                                 shape=(self.n, start.size))
            # column k is zero off its own path: drop the rest of the union now (with many
            # right-hand sides the union is far larger than a path, and keeping it dense
            # made Y grow as l × |union| instead of Σ path lengths)
            part.eliminate_zeros()
            parts.append(part)
        if not parts:
            return sp.csc_matrix((self.n, 0))
        return sp.hstack(parts, format="csc")

    def forward(self, B) -> np.ndarray:
        """``L^{-1} P B`` for a dense (n,) or (n, k) ``B`` (rows of ``L``'s ordering)."""
        B = np.asarray(B, dtype=np.float64)
        X = np.ascontiguousarray(B[self.perm].reshape(self.n, -1))
        _forward_dense(self._ip, self._ix, self._dx, X)
        return X.reshape(B.shape)

    def inverse_block(self, rows) -> np.ndarray:
        """``(Q^{-1})[rows, rows]`` from sparse forward solves only (l × l)."""
        Y = self.forward_unit(rows)
        G = (Y.T @ Y).toarray()
        return 0.5 * (G + G.T)


class LowerCholesky(LowerFactor):
    """``P Q Pᵀ = L Lᵀ`` by CHOLMOD or qdldl (fill-reducing ``P``), as a :class:`LowerFactor`.

    Parameters
    ----------
    Q : (n, n) sparse SPD matrix.
    backend : ``"cholmod"``, ``"qdldl"``, or ``None``: :func:`solvers.backends.factor_backend`.

    Attributes
    ----------
    backend : the library that made ``L``.

    Examples
    --------
    >>> import numpy as np, scipy.sparse as sp
    >>> Q = sp.diags([[-1.0] * 4, [3.0] * 5, [-1.0] * 4], [-1, 0, 1]).tocsc()
    >>> lc = lower_cholesky(Q)  # None without CHOLMOD
    >>> H = np.array([1, 3])
    >>> lc is None or bool(np.allclose(lc.inverse_block(H), np.linalg.inv(Q.toarray())[np.ix_(H, H)]))
    True
    """

    def __init__(self, Q, backend: str | None = None):
        backend = backend or factor_backend()
        Q = sp.csc_matrix(Q, dtype=np.float64)
        if backend == "qdldl":
            self._init_qdldl(Q)
            return
        if backend is not None and backend != "cholmod":
            raise ValueError(f"unknown LowerCholesky backend {backend!r} (cholmod, qdldl)")
        if not has_cholmod():
            raise ImportError("LowerCholesky needs scikit-sparse (CHOLMOD) or qdldl, which are "
                              "not installed or hidden by ARAP_GLE_NO_CHOLMOD / ARAP_GLE_NO_QDLDL; "
                              "see lower_cholesky")
        from sksparse.cholmod import CholmodNotPositiveDefiniteError, cholesky

        self.backend = "cholmod"
        note_factorization()
        try:
            f = cholesky(Q)
        except CholmodNotPositiveDefiniteError as exc:
            raise FactorizationError(f"matrix is not positive definite: {exc}") from exc
        # CHOLMOD's L keeps its structural zeros: the pattern is a Cholesky factor's, and
        # checking it would cost a pass over nnz(L) for nothing
        L = f.L().tocsc()
        L.sort_indices()  # in place: no second copy of L
        super().__init__(L, f.P(), check=False)

    def _init_qdldl(self, Q):
        if not has_qdldl():
            raise ImportError("backend 'qdldl' needs the qdldl wheel (pip install qdldl), which "
                              "is not installed or hidden by ARAP_GLE_NO_QDLDL")
        self.backend = "qdldl"
        n = Q.shape[0]
        note_factorization()
        if n and np.any(Q.diagonal() <= 0):
            raise FactorizationError("matrix is not positive definite (non-positive diagonal)")
        try:
            Lu, d, perm = qdldl_factors(Q)
        except (RuntimeError, ValueError) as exc:  # an exactly zero pivot
            raise FactorizationError(f"matrix is singular: {exc}") from exc
        # a pivot at round-off level is a singular matrix (e.g. an ungrounded Laplacian,
        # whose last pivot is ~1e-16 of the diagonal); an SPD one's pivots are bounded below
        # by its smallest eigenvalue, many orders above this
        tiny = 1e-13 * float(Q.diagonal().max()) if n else 0.0
        bad = ~(d > tiny) | ~np.isfinite(d)
        if np.any(bad):
            k = int(np.flatnonzero(bad)[0])
            what = "singular" if abs(d[k]) <= tiny else "not positive definite"
            raise FactorizationError(f"matrix is {what} (pivot {k} of the LDLᵀ is {d[k]:.3e})")
        # L = (I + Lu) D^{1/2}: the diagonal first in every column, then Lu's rows, scaled.
        # Lu keeps its structural zeros (qdldl fills the symbolic pattern), so the pattern
        # is a Cholesky factor's; it is checked all the same (one pass over nnz(L)), since
        # an exact zero dropped on the way would make the etree paths miss rows.
        sq = np.sqrt(d)
        cnt = np.diff(Lu.indptr) + 1
        indptr = np.concatenate([[0], np.cumsum(cnt)]).astype(np.int64)
        indices = np.empty(indptr[-1], np.int32)
        data = np.empty(indptr[-1], np.float64)
        first = indptr[:-1]
        indices[first] = np.arange(n)
        data[first] = sq
        rest = np.ones(indptr[-1], bool)
        rest[first] = False
        indices[rest] = Lu.indices
        data[rest] = Lu.data * np.repeat(sq, np.diff(Lu.indptr))
        L = sp.csc_matrix((data, indices, indptr), shape=(n, n))
        super().__init__(L, perm, check=True)


def lower_cholesky(Q):
    """:class:`LowerCholesky` of ``Q`` (CHOLMOD when installed, else qdldl), or ``None``
    when neither is available (:func:`solvers.backends.factor_backend`)."""
    if factor_backend() is None:
        return None
    return LowerCholesky(Q)
