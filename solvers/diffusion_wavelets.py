"""Diffusion wavelets (Coifman–Maggioni, Appl. Comput. Harmon. Anal. 21(1), 2006).

Pure numerical linear algebra on a symmetric diffusion operator ``T`` (n×n, spectrum in
[0, 1]); nothing here knows about meshes.

Levels and numbering (the paper's, and that of Maggioni's MATLAB code and ``vitali``)
-------------------------------------------------------------------------------------
``V_0 = R^n`` with the delta basis. For ``j >= 1``

    V_j = numerical range of T^(2^(j-1)) restricted to V_{j-1}   (at ``precision`` ε),
    W_j = orthogonal complement of V_j inside V_{j-1},

so ``R^n = W_1 ⊕ W_2 ⊕ … ⊕ W_m ⊕ V_m``. Level numbers start at 1: the functions of
``W_j`` are those that ``T^(2^(j-2))`` keeps and ``T^(2^(j-1))`` kills at precision ε
(``W_1``: killed by ``T`` itself). In terms of the spectrum of ``T`` (eigenvalues λ, taken
in absolute value), ``W_1`` is spanned by eigenvectors with ``λ <= ε`` and, for ``j >= 2``,

    W_j  <->  ε^(1/2^(j-2)) < λ <= ε^(1/2^(j-1)),           V_m  <->  λ > ε^(1/2^(m-1)).

Levels where ``T^(2^(j-1))`` still has full numerical rank on ``V_{j-1}`` give an empty
``W_j`` (for a lazy random walk the first few levels are empty; for ``I - τ M^{-1/2} A
M^{-1/2}`` they are not). The construction stops at the first level ``m`` at which
``dim V_m`` equals the numerical multiplicity of the eigenvalue 1 (the number of
eigenvalues ``> 1 - ε``, i.e. one function per connected component of T's graph, where
``T_m`` is numerically a projector), at ``max_levels``, or before a level that would kill
all of ``V_{m}`` (an operator whose top eigenvalue is below 1).

How it is computed
------------------
The rank-revealing step at level ``j`` needs the numerical range of the compressed
operator ``T_j = Φ_jᵀ T^(2^j) Φ_j``. We reveal it with a symmetric eigendecomposition, and
we do it once: ``T = Q Λ Qᵀ`` (dense LAPACK ``syevd``). In the eigen coordinates every
compressed operator is diagonal, ``T_j = diag(λ_i^(2^j))`` on the surviving eigenvectors,
so the dyadic squaring ``T_{j+1} = (T_j restricted to V_{j+1})²`` is exact and costs O(d_j),
a level of full numerical rank costs nothing (no wavelets, the operator is squared again),
and range and complement at every level come out orthonormal to machine precision and
exactly nested. Compared with the original column-pivoted Gram–Schmidt on the columns of
``T_j`` (which is what ``vitali`` implements) this replaces one O(d_j^3) orthogonalisation
per level, the full-rank early levels included, by a single O(n^3) eigendecomposition, and
it gives the *ideal* subspaces that the Gram–Schmidt construction approximates at
precision ε: ``W_j`` is exactly the spectral band above. (On the same kNN operator the two
trees have the same number of levels, level dims within a few functions, and subspaces
that agree to ~97% of the energy at the densest band and to within 1e-4 elsewhere, on a
482-point sphere.)

Locality. Eigenvectors are global. With ``localize=True`` (default) every level's basis is
replaced, inside its own subspace, by a localised orthonormal basis: the column-pivoted
Gram–Schmidt (LAPACK ``geqp3``) of the columns of that subspace's orthogonal projector,
which is the locality-preserving rank-revealing orthogonalisation of Coifman–Maggioni
applied to the exact subspace, with the pivot rule of SCDM (Damle, Lin & Ying 2015); see
:func:`localize_basis`. Functions of ``W_j`` and ``V_j`` become bumps whose width grows with
the level (median participation ratio on a 2000-point sphere: ~2 vertices in the first
non-empty wavelet level, ~40 one level up, ~100 the next, against ~600 for eigenvectors),
while the subspaces (and so every kernel ``Σ_j w_j P_{W_j}`` built from them) are
unchanged and orthogonality stays at machine precision. ``localize=False`` skips it
(roughly a third cheaper) and returns eigenvectors, smoothest first in each level.

Cost. Dense: O(n^2) memory (the basis is a dense n×n matrix, plus the eigenvectors while
building) and O(n^3) time, dominated by the eigendecomposition and, with ``localize``, the
pivoted QR of the largest level. Measured on a shared 2-core machine, single-threaded
OpenBLAS: n = 964: 0.2 s, 2000: 2.3 s, 4000: 17 s (12 s without localisation); 10^4 is
several minutes. Multithreaded OpenBLAS is much slower than that when the cores are busy.
"""
from __future__ import annotations

from typing import Callable, Mapping, Sequence

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

__all__ = ["LevelTree", "WaveletTree", "diffusion_wavelets", "localize_basis", "wavelet_levels",
           "explicit_levels"]

# shared with solvers.diffusion_wavelets_sparse, which checks T the same way
#: max |T − Tᵀ| accepted, relative to max |T|
SYMMETRY_TOL = 1e-10
#: tolerance of the checks on the bounds of the spectrum of T
SPECTRUM_TOL = 1e-8
# After 2^127 squarings every |λ| <= 1 - 1e-16 is far below any precision: a hard cap that
# the stopping rule below always reaches first.
LEVEL_CAP = 128


# --------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------
def check_construction_args(precision, max_levels, progress):
    """``(ε, max_levels)`` validated, shared by both constructions (dense and sparse)."""
    eps = float(precision)
    if not 0.0 < eps < 1.0:
        raise ValueError(f"precision must lie in (0, 1), got {precision!r}")
    if max_levels is not None:
        if isinstance(max_levels, bool) or int(max_levels) != max_levels or max_levels < 0:
            raise ValueError(f"max_levels must be a non-negative integer or None, got "
                             f"{max_levels!r}")
        max_levels = int(max_levels)
    if progress is not None and not callable(progress):
        raise TypeError("progress must be callable(level, dim) or None")
    return eps, max_levels


def _dense_symmetric(T) -> np.ndarray:
    if sp.issparse(T):
        A = T.toarray()
    else:
        A = np.array(T, dtype=float, copy=True)
    A = np.asarray(A, dtype=np.float64)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f"T must be a square matrix, got shape {A.shape}")
    if A.shape[0] == 0:
        raise ValueError("T must not be empty")
    if not np.all(np.isfinite(A)):
        raise ValueError("T has non-finite entries")
    scale = max(float(np.max(np.abs(A))), 1e-300)
    asym = float(np.max(np.abs(A - A.T)))
    if asym > SYMMETRY_TOL * scale:
        raise ValueError(
            f"T must be symmetric (max |T - T^T| = {asym:.3g}); symmetrise a random walk "
            "D^-1 W as D^-1/2 W D^-1/2 first")
    A += A.T
    A *= 0.5
    return A


def _eigh(A: np.ndarray):
    """All eigenpairs of the symmetric ``A``, ascending (divide and conquer, MRRR fallback)."""
    try:
        return sla.eigh(A, driver="evd", check_finite=False, overwrite_a=False)
    except sla.LinAlgError:  # pragma: no cover - syevd did not converge
        return sla.eigh(A, driver="evr", check_finite=False)


def _fix_signs(Q: np.ndarray) -> np.ndarray:
    """Make the entry of largest magnitude of every column positive (in place)."""
    if Q.shape[1]:
        idx = np.argmax(np.abs(Q), axis=0)
        s = np.sign(Q[idx, np.arange(Q.shape[1])])
        s[s == 0] = 1.0
        Q *= s
    return Q


def localize_basis(Q: np.ndarray) -> np.ndarray:
    """Localised orthonormal basis of ``span(Q)``: pivoted Gram–Schmidt of its projector.

    ``Q`` is n×r with orthonormal columns; ``P = Q Qᵀ`` is the orthogonal projector onto
    its span and the columns of ``P`` are bumps centred at their vertex. Column-pivoted
    QR of ``Qᵀ`` (``Qᵀ Π = Q̃ R``, LAPACK ``geqp3``) is the rank-revealing, locality-
    preserving Gram–Schmidt of the columns of ``P`` that Coifman–Maggioni use: the pivots
    ``p_1, p_2, …`` are the vertices whose projector column has the largest residual, and
    the orthonormalised columns are ``Q Q̃ = Π Rᵀ`` — the transposed ``R`` factor itself, so
    no further product is needed. Function ``k`` vanishes at the earlier pivots
    ``p_1..p_{k-1}``; the pivot choice is that of SCDM (Damle, Lin & Ying 2015). The result
    spans ``span(Q)``, is orthonormal to the accuracy of ``Q`` (``R Rᵀ = Q̃ᵀ QᵀQ Q̃``), has
    its columns in pivot order (most independent first) and each column's largest entry
    positive.
    """
    Q = np.asarray(Q, dtype=np.float64)
    n, r = Q.shape
    if r == 0:
        return np.zeros((n, 0))
    if r == n:  # the whole space: the delta basis
        return np.eye(n)
    R, piv = sla.qr(Q.T, mode="r", pivoting=True, check_finite=False)
    X = np.empty((n, r))
    X[piv, :] = R[:r, :].T
    return _fix_signs(X)


# --------------------------------------------------------------------------------------
# levels, shared by both constructions
# --------------------------------------------------------------------------------------
def wavelet_levels(count_above: Callable[[float], int], n: int, eps: float, n_top: int,
                   max_levels: int | None,
                   progress: Callable[[int, int], None] | None = None):
    """The level loop of both constructions (dense and sparse): ``(θ, dims V)``.

    Level ``j`` keeps the directions with ``λ > θ_j = ε^(1/2^(j-1))`` (``T^(2^(j-1))``
    above ε; module docstring), so ``dim V_j = count_above(θ_j)``. The loop stops before a
    level that would keep nothing, after the level at which ``dim V_j <= n_top`` (the
    numerical multiplicity of the eigenvalue 1: ``T_j`` is then a projector), or after
    ``max_levels`` (and :data:`LEVEL_CAP`) levels.

    Parameters
    ----------
    count_above : callable ``θ -> #{λ(T) > θ}`` (by the eigenvalues, or by inertia)
    n : int, the dimension (``dim V_0``)
    eps : float, the precision ε
    n_top : int, ``#{λ > 1 − ε}``
    max_levels : int or None
    progress : optional ``progress(j, dim V_j)`` after every level

    Returns
    -------
    thresholds : list of m floats, ``θ_1..θ_m``
    vdims : list of m + 1 ints, ``dim V_0 = n, dim V_1, …, dim V_m``

    Examples
    --------
    >>> lam = np.array([0.0, 0.5, 0.9, 1.0])
    >>> th, vd = wavelet_levels(lambda t: int(np.sum(lam > t)), 4, 1e-6, 1, None)
    >>> vd
    [4, 3, 3, 3, 3, 3, 2, 2, 2, 1]
    """
    cap = LEVEL_CAP if max_levels is None else min(max_levels, LEVEL_CAP)
    thresholds, vdims = [], [int(n)]
    while len(thresholds) < cap:
        th = eps ** (0.5 ** len(thresholds))          # θ_{j+1}
        d = int(count_above(th))
        if d == 0:
            break  # T_j kills all of V_j: V_j is the coarsest space
        thresholds.append(th)
        vdims.append(d)
        if progress is not None:
            progress(len(thresholds), d)
        if d <= n_top:
            break  # T_j is numerically a projector onto the top eigenspace
    return thresholds, vdims


def check_thresholds(thresholds) -> list[float]:
    """Explicit level thresholds ``θ_1 < θ_2 < … < θ_m`` (finite, strictly increasing,
    below 1), as floats; shared by both constructions."""
    th = np.asarray(thresholds, dtype=np.float64).ravel()
    if th.size < 1 or not np.all(np.isfinite(th)) or np.any(np.diff(th) <= 0) or th[-1] >= 1.0:
        raise ValueError(f"thresholds must be finite, strictly increasing and below 1, got "
                         f"{th.tolist()}")
    return [float(x) for x in th]


def explicit_levels(count_above: Callable[[float], int], n: int, thresholds,
                    progress: Callable[[int, int], None] | None = None):
    """``(θ, dims V)`` for given thresholds: ``dim V_j = count_above(θ_j)``, no stopping rule.

    The level loop of :func:`wavelet_levels` with the thresholds chosen by the caller (the
    heat construction of :mod:`arap_gle.kernels.heat` maps physical diffusion times to
    thresholds on ``T``); empty levels are kept, so level ``j`` always means ``θ_j``.

    >>> lam = np.array([0.0, 0.5, 0.9, 1.0])
    >>> explicit_levels(lambda t: int(np.sum(lam > t)), 4, [-0.5, 0.6, 0.95])
    ([-0.5, 0.6, 0.95], [4, 4, 2, 1])
    """
    thresholds = check_thresholds(thresholds)
    vdims = [int(n)]
    for j, th in enumerate(thresholds, start=1):
        vdims.append(int(count_above(th)))
        if progress is not None:
            progress(j, vdims[-1])
    return thresholds, vdims


class LevelTree:
    """What both wavelet trees share: the level structure ``R^n = W_1 ⊕ … ⊕ W_m ⊕ V_m``
    from the level dims, and the per-level kernel weights.

    Sets ``n``, ``n_levels`` (``m``) and the block offsets of the columns ``W_1, …, W_m,
    V_m``; :class:`WaveletTree` and
    :class:`solvers.diffusion_wavelets_sparse.SparseWaveletTree` build on it.
    """

    def _set_levels(self, level_dims, n: int) -> None:
        dims = np.asarray(level_dims, dtype=np.int64).ravel()
        if dims.size < 1 or np.any(dims < 0) or int(dims.sum()) != n:
            raise ValueError(f"level dims {dims.tolist()} must be >= 0 and sum to n = {n}")
        self._dims = dims
        self._off = np.concatenate([[0], np.cumsum(dims)]).astype(np.int64)
        self.n = int(n)
        self.n_levels = int(dims.size - 1)

    def level_dims(self) -> list[int]:
        """``[dim W_1, …, dim W_m, dim V_m]`` (sums to n; empty levels give 0)."""
        return [int(d) for d in self._dims]

    def levels(self) -> np.ndarray:
        """Level of every basis column: ``W_j -> j`` (1-based), ``V_m -> m``."""
        lv = np.repeat(np.arange(1, self.n_levels + 2, dtype=np.int64), self._dims)
        lv[lv == self.n_levels + 1] = self.n_levels
        return lv

    def scaling_dims(self) -> list[int]:
        """``[dim V_0, …, dim V_m]``."""
        return [self.n - int(self._off[j]) for j in range(self.n_levels + 1)]

    def _columns_of(self, Y):
        """``(Y as n × l float64, whether Y was a vector)``; checks its rows."""
        Y = np.asarray(Y, dtype=np.float64)
        vec = Y.ndim == 1
        Y2 = Y[:, None] if vec else Y
        if Y2.ndim != 2 or Y2.shape[0] != self.n:
            raise ValueError(f"Y must have {self.n} rows, got shape {Y.shape}")
        return Y2, vec

    def _block_weights(self, weights_per_level) -> np.ndarray:
        """The weight of every block ``W_1, …, W_m, V_m`` from ``m`` per-level weights
        (``V_m`` shares level m's) or ``m + 1``."""
        w = np.asarray(weights_per_level, dtype=np.float64).ravel()
        m = self.n_levels
        if w.size == m + 1:
            return w
        if w.size == m and m > 0:
            return np.append(w, w[-1])  # V_m is level m
        raise ValueError(
            f"weights_per_level needs {m} entries (levels 1..m, V_m shares level m's "
            f"weight) or {m + 1} (the last one for V_m), got {w.size}")


# --------------------------------------------------------------------------------------
# the tree
# --------------------------------------------------------------------------------------
class WaveletTree(LevelTree):
    """Diffusion wavelet basis ``R^n = W_1 ⊕ … ⊕ W_m ⊕ V_m`` (see the module docstring).

    The basis is stored as one dense n×n matrix (Fortran order, so every level's block is
    a contiguous n×d_j slice) with columns ordered ``W_1, W_2, …, W_m, V_m``.

    Attributes
    ----------
    n : int
    n_levels : int
        ``m``; level numbers run 1..m.
    precision : float
    localized : bool
    eigenvalues : ndarray (n,)
        The eigenvalues of ``T`` grouped like the columns of :meth:`basis`: the entries of
        a level's block are the eigenvalues whose eigenvectors span that level (they are
        the columns' Rayleigh quotients only when ``localized`` is False).
    """

    def __init__(self, basis: np.ndarray, level_dims: Sequence[int], precision: float,
                 localized: bool, eigenvalues: np.ndarray | None = None):
        B = np.asfortranarray(np.asarray(basis, dtype=np.float64))
        n = B.shape[0]
        if B.ndim != 2 or B.shape[1] != n:
            raise ValueError(f"basis must be n×n, got {B.shape}")
        self._set_levels(level_dims, n)
        self._B = B
        self._B.flags.writeable = False
        self.precision = float(precision)
        self.localized = bool(localized)
        if eigenvalues is None:
            eigenvalues = np.full(n, np.nan)
        self.eigenvalues = np.asarray(eigenvalues, dtype=np.float64).ravel()
        self._scaling_cache: dict[int, np.ndarray] = {}

    # ---- structure (level_dims, levels, scaling_dims: LevelTree) -----------------------
    def basis(self) -> np.ndarray:
        """The n×n orthonormal basis, columns ``W_1, …, W_m, V_m`` (read-only view)."""
        return self._B

    def wavelets(self, j: int) -> np.ndarray:
        """The n×dim W_j orthonormal wavelet block (``1 <= j <= m``; read-only view)."""
        if not 1 <= j <= self.n_levels:
            raise IndexError(f"wavelet level {j} outside 1..{self.n_levels}")
        return self._B[:, self._off[j - 1]:self._off[j]]

    def block(self, k: int) -> np.ndarray:
        """Block ``k`` of :meth:`basis` (``k = 0..m-1``: ``W_{k+1}``; ``k = m``: ``V_m``)."""
        if not 0 <= k <= self.n_levels:
            raise IndexError(f"block {k} outside 0..{self.n_levels}")
        return self._B[:, self._off[k]:self._off[k + 1]]

    def scaling(self, j: int) -> np.ndarray:
        """n×dim V_j orthonormal scaling basis of ``V_j`` (``0 <= j <= m``).

        ``V_j = W_{j+1} ⊕ … ⊕ W_m ⊕ V_m``. With ``localized`` the returned functions are
        the localised scaling functions of ``V_j`` (:func:`localize_basis`) (the delta basis when
        ``V_j = R^n``, as for ``V_0``), computed on first request and cached; otherwise
        the columns ``W_{j+1}, …, V_m`` of :meth:`basis`. ``scaling(m)`` is the ``V_m``
        block either way.
        """
        if not 0 <= j <= self.n_levels:
            raise IndexError(f"scaling level {j} outside 0..{self.n_levels}")
        Q = self._B[:, self._off[j]:]
        if not self.localized or j == self.n_levels:
            return Q
        if j not in self._scaling_cache:
            S = localize_basis(Q)
            S.flags.writeable = False
            self._scaling_cache[j] = S
        return self._scaling_cache[j]

    # ---- kernels ---------------------------------------------------------------------
    def apply_kernel(self, weights_per_level, Y: np.ndarray) -> np.ndarray:
        """``B diag(w) Bᵀ Y`` with ``w`` constant on every level, level by level.

        ``weights_per_level``: the kernel's diagonal ``1/μ`` per level, ``m`` entries for
        levels 1..m (``V_m`` takes level m's) or ``m + 1`` (last for ``V_m``). For the
        paper's penalties ``μ = 1/j^α`` pass ``j^α``. Computes ``Σ_j w_j B_j (B_jᵀ Y)``
        over the non-empty levels with non-zero weight; ``Y`` is (n,) or n×l. O(n·n_w·l)
        where n_w is the number of columns with non-zero weight; nothing n×n is formed.
        """
        Y2, vec = self._columns_of(Y)
        w = self._block_weights(weights_per_level)
        out = np.zeros((self.n, Y2.shape[1]))
        for k in range(self.n_levels + 1):
            if self._dims[k] == 0 or w[k] == 0.0:
                continue
            Bk = self._B[:, self._off[k]:self._off[k + 1]]
            out += Bk @ (w[k] * (Bk.T @ Y2))
        return out[:, 0] if vec else out

    def kernel_columns(self, weights_per_level, rows) -> np.ndarray:
        """Columns ``K[:, rows]`` of ``K = B diag(w) Bᵀ`` (n×len(rows)), e.g. ``K_{:,H}``.

        Same as ``apply_kernel(w, I[:, rows])`` without the ``Bᵀ Y`` product:
        ``Σ_j w_j B_j B_j[rows]ᵀ``.
        """
        rows = np.asarray(rows, dtype=np.int64).ravel()
        w = self._block_weights(weights_per_level)
        out = np.zeros((self.n, rows.size))
        for k in range(self.n_levels + 1):
            if self._dims[k] == 0 or w[k] == 0.0:
                continue
            Bk = self._B[:, self._off[k]:self._off[k + 1]]
            out += Bk @ (w[k] * Bk[rows].T)
        return out

    # ---- persistence -------------------------------------------------------------------
    def to_dict(self) -> dict[str, np.ndarray]:
        """Arrays only, for ``np.savez(path, **tree.to_dict())``."""
        return {
            "basis": np.ascontiguousarray(self._B),
            "level_dims": self._dims.copy(),
            "precision": np.array(self.precision),
            "localized": np.array(self.localized),
            "eigenvalues": self.eigenvalues.copy(),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, np.ndarray]) -> "WaveletTree":
        """Inverse of :meth:`to_dict` (accepts the ``NpzFile`` that ``np.load`` returns)."""
        return cls(np.asarray(d["basis"]), np.asarray(d["level_dims"]),
                   float(np.asarray(d["precision"])), bool(np.asarray(d["localized"])),
                   np.asarray(d["eigenvalues"]) if "eigenvalues" in d else None)

    def __repr__(self) -> str:
        return (f"WaveletTree(n={self.n}, n_levels={self.n_levels}, "
                f"level_dims={self.level_dims()}, precision={self.precision:g}, "
                f"localized={self.localized})")


# --------------------------------------------------------------------------------------
# construction
# --------------------------------------------------------------------------------------
def diffusion_wavelets(T, precision: float = 1e-6, max_levels: int | None = None,
                       progress: Callable[[int, int], None] | None = None, *,
                       localize: bool = True, thresholds=None) -> WaveletTree:
    """Diffusion wavelet tree of the symmetric operator ``T`` (spectrum in [0, 1]).

    Parameters
    ----------
    T : (n, n) scipy sparse matrix or array, symmetric, eigenvalues in [0, 1] (values in
        [-1, 0) are accepted and act through their absolute value).
    precision : ε in (0, 1): a direction is in the numerical range of ``T^(2^(j-1))`` on
        ``V_{j-1}`` when that operator's eigenvalue there exceeds ε.
    max_levels : stop after this many levels (``None``: until one function per connected
        component remains). ``0`` gives ``m = 0`` and the delta basis of ``V_0``.
    progress : optional ``progress(level, dim V_level)``, called after every level.
    localize : replace each level's basis by localised functions (pivoted Gram–Schmidt of
        the level's projector, :func:`localize_basis`); see the module
        docstring. The subspaces do not depend on it.
    thresholds : optional increasing ``θ_1 < … < θ_m`` (below 1; values <= 0 give empty
        levels) replacing the rule ``θ_j = ε^(1/2^(j-1))`` and its stopping rules
        (:func:`explicit_levels`): ``W_j <-> θ_{j-1} < λ <= θ_j``, ``V_m <-> λ > θ_m``.
        ``max_levels`` is then ignored.

    Returns
    -------
    WaveletTree with ``level_dims() == [dim W_1, …, dim W_m, dim V_m]``.
    """
    eps, max_levels = check_construction_args(precision, max_levels, progress)

    A = _dense_symmetric(T)
    n = A.shape[0]
    lam, Q = _eigh(A)
    del A
    if lam[-1] > 1.0 + SPECTRUM_TOL or lam[0] < -1.0 - SPECTRUM_TOL:
        raise ValueError(f"the spectrum of T must lie in [0, 1]; found "
                         f"[{lam[0]:.6g}, {lam[-1]:.6g}]")
    a = np.minimum(np.abs(lam), 1.0)
    # numerical multiplicity of the eigenvalue 1: one per connected component
    n_top = int(np.count_nonzero(a > 1.0 - eps))
    # the levels only decide which eigen-directions make up every level (dim V_j = #{a >
    # θ_j}); the bases are built below
    if thresholds is not None:
        # signed eigenvalues: an explicit threshold may lie at or below 0
        a = np.minimum(lam, 1.0)
        thresholds, vdims = explicit_levels(lambda th: int(np.count_nonzero(a > th)), n, thresholds)
    else:
        thresholds, vdims = wavelet_levels(lambda th: int(np.count_nonzero(a > th)), n, eps,
                                           n_top, max_levels)
    m = len(thresholds)
    bounds = [-np.inf] + thresholds
    groups = [np.flatnonzero((a > bounds[k]) & (a <= bounds[k + 1])) for k in range(m)]
    groups.append(np.flatnonzero(a > bounds[m]))  # W_1, ..., W_m, V_m
    dims = [int(g.size) for g in groups]
    B = np.empty((n, n), order="F")
    ev = np.empty(n)
    off = 0
    for k, g in enumerate(groups):
        # eigen indices are ascending: order each level from smooth to oscillating
        g = g[::-1]
        d = g.size
        if d:
            Qg = Q[:, g]
            B[:, off:off + d] = localize_basis(Qg) if localize else _fix_signs(Qg)
            ev[off:off + d] = lam[g]
        off += d
        # report level k+1 once W_{k+1} (and, for the last level, V_m) is built
        if progress is not None and (k + 1 < m or k == m) and m > 0:
            level = min(k + 1, m)
            progress(level, n - sum(dims[:level]))
    return WaveletTree(B, dims, eps, localize, ev)
