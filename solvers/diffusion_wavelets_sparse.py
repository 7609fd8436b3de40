"""Diffusion wavelet kernels without a dense eigendecomposition: the scalable construction.

Pure numerical linear algebra on a sparse symmetric diffusion operator ``T`` (n×n,
spectrum in [0, 1]); nothing here knows about meshes. This is the second construction
beside :mod:`solvers.diffusion_wavelets` (exact spectral bands from one dense ``eigh``:
O(n³) time, O(n²) memory), with the same levels, the same level numbering and the tree
interface that ``arap_gle.WaveletKernel`` uses. Memory is O(nnz(T) + n·r) with r a few
hundred at most; nothing n×n is formed above :data:`BASIS_MAX_N`.

What it computes, and why this way
----------------------------------
The dense construction defines the levels as spectral bands of ``T`` (module docstring of
:mod:`solvers.diffusion_wavelets`; ``θ_j = ε^(1/2^(j-1))``)::

    W_1 <-> λ <= θ_1,   W_j <-> θ_{j-1} < λ <= θ_j,   V_m <-> λ > θ_m,

and its localisation step changes the functions inside each level but not the subspaces.
A GLE kernel ``K = Σ_j w_j P_{W_j} + w_{m+1} P_{V_m}`` depends on the subspaces only, so it
is a function of the operator, ``K = g(T)`` with the step function
``g(λ) = w_1 + Σ_{j=1}^m (w_{j+1} − w_j) 1[λ > θ_j]`` (``w_{m+1}``: the weight of ``V_m``;
equivalently ``K = w_1 I + Σ_j (w_{j+1} − w_j) P_{V_j}``). This module builds exactly what
that needs, with sparse factorisations and sparse products only:

1. **Levels** (exact). ``dim V_j = #{λ > θ_j}`` is the inertia of ``T − θ_j I``: one sparse
   LDLᵀ (:class:`solvers.ldlt.ShiftedLDLT`: CHOLMOD, simplicial, one symbolic analysis for
   all levels; SuperLU without pivoting where CHOLMOD is absent) per level, Sylvester's
   law of inertia. The stopping rules are the dense construction's: ``V_m`` holds the
   numerical multiplicity of the eigenvalue 1 (``#{λ > 1 − ε}``, one per connected
   component), ``max_levels``, or the level before one that would keep nothing. So level
   count and level dims equal the dense tree's (up to eigenvalues within rounding of a
   threshold).
2. **Coarse and finest levels** (exact). The top ``dim V_{j1}`` eigenpairs (the coarse,
   smooth levels, ``dim V_{j1} <= deflate_max``) and the bottom ``#{λ <= θ_{j0}}``
   eigenpairs (the finest levels, when few) are computed by shift-invert Lanczos
   (``eigsh`` with the same LDLᵀ of ``T − σI``, ``σ`` outside the spectrum). They are
   the small levels with the narrowest bands (near λ = 1 the thresholds crowd: ``1 − θ_j
   ≈ 2^{1-j} ln(1/ε)``), which no low-degree polynomial resolves; on them ``g`` is exact.
3. **The bulk levels** (approximate, converging). On the complement of those eigenvectors
   ``g(T)`` is a Chebyshev expansion of degree ``degree`` (default 300) on the spectral
   interval ``[lb, 1]`` (``lb`` the largest threshold with no eigenvalue below it, a bound
   from the inertia; a sub-interval would amplify the round-off of the deflated parts like
   ``T_k(x)``, ``|x| > 1``), with Jackson damping: the effective weight is monotone in λ
   and stays between the neighbouring levels' weights (no Gibbs overshoot). It is applied
   by the three-term recurrence with sparse products ``T X``; the thresholds resolved by
   the exact ends are left out of the series. An eigenvector whose eigenvalue lies within
   the transition width (≈ 1e-3 at degree 300) of an interior threshold gets a weight
   between its level's and the neighbour's; farther than 0.01 from every threshold the
   weight is its level's to < 7e-3 relative. Raising ``degree`` converges to the dense
   kernel (everything deflated, ``deflate_max >= n``, is the dense kernel to round-off).

Measured: ``arap-gle bench wavelets-sparse`` (``docs/results/wavelets.md``: build time,
``K[:, H]`` time, peak memory and the kernel error ``max|K_sparse[:,H] − K_dense[:,H]| /
max|K_dense[:,H]|`` against :mod:`solvers.diffusion_wavelets`, 964 to 100k vertices, kNN
and mesh operators). The kernel error is that of the eigenvectors nearest a threshold: on the
10^4 mesh it comes from a few near-degenerate eigenvalues 2e-4 .. 2e-3 from θ_4, θ_6, θ_7
and θ_9 (weight errors 10–30% on those functions, every other weight exact to <1e-3);
their level in the dense tree is itself decided by perturbations of that size, and a
higher ``degree`` reduces it only slowly (1.4e-2 at degree 3000). The function of T is
exact otherwise: the error has no part off T's eigenbasis diagonal (< 1e-10). Most of the
time above 10^4 is the shift-invert Lanczos for the ~150–200 exact coarse eigenpairs and the
~20 sparse LDLᵀ factorisations.

``K[:, H]`` thus costs ``degree`` sparse products with ``|H|`` columns plus O(n·r·|H|):
O(degree · nnz(T) · |H|), linear in n. The construction (1–2) is O(levels) sparse
factorisations plus one Lanczos run for r vectors.

What it does not give: localised wavelet *functions* at large n. :meth:`basis` and
:meth:`block` (small n only) return the dense construction's localised basis of the same
levels (computed on request); at large n only kernels (``kernel_columns``,
``kernel_block``, ``apply_columns``, ``apply_kernel``) are available. A sparse
Coifman–Maggioni Gram–Schmidt in compressed coordinates (numba, pivoted, thresholded) was
tried first and rejected: on both operators it filled in (Q columns
essentially dense at n = 642 with drop 1e-8) or, thresholded harder, lost orthogonality
(‖ΦᵀΦ − I‖ ≈ 0.03–0.9 at drop 1e-4) and the level structure.
"""
from __future__ import annotations

import time
from typing import Callable, Mapping

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .diffusion_wavelets import (SPECTRUM_TOL, SYMMETRY_TOL, LevelTree, check_construction_args,
                                 explicit_levels, wavelet_levels)
from .ldlt import ShiftedLDLT, SingularShift

__all__ = ["SparseWaveletTree", "diffusion_wavelets_sparse", "spectral_counts", "jackson_step_series"]

#: basis() / block() densify: refused above this many vertices
BASIS_MAX_N = 5000


# --------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------
def _check_T(T) -> sp.csc_matrix:
    if not sp.issparse(T):
        A = np.asarray(T, dtype=np.float64)
        if A.ndim != 2:
            raise ValueError(f"T must be a square matrix, got shape {A.shape}")
        T = sp.csc_matrix(A)
    if T.shape[0] != T.shape[1]:
        raise ValueError(f"T must be a square matrix, got shape {T.shape}")
    if T.shape[0] < 2:
        raise ValueError(f"T must be at least 2×2, got shape {T.shape}")
    T = sp.csc_matrix(T, dtype=np.float64)
    if not np.all(np.isfinite(T.data)):
        raise ValueError("T has non-finite entries")
    scale = max(float(np.max(np.abs(T.data))) if T.nnz else 0.0, 1e-300)
    D = (T - T.T).tocsc()
    asym = float(np.max(np.abs(D.data))) if D.nnz else 0.0
    if asym > SYMMETRY_TOL * scale:
        raise ValueError(
            f"T must be symmetric (max |T - T^T| = {asym:.3g}); symmetrise a random walk "
            "D^-1 W as D^-1/2 W D^-1/2 first")
    T = ((T + T.T) * 0.5).tocsc()
    T.sort_indices()
    return T


class _Inertia:
    """``#{λ(T) > θ}`` by the inertia of ``T − θI`` (:class:`solvers.ldlt.ShiftedLDLT`: one
    symbolic analysis for all thresholds), and solves with ``T − σI``."""

    def __init__(self, T: sp.csc_matrix):
        self.T = T
        self.n = T.shape[0]
        self.calls = 0
        self._ldlt = ShiftedLDLT(T, orderings=("best" if self.n > 20000 else "default",))

    def count_above(self, theta: float) -> int:
        self.calls += 1
        try:
            D = self._ldlt.factorize(theta)[0]
        except SingularShift:  # a zero pivot stopped the factorisation
            D = None
        if D is None or not np.all(np.isfinite(D)) or np.any(D == 0):
            # θ is (numerically) an eigenvalue or the factorisation broke down: nudge it
            nudged = theta * (1 + 1e-12) + 1e-15
            try:
                D = self._ldlt.factorize(nudged)[0]
            except SingularShift as e:
                raise RuntimeError(f"no LDLᵀ of T − θI near θ = {theta!r}: {e}") from None
        # no zero pivot: the positive ones are the eigenvalues above θ
        return int(np.count_nonzero(D > 0))

    def solver(self, sigma: float):
        """``solve(b) = (T − σI)^{-1} b``, for ``σ`` outside the spectrum (``T − σI``
        definite: stable without pivoting)."""
        return self._ldlt.factorize(sigma)[1]


def spectral_counts(T, thresholds) -> list[int]:
    """``[#{λ(T) > θ} for θ in thresholds]`` by sparse LDLᵀ inertia (``T`` symmetric)."""
    I = _Inertia(_check_T(T))
    return [I.count_above(t) for t in thresholds]


def jackson_step_series(degree: int, x0s, jumps, base: float) -> np.ndarray:
    """Chebyshev coefficients (Jackson-damped) of ``base + Σ_i jumps_i 1[x > x0s_i]`` on [−1, 1]."""
    p = int(degree)
    k = np.arange(p + 1, dtype=np.float64)
    c = np.zeros(p + 1)
    c[0] = base
    for x0, h in zip(x0s, jumps):
        a = np.arccos(np.clip(x0, -1.0, 1.0))
        c[0] += h * a / np.pi
        c[1:] += h * 2.0 * np.sin(k[1:] * a) / (k[1:] * np.pi)
    # Jackson kernel
    q = np.pi / (p + 2)
    g = ((p + 2 - k) * np.cos(k * q) + np.sin(k * q) / np.tan(q)) / (p + 2)
    return c * g


def _eigs_beyond(T, inertia, r, side, lo, hi):
    """The ``r`` eigenpairs of ``T`` at the top (side=+1) or the bottom (side=-1) of its
    spectrum, by shift-invert Lanczos with a sparse LDLᵀ factor; (λ ascending, X)."""
    n = T.shape[0]
    if r == 0:
        return np.zeros(0), np.zeros((n, 0))
    if r >= n - 1 or n <= 600:
        lam, X = np.linalg.eigh(T.toarray())
        sel = np.arange(n - r, n) if side > 0 else np.arange(r)
        return lam[sel], X[:, sel]
    span = max(hi - lo, 1e-3)
    sigma = hi + 1e-3 * span if side > 0 else lo - 1e-3 * span
    # T − σI: negative definite (top) or positive definite (bottom); LDLᵀ without pivoting is fine
    solve = inertia.solver(sigma)
    OPinv = spla.LinearOperator((n, n), matvec=lambda b: solve(b), dtype=np.float64)
    ncv = min(n - 1, max(2 * r + 1, r + 32))
    lam, X = spla.eigsh(T, k=r, sigma=sigma, which="LM", OPinv=OPinv, ncv=ncv, tol=1e-12,
                        maxiter=50 * n, v0=np.random.default_rng(0).standard_normal(n))  # reproducible
    o = np.argsort(lam)
    lam, X = lam[o], X[:, o]
    # orthonormalise (Lanczos output is orthonormal to ~1e-12; make it so to round-off)
    X, R = np.linalg.qr(X)
    X *= np.sign(np.diag(R))[None, :]
    return lam, X


# --------------------------------------------------------------------------------------
# the tree
# --------------------------------------------------------------------------------------
class SparseWaveletTree(LevelTree):
    """Levels ``R^n = W_1 ⊕ … ⊕ W_m ⊕ V_m`` of the dense construction, kernels as ``g(T)``.

    Holds ``T`` (sparse), the level thresholds, the exact eigenpairs of the coarse top
    levels and (when few) of the finest bottom levels, and the Chebyshev interval and
    degree for the rest (module docstring). Same interface as
    :class:`solvers.diffusion_wavelets.WaveletTree` for ``level_dims, levels, n_levels,
    kernel_columns, apply_kernel, to_dict/from_dict``, plus ``kernel_block`` and
    ``apply_columns`` (``WaveletKernel`` uses ``kernel_columns`` and ``apply_columns`` for a
    sparse tree, keeping the last columns so one handle set costs one series); :meth:`basis` and
    :meth:`block` densify (the dense construction's localised basis of the same levels) and
    refuse above :data:`BASIS_MAX_N` vertices.
    """

    sparse = True
    localized = True

    def __init__(self, T, level_dims, precision, thresholds, lam_top, X_top, lam_bot, X_bot,
                 interval, degree, max_levels=None, info=None, edges=None, explicit=False):
        self.T = sp.csr_matrix(T)
        self._set_levels(level_dims, int(self.T.shape[0]))
        self.precision = float(precision)
        self.thresholds = np.asarray(thresholds, dtype=np.float64).ravel()   # θ_1..θ_m
        if self.thresholds.size != self.n_levels:
            raise ValueError("one threshold per level expected")
        self.lam_top = np.asarray(lam_top, dtype=np.float64).ravel()
        self.X_top = np.asarray(X_top, dtype=np.float64).reshape(self.n, -1)
        self.lam_bot = np.asarray(lam_bot, dtype=np.float64).ravel()
        self.X_bot = np.asarray(X_bot, dtype=np.float64).reshape(self.n, -1)
        self.interval = (float(interval[0]), float(interval[1]))
        #: thresholds at or below edges[0] / at or above edges[1] are resolved exactly by the
        #: deflated eigenpairs (or hold no eigenvalue): the series need not resolve them
        self.edges = self.interval if edges is None else (float(edges[0]), float(edges[1]))
        self.degree = int(degree)
        self.max_levels = max_levels
        #: the thresholds were given (``thresholds=``), not made by the ε rule
        self.explicit = bool(explicit)
        self.info = dict(info or {})
        # block index of every deflated eigenvector, by rank (consistent with the counts)
        vdims = self.scaling_dims()                       # dim V_0..V_m
        rt = self.lam_top.size                            # top r, ascending
        rank_from_top = np.arange(rt)[::-1]               # 0 = largest
        # V_j contains the vector of rank ρ iff ρ < dim V_j: block = number of j>=1 with ρ < dim V_j
        self._top_block = np.array([sum(1 for j in range(1, self.n_levels + 1) if rho < vdims[j])
                                    for rho in rank_from_top], dtype=np.int64)
        rb = self.lam_bot.size                            # bottom r, ascending
        rank_from_top_b = self.n - 1 - np.arange(rb)
        self._bot_block = np.array([sum(1 for j in range(1, self.n_levels + 1) if rho < vdims[j])
                                    for rho in rank_from_top_b], dtype=np.int64)
        self._dense = None

    # ---- structure (level_dims, levels, scaling_dims: LevelTree) -----------------------
    def memory_bytes(self) -> int:
        T = self.T
        return int(T.data.nbytes + T.indices.nbytes + T.indptr.nbytes + self.X_top.nbytes
                   + self.X_bot.nbytes)

    # ---- kernels ---------------------------------------------------------------------
    def _series(self, w):
        lo, hi = self.interval
        elo, ehi = self.edges
        tol = 1e-9
        base = w[0]
        x0s, jumps = [], []
        for j in range(1, self.n_levels + 1):
            th, h = self.thresholds[j - 1], w[j] - w[j - 1]
            if h == 0.0:
                continue
            if th <= max(lo, elo) + tol:
                base += h
            elif th < min(hi, ehi) - tol:
                x0s.append((2.0 * th - (hi + lo)) / (hi - lo))
                jumps.append(h)
        if not jumps:
            c = np.zeros(1)
            c[0] = base
            return c
        return jackson_step_series(self.degree, x0s, jumps, base)

    def _mid_apply(self, c, Y):
        """``p(T) Y`` for the Chebyshev series ``c`` on ``self.interval`` (three-term recurrence)."""
        lo, hi = self.interval
        a, b = 2.0 / (hi - lo), -(hi + lo) / (hi - lo)
        out = c[0] * Y
        if c.size == 1:
            return out
        T = self.T
        Y0 = Y
        Y1 = a * (T @ Y) + b * Y
        out = out + c[1] * Y1
        for k in range(2, c.size):
            Y2 = 2.0 * (a * (T @ Y1) + b * Y1) - Y0
            out += c[k] * Y2
            Y0, Y1 = Y1, Y2
        return out

    def _deflated_parts(self, w):
        return w[self._top_block], w[self._bot_block]

    def apply_kernel(self, weights_per_level, Y) -> np.ndarray:
        """``K Y`` for (n,) or n × l ``Y``: ``degree`` sparse products plus O(n·r·l)."""
        Y2, vec = self._columns_of(Y)
        w = self._block_weights(weights_per_level)
        wt, wb = self._deflated_parts(w)
        Ct = self.X_top.T @ Y2
        Cb = self.X_bot.T @ Y2
        R = Y2 - self.X_top @ Ct - self.X_bot @ Cb          # complement of the exact parts
        if self.n_levels and self.lam_top.size + self.lam_bot.size < self.n:
            Z = self._mid_apply(self._series(w), R)
            Z -= self.X_top @ (self.X_top.T @ Z) + self.X_bot @ (self.X_bot.T @ Z)
        else:
            Z = w[0] * R if not self.n_levels else np.zeros_like(R)
        out = Z + self.X_top @ (wt[:, None] * Ct) + self.X_bot @ (wb[:, None] * Cb)
        return out[:, 0] if vec else out

    def kernel_columns(self, weights_per_level, rows) -> np.ndarray:
        """Columns ``K[:, rows]`` (n × len(rows))."""
        rows = np.asarray(rows, dtype=np.int64).ravel()
        E = np.zeros((self.n, rows.size))
        E[rows, np.arange(rows.size)] = 1.0
        return self.apply_kernel(weights_per_level, E)

    def kernel_block(self, weights_per_level, rows) -> np.ndarray:
        """``K[rows, rows]`` (symmetrised)."""
        rows = np.asarray(rows, dtype=np.int64).ravel()
        B = self.kernel_columns(weights_per_level, rows)[rows]
        return 0.5 * (B + B.T)

    def apply_columns(self, weights_per_level, rows, a) -> np.ndarray:
        """``K[:, rows] a`` (a: len(rows) or len(rows) × k) without forming the columns."""
        rows = np.asarray(rows, dtype=np.int64).ravel()
        a = np.asarray(a, dtype=np.float64)
        vec = a.ndim == 1
        a2 = a[:, None] if vec else a
        Y = np.zeros((self.n, a2.shape[1]))
        np.add.at(Y, rows, a2)
        out = self.apply_kernel(weights_per_level, Y)
        return out[:, 0] if vec else out

    # ---- dense views (small n only) ------------------------------------------------------
    def _dense_tree(self):
        if self.n > BASIS_MAX_N:
            raise MemoryError(
                f"the basis of the sparse wavelet tree would be a dense {self.n}×{self.n} "
                f"matrix; refused above n = {BASIS_MAX_N} vertices (kernel_columns / "
                "apply_kernel never form it)")
        if self._dense is None:
            from .diffusion_wavelets import diffusion_wavelets

            tree = diffusion_wavelets(self.T, self.precision, max_levels=self.max_levels,
                                      thresholds=self.thresholds if self.explicit else None)
            if tree.level_dims() != self.level_dims():
                raise RuntimeError(
                    f"dense and sparse level dims differ ({tree.level_dims()} vs "
                    f"{self.level_dims()}): an eigenvalue within round-off of a threshold")
            self._dense = tree
        return self._dense

    def basis(self) -> np.ndarray:
        """The dense n×n localised orthonormal basis of the same levels (small n only)."""
        return self._dense_tree().basis()

    def block(self, k: int) -> np.ndarray:
        """Block ``k`` of :meth:`basis` (small n only)."""
        if not 0 <= k <= self.n_levels:
            raise IndexError(f"block {k} outside 0..{self.n_levels}")
        return self._dense_tree().block(k)

    # ---- persistence -------------------------------------------------------------------
    def to_dict(self) -> dict[str, np.ndarray]:
        """Arrays only, for ``np.savez(path, **tree.to_dict())``."""
        T = self.T
        return {"kind": np.array("sparse-spectral"), "T_data": T.data, "T_indices": T.indices,
                "T_indptr": T.indptr, "n": np.array(self.n), "level_dims": self._dims.copy(),
                "precision": np.array(self.precision), "thresholds": self.thresholds,
                "lam_top": self.lam_top, "X_top": self.X_top, "lam_bot": self.lam_bot,
                "X_bot": self.X_bot, "interval": np.array(self.interval), "edges": np.array(self.edges),
                "degree": np.array(self.degree),
                "max_levels": np.array(-1 if self.max_levels is None else self.max_levels),
                "explicit": np.array(self.explicit)}

    @classmethod
    def from_dict(cls, d: Mapping[str, np.ndarray]) -> "SparseWaveletTree":
        """Inverse of :meth:`to_dict` (accepts the ``NpzFile`` that ``np.load`` returns)."""
        if "kind" not in d or str(np.asarray(d["kind"])) != "sparse-spectral":
            raise ValueError("not a sparse wavelet tree")
        n = int(np.asarray(d["n"]))
        T = sp.csr_matrix((np.asarray(d["T_data"]), np.asarray(d["T_indices"]),
                           np.asarray(d["T_indptr"])), shape=(n, n))
        ml = int(np.asarray(d["max_levels"]))
        return cls(T, np.asarray(d["level_dims"]), float(np.asarray(d["precision"])),
                   np.asarray(d["thresholds"]), np.asarray(d["lam_top"]), np.asarray(d["X_top"]),
                   np.asarray(d["lam_bot"]), np.asarray(d["X_bot"]), tuple(np.asarray(d["interval"])),
                   int(np.asarray(d["degree"])), None if ml < 0 else ml,
                   edges=tuple(np.asarray(d["edges"])),
                   explicit=bool(np.asarray(d["explicit"])) if "explicit" in d else False)

    def __repr__(self) -> str:
        return (f"SparseWaveletTree(n={self.n}, n_levels={self.n_levels}, "
                f"level_dims={self.level_dims()}, exact top {self.lam_top.size} / bottom "
                f"{self.lam_bot.size}, degree {self.degree} on [{self.interval[0]:.3g}, "
                f"{self.interval[1]:.3g}])")


# --------------------------------------------------------------------------------------
# construction
# --------------------------------------------------------------------------------------
def diffusion_wavelets_sparse(T, precision: float = 1e-6, max_levels: int | None = None,
                              progress: Callable[[int, int], None] | None = None, *,
                              degree: int = 300, deflate_max: int = 200,
                              stats: dict | None = None, thresholds=None) -> SparseWaveletTree:
    """Sparse diffusion wavelet tree of the symmetric operator ``T`` (spectrum in [0, 1]).

    Parameters
    ----------
    T : (n, n) scipy sparse (or dense) symmetric matrix, eigenvalues in [0, 1].
    precision : ε in (0, 1), as in :func:`solvers.diffusion_wavelets.diffusion_wavelets`.
    max_levels : stop after this many levels (``None``: one function per component).
    progress : optional ``progress(level, dim V_level)`` after every level.
    degree : Chebyshev degree of the kernel on the bulk levels (cost of a kernel product:
        ``degree`` sparse products; accuracy: transition width ≈ π·(interval)/degree).
    deflate_max : at most this many exact eigenpairs at each end of the spectrum (the
        coarse levels ``V_{j1}`` with ``dim V_{j1} <= deflate_max``, and the finest
        levels when they hold at most that many functions). ``0``: polynomial only.
    stats : optional dict that receives timings and counts.
    thresholds : optional explicit increasing thresholds, as in
        :func:`solvers.diffusion_wavelets.diffusion_wavelets` (same levels).

    Returns
    -------
    SparseWaveletTree with ``level_dims() == [dim W_1, …, dim W_m, dim V_m]``.
    """
    eps, max_levels = check_construction_args(precision, max_levels, progress)
    if isinstance(degree, bool) or int(degree) != degree or degree < 2:
        raise ValueError(f"degree must be a whole number >= 2, got {degree!r}")
    if isinstance(deflate_max, bool) or int(deflate_max) != deflate_max or deflate_max < 0:
        raise ValueError(f"deflate_max must be a non-negative integer, got {deflate_max!r}")
    degree, deflate_max = int(degree), int(deflate_max)

    t0 = time.perf_counter()
    T = _check_T(T)
    n = T.shape[0]
    inertia = _Inertia(T)
    if inertia.count_above(1.0 + SPECTRUM_TOL) > 0 or inertia.count_above(-SPECTRUM_TOL) < n:
        raise ValueError("the spectrum of T must lie in [0, 1] (checked by the inertia of "
                         "T - I and T)")
    n_top = inertia.count_above(1.0 - eps)
    t_check = time.perf_counter() - t0

    # ---- levels: dim V_j = #{λ > θ_j}, by inertia
    explicit = thresholds is not None
    if explicit:
        thresholds, vdims = explicit_levels(inertia.count_above, n, thresholds, progress)
    else:
        thresholds, vdims = wavelet_levels(inertia.count_above, n, eps, n_top, max_levels, progress)
    m = len(thresholds)
    dims = [vdims[k] - vdims[k + 1] for k in range(m)] + [vdims[m]]
    t_levels = time.perf_counter() - t0 - t_check

    # ---- exact ends: top levels V_{j1} (small) and bottom levels up to θ_{j0} (few)
    j1 = next((jj for jj in range(1, m + 1) if vdims[jj] <= deflate_max), None)
    r_top = vdims[j1] if j1 is not None else 0
    hi = thresholds[j1 - 1] if j1 is not None else 1.0
    j0, r_bot = 0, 0
    for jj in range(1, m + 1):
        killed = n - vdims[jj]            # #{λ <= θ_jj}
        if killed <= deflate_max and killed + r_top < n:
            j0, r_bot = jj, killed
        else:
            break
    lo = thresholds[j0 - 1] if j0 >= 1 else 0.0
    if r_top + r_bot >= n or (m and hi <= lo):
        # everything is exact (tiny problems)
        lam, X = np.linalg.eigh(T.toarray())
        r_bot = n - r_top
        lam_bot, X_bot = lam[:r_bot], X[:, :r_bot]
        lam_top, X_top = lam[r_bot:], X[:, r_bot:]
        lo, hi = 0.0, 1.0
    else:
        lam_top, X_top = _eigs_beyond(T, inertia, r_top, +1, 0.0, 1.0)
        lam_bot, X_bot = _eigs_beyond(T, inertia, r_bot, -1, 0.0, 1.0)
        if r_top and r_bot:  # one orthonormal set
            X_bot = X_bot - X_top @ (X_top.T @ X_bot)
            X_bot, R = np.linalg.qr(X_bot)
            X_bot *= np.sign(np.diag(R))[None, :]
    # Chebyshev interval: the whole spectrum [lb, 1], lb the largest threshold with no
    # eigenvalue below it (a rigorous bound by inertia). The deflated ends must stay inside
    # it: on a sub-interval the recurrence amplifies their round-off like T_k(x), |x| > 1.
    lb = 0.0
    for jj in range(1, m + 1):
        if vdims[jj] == n:
            lb = thresholds[jj - 1]
    # (an explicit threshold may lie below 0, under the whole spectrum [0, 1])
    interval = (max(lb, 0.0), 1.0 + SPECTRUM_TOL)
    edges = (lo, hi)
    t_eigs = time.perf_counter() - t0 - t_check - t_levels
    if stats is not None:
        stats.update(seconds=time.perf_counter() - t0, seconds_check=t_check,
                     seconds_levels=t_levels, seconds_eigs=t_eigs, factorizations=inertia.calls,
                     r_top=int(r_top), r_bot=int(r_bot), interval=interval, edges=edges,
                     degree=degree,
                     n_top=n_top)
    return SparseWaveletTree(T, dims, eps, thresholds, lam_top, X_top, lam_bot, X_bot, interval,
                             degree, max_levels, edges=edges, explicit=explicit,
                             info={"seconds": time.perf_counter() - t0})
