"""Smallest eigenpairs of the generalised problem ``A phi = lam M phi``.

``A`` is sparse symmetric positive *semi*-definite (typically the cotangent
stiffness matrix ``-L``), ``M`` sparse, diagonal and positive (lumped mass).
Nothing here knows about meshes.

Public API
----------
``smallest_eigenpairs(A, M, r, *, tol=1e-10, progress=None, method="auto")``
    -> ``(lam, Phi)`` with ``lam`` ascending (shape ``(r,)``) and ``Phi`` (n x r)
    ``M``-orthonormal.

Methods
-------
``"dense"``
    LAPACK ``eigh`` on the dense matrix (small ``n`` or ``r`` close to ``n``).
``"bands"``
    Spectrum slicing (Vallet & Levy 2008, "Spectral geometry processing with
    manifold harmonics"): the spectrum is cut into consecutive bands
    ``[c_0, c_1), [c_1, c_2), ...``; each band is computed by a block Lanczos
    iteration (full reorthogonalisation, BLAS-3) on the shift-invert operator
    ``(A~ - sigma I)^{-1}`` with a sparse LDL^T factorisation of
    ``A~ - sigma I`` (``A~ = M^{-1/2} A M^{-1/2}``; indefinite for
    ``sigma > 0``, CHOLMOD's simplicial LDL^T or, without scikit-sparse, a
    pivot-free SuperLU with a symmetric ordering).  The number of eigenvalues
    below every cut point ``c_j`` is read off exactly from the inertia
    (Sylvester's law) of the LDL^T factor of ``A~ - c_j I``, so every band is
    *verified* to contain exactly the right number of eigenvalues: none is
    missed and none is doubled.  Cut points are put in gaps of the spectrum, so
    a (numerically) repeated eigenvalue is never split between two bands.
``"auto"``
    ``"dense"`` for ``n <= 2000`` or ``r > n/3``, ``"bands"`` otherwise.
"""

from __future__ import annotations

import math
import warnings
from typing import Callable, Optional

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

__all__ = ["smallest_eigenpairs"]

DENSE_MAX_N = 2000
_DEBUG = False
# |lam| below ZERO_TOL * ||M^{-1/2} A M^{-1/2}|| is returned as exactly 0.0.
ZERO_TOL = 1e-12


# --------------------------------------------------------------------------
# input handling
# --------------------------------------------------------------------------


def _as_csc(X, name):
    if sp.issparse(X):
        X = sp.csc_matrix(X, dtype=np.float64)
    else:
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 2:
            raise ValueError(f"{name} must be a 2-D matrix, got shape {X.shape}")
        X = sp.csc_matrix(X)
    if X.shape[0] != X.shape[1]:
        raise ValueError(f"{name} must be square, got shape {X.shape}")
    X.sum_duplicates()
    X.eliminate_zeros()
    return X


def _check_inputs(A, M, r):
    A = _as_csc(A, "A")
    M = _as_csc(M, "M")
    n = A.shape[0]
    if M.shape != A.shape:
        raise ValueError(f"A and M must have the same shape, got {A.shape} and {M.shape}")
    if isinstance(r, (bool, np.bool_)) or int(r) != r:
        raise ValueError(f"r must be an integer, got {r!r}")
    r = int(r)
    if r < 1:
        raise ValueError(f"r must be >= 1, got r={r}")
    if r > n:
        raise ValueError(f"r={r} eigenpairs requested but the matrices are only {n}x{n} (need r <= n)")
    if not (np.all(np.isfinite(A.data)) and np.all(np.isfinite(M.data))):
        raise ValueError("A and M must have finite entries")
    amax = abs(A).max() if A.nnz else 0.0
    asym = abs(A - A.T).max() if A.nnz else 0.0
    if asym > 1e-10 * max(amax, np.finfo(float).tiny):
        raise ValueError(f"A must be symmetric (max |A - A^T| = {asym:.3e}, max |A| = {amax:.3e})")
    mmax = abs(M).max() if M.nnz else 0.0
    msym = abs(M - M.T).max() if M.nnz else 0.0
    if msym > 1e-12 * max(mmax, np.finfo(float).tiny):
        raise ValueError(f"M must be symmetric (max |M - M^T| = {msym:.3e})")
    return A, M, n, r


def _diag_of(M):
    """Diagonal of M if M is diagonal, else None."""
    d = M.diagonal()
    off = M - sp.diags(d, format="csc")
    off.eliminate_zeros()
    return d if off.nnz == 0 else None


def _scaled(A, d):
    """A~ = D^{-1/2} A D^{-1/2} (symmetrised, csc) and s = d^{-1/2}."""
    s = 1.0 / np.sqrt(d)
    S = sp.diags(s, format="csc")
    At = (S @ A @ S).tocsc()
    At = ((At + At.T) * 0.5).tocsc()
    At.sum_duplicates()
    At.sort_indices()
    return At, s


def _norm_est(At):
    """Gershgorin bound >= ||A~||_2 (A~ symmetric)."""
    if At.nnz == 0:
        return 0.0
    return float(np.asarray(abs(At).sum(axis=0)).max())


def _snap_and_check(lam, normA, what):
    zt = ZERO_TOL * max(normA, np.finfo(float).tiny)
    if lam.size and lam[0] < -max(1e3 * zt, 1e-9 * normA):
        raise ValueError(
            f"A is not positive semidefinite: {what} found the eigenvalue {lam[0]:.6e} "
            f"(||M^-1/2 A M^-1/2|| ~ {normA:.3e})")
    lam = lam.copy()
    lam[np.abs(lam) <= zt] = 0.0
    # tiny negatives above the PSD threshold are roundoff: clamp them to 0
    lam[lam < 0.0] = 0.0
    return lam


def _residuals_scaled(At, lam, Psi, normA):
    """||A~ psi - lam psi|| / (||A~|| ||psi||) for every column."""
    R = At @ Psi - Psi * lam[None, :]
    den = max(normA, np.finfo(float).tiny) * np.maximum(np.linalg.norm(Psi, axis=0), np.finfo(float).tiny)
    return np.linalg.norm(R, axis=0) / den


# --------------------------------------------------------------------------
# dense path
# --------------------------------------------------------------------------


def _dense(A, M, d, r, tol):
    n = A.shape[0]
    if d is not None:
        At, s = _scaled(A, d)
        normA = _norm_est(At)
        Ad = At.toarray()
        Ad = 0.5 * (Ad + Ad.T)
        if r < n:
            lam, Psi = sla.eigh(Ad, subset_by_index=[0, r - 1], driver="evr")
        else:  # "evd" computes every pair and takes no subset
            lam, Psi = sla.eigh(Ad, driver="evd")
        lam = np.asarray(lam, dtype=np.float64)
        res = _residuals_scaled(At, lam, Psi, normA)
        Phi = Psi * s[:, None]
    else:
        Ad = A.toarray()
        Ad = 0.5 * (Ad + Ad.T)
        Md = M.toarray()
        Md = 0.5 * (Md + Md.T)
        try:
            lam, Phi = sla.eigh(Ad, Md, subset_by_index=[0, r - 1])
        except np.linalg.LinAlgError as e:
            raise ValueError(f"M must be symmetric positive definite ({e})") from None
        mdiag = np.diag(Md)
        normA = float(np.abs(Ad).sum(axis=0).max() / max(mdiag.min(), np.finfo(float).tiny))
        R = Ad @ Phi - (Md @ Phi) * lam[None, :]
        res = np.linalg.norm(R, axis=0) / (
            max(float(np.abs(Ad).sum(axis=0).max()), np.finfo(float).tiny) * np.linalg.norm(Phi, axis=0))
    if not np.all(np.isfinite(lam)) or np.max(res, initial=0.0) > max(tol, 1e-11):
        raise RuntimeError(f"dense eigh failed: max relative residual {np.max(res):.3e} > tol={tol:.1e}")
    lam = _snap_and_check(lam, normA, "dense eigh")
    return lam, Phi


# --------------------------------------------------------------------------
# sparse LDL^T of A~ - sigma I with inertia (private helper)
# --------------------------------------------------------------------------


class _ShiftedLDL:
    """Factorisations of K(sigma) = A~ - sigma I giving solves and the inertia.

    ``factor(sigma)`` returns ``(solve, n_neg)``: ``solve(B)`` applies
    ``K(sigma)^{-1}`` to an (n,) or (n,k) array, ``n_neg`` is the number of
    negative pivots of the symmetric LDL^T factorisation, i.e. (Sylvester) the
    number of eigenvalues of A~ below sigma.  Uses CHOLMOD (simplicial LDL^T,
    METIS ordering if available, symbolic analysis reused across shifts) and
    falls back to a pivot-free SuperLU LU (= LDL^T) with a COLAMD-derived
    symmetric ordering.
    """

    def __init__(self, At):
        n = At.shape[0]
        self.n = n
        K = (At + sp.eye(n, format="csc")).tocsc()  # pattern with a full diagonal
        K.sum_duplicates()
        K.sort_indices()
        cols = np.repeat(np.arange(n), np.diff(K.indptr))
        self._dpos = np.flatnonzero(K.indices == cols)
        assert self._dpos.size == n
        # values of A~ on the pattern of K
        base = K.copy()
        base.data[self._dpos] -= 1.0
        self._base = base
        self._diag0 = base.data[self._dpos].copy()
        self.backend = None
        self._an = None
        try:
            from sksparse.cholmod import analyze  # lazy: optional dependency

            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                for om in ("metis", "default"):
                    try:
                        self._an = analyze(K, mode="simplicial", ordering_method=om)
                        break
                    except Exception:  # ordering not compiled in
                        self._an = None
            if self._an is not None:
                self.backend = "cholmod"
        except ImportError:
            pass
        if self.backend is None:
            from scipy.sparse.linalg import splu

            lu = splu(K, permc_spec="COLAMD")
            self._perm = np.argsort(lu.perm_c)
            self.backend = "superlu"

    def matrix(self, sigma):
        B = self._base.copy()
        B.data[self._dpos] = self._diag0 - sigma
        return B

    def factor(self, sigma):
        B = self.matrix(sigma)
        if self.backend == "cholmod":
            from sksparse.cholmod import CholmodError

            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    f = self._an.cholesky(B)
                    D = f.D()
            except CholmodError as e:
                raise _SingularShift(str(e)) from None
            if not np.all(np.isfinite(D)) or np.any(D == 0.0):
                raise _SingularShift("zero pivot")
            n_neg = int(np.count_nonzero(D < 0.0))

            def solve(X, f=f):
                return f.solve_A(X)

            return solve, n_neg
        from scipy.sparse.linalg import splu

        p = self._perm
        Bp = B[p][:, p].tocsc()
        try:
            lu = splu(Bp, permc_spec="NATURAL", diag_pivot_thresh=0.0,
                      options=dict(SymmetricMode=True))
        except RuntimeError as e:  # exactly singular
            raise _SingularShift(str(e)) from None
        if not (np.array_equal(lu.perm_r, np.arange(self.n)) and np.array_equal(lu.perm_c, np.arange(self.n))):
            raise _SingularShift("SuperLU pivoted: inertia unavailable")
        D = lu.U.diagonal()
        if not np.all(np.isfinite(D)) or np.any(D == 0.0):
            raise _SingularShift("zero pivot")
        n_neg = int(np.count_nonzero(D < 0.0))

        def solve(X, lu=lu, p=p):
            Y = np.empty_like(X)
            Y[p] = lu.solve(np.ascontiguousarray(X[p]))
            return Y

        return solve, n_neg


class _SingularShift(Exception):
    pass


# --------------------------------------------------------------------------
# block Lanczos on a shift-invert operator
# --------------------------------------------------------------------------


class _BlockLanczos:
    """Block Lanczos with full reorthogonalisation for a symmetric operator T.

    After ``step()`` calls, ``T Q_k = Q_k H_k + Q_next R E^T``; ``ritz()``
    returns the Ritz values of H_k, Ritz coefficient vectors and the residual
    norms ``||T y - theta y||`` of the Ritz vectors (exact in exact arithmetic).
    """

    def __init__(self, apply_T, n, b, m_max, rng):
        self.apply_T = apply_T
        self.n = n
        self.b = b
        self.m_max = m_max
        self.Q = np.empty((n, m_max + b), order="F")
        self.H = np.zeros((m_max + b, m_max))
        V = rng.standard_normal((n, b))
        Q0, _ = np.linalg.qr(V)
        self.Q[:, :b] = Q0
        self.m = b  # number of basis vectors stored
        self.k = 0  # number of basis vectors whose image T q is known
        self.n_second = 0
        self.rng = rng

    @property
    def full(self):
        return self.k + self.b > self.m_max or self.m + self.b > self.n

    def step(self):
        b, m = self.b, self.m
        Q = self.Q
        j0 = m - b
        Qj = Q[:, j0:m]
        W = self.apply_T(Qj)
        W = np.asarray(W, dtype=np.float64, order="F")
        wnorm = float(np.max(np.linalg.norm(W, axis=0)))
        # local three-term block recurrence ...
        Aj = Qj.T @ W
        W -= Qj @ Aj
        if j0 > 0:
            W -= Q[:, j0 - b:j0] @ self.H[j0:m, j0 - b:j0].T
        # ... followed by one pass of full reorthogonalisation (the coefficients
        # are at the level of the loss of orthogonality, so one pass is enough)
        Qm = Q[:, :m]
        C = Qm.T @ W
        W -= Qm @ C
        Aj += C[j0:m]
        Qn, R = np.linalg.qr(W)
        thr = 1e-10 * max(wnorm, np.finfo(float).tiny)
        if np.min(np.abs(np.diag(R))) < thr:
            # (near) rank deficient block: keep its range, fill up with random
            # directions orthogonal to everything so far
            U, s, _ = np.linalg.svd(W, full_matrices=False)
            keep = s > thr
            Y = np.empty((self.n, b), order="F")
            Y[:, : keep.sum()] = U[:, keep]
            Y[:, keep.sum():] = self.rng.standard_normal((self.n, b - keep.sum()))
            for _ in range(2):
                Y -= Qm @ (Qm.T @ Y)
                Y, _ = np.linalg.qr(Y)
            Qn = Y
            R = Qn.T @ W
        elif np.min(np.abs(np.diag(R))) < 1e-3 * wnorm:
            # strong cancellation: one more full pass (twice is enough)
            self.n_second += 1
            Qn = Qn - Qm @ (Qm.T @ Qn)
            Qn, R2 = np.linalg.qr(Qn)
            R = R2 @ R
        self.H[j0:m, j0:m] = 0.5 * (Aj + Aj.T)
        if j0 > 0:
            self.H[j0 - b:j0, j0:m] = self.H[j0:m, j0 - b:j0].T
        self.H[m:m + b, j0:m] = R
        self.k = m
        Q[:, m:m + b] = Qn
        self.m = m + b

    def ritz(self):
        k, b = self.k, self.b
        theta, S = np.linalg.eigh(self.H[:k, :k], UPLO="L")
        Rn = self.H[k:k + b, k - b:k]
        res = np.linalg.norm(Rn @ S[k - b:k, :], axis=0)
        return theta, S, res

    def vectors(self, S_sel):
        return self.Q[:, :self.k] @ S_sel


# --------------------------------------------------------------------------
# spectrum slicing driver
# --------------------------------------------------------------------------


def _gap_points(lam_sorted, lo, hi, gap_tol):
    """Midpoints g of gaps > gap_tol between consecutive values, lo < g < hi.

    Returns (g, gap) arrays.
    """
    if lam_sorted.size < 2:
        return np.empty(0), np.empty(0)
    gaps = np.diff(lam_sorted)
    g = 0.5 * (lam_sorted[1:] + lam_sorted[:-1])
    ok = (gaps > gap_tol) & (g > lo) & (g < hi)
    return g[ok], gaps[ok]


def _bands(At, r, tol, progress, band_size=None, block=None, seed=0, info=None):
    n = At.shape[0]
    normA = _norm_est(At)
    if normA == 0.0:
        # A == 0: every vector is an eigenvector with eigenvalue 0
        Q, _ = np.linalg.qr(np.random.default_rng(seed).standard_normal((n, r)))
        return np.zeros(r), Q, normA
    fac = _ShiftedLDL(At)
    rng = np.random.default_rng(seed)
    kb_nom = int(band_size) if band_size else int(min(max(40, r // 4 + 10), 120))
    b = int(block) if block else int(min(16, max(6, kb_nom // 6)))
    # T-space convergence threshold (see _band: ||(A~-lam) y|| <~ ||A~-sigma|| res/|theta|)
    tol_T = 0.1 * tol
    res_tol_abs = tol * normA  # final acceptance, absolute in lambda units
    eps_lam = 1e-14 * normA

    lam_acc: list[np.ndarray] = []
    vec_acc: list[np.ndarray] = []
    count = 0  # exact number of eigenvalues below c_lo (inertia)
    c_lo = None
    density = None
    stats = dict(bands=0, factorizations=0, solves=0, retries=0, backend=fac.backend)

    def factor(sigma):
        # perturb a shift that hits an eigenvalue / zero pivot
        for attempt in range(6):
            try:
                stats["factorizations"] += 1
                return sigma, fac.factor(sigma)
            except _SingularShift:
                sigma = sigma + (attempt + 1) * 1e-7 * max(abs(sigma), 1e-6 * normA)
        raise RuntimeError(f"spectrum slicing: could not factorise A~ - sigma I near sigma={sigma:.6e}")

    # ---- first shift: below the spectrum (A is PSD) ----
    sigma0 = -1e-6 * normA
    while count < r:
        need = r - count
        final_guess = False
        if c_lo is None:
            kb = min(kb_nom, need + max(4, need // 10)) if need + max(4, need // 10) < kb_nom * 1.5 else kb_nom
            sigma = sigma0
            d = None
        else:
            kb = kb_nom
            if need + max(6, need // 8) <= 1.5 * kb_nom:
                kb = need + max(6, need // 8)
                final_guess = True
            d = 0.5 * kb / density
            sigma = c_lo + d
        shrink = 0
        while True:
            res = _band(fac, factor, At, sigma, d, c_lo, count, need, kb, b, tol_T,
                        res_tol_abs, eps_lam, normA, rng, stats)
            if res is not None:
                break
            # band too large for the Krylov budget: halve it and retry
            shrink += 1
            stats["retries"] += 1
            if shrink > 4:
                raise RuntimeError(
                    f"spectrum slicing: block Lanczos did not converge for the band starting at "
                    f"{c_lo if c_lo is not None else sigma0:.6e} (found {count} of {r} eigenpairs)")
            if c_lo is None:
                kb = max(8, kb // 2)
            else:
                d = 0.5 * d
                sigma = c_lo + d
                kb = max(8, kb // 2)
        lam_b, Y_b, c_next, n_below = res
        if n_below - count != lam_b.size:  # _band guarantees this
            raise RuntimeError("spectrum slicing: eigenvalue count mismatch")
        # eigenvalue density (Weyl: the counting function of a surface grows
        # linearly, so the cumulative density is a stable estimate)
        if c_next > 0 and n_below > 0:
            density = n_below / c_next
        elif density is None:
            density = 1.0 / max(abs(c_next), eps_lam)
        lam_acc.append(lam_b)
        vec_acc.append(Y_b)
        count = n_below
        c_lo = c_next
        stats["bands"] += 1
        if progress is not None:
            progress(min(count, r), r)
    lam = np.concatenate(lam_acc)
    Psi = np.concatenate(vec_acc, axis=1) if len(vec_acc) > 1 else vec_acc[0]
    order = np.argsort(lam, kind="stable")[:r]
    lam = lam[order]
    Psi = np.asfortranarray(Psi[:, order])
    # ---- global M-orthonormalisation: Rayleigh-Ritz on the computed subspace ----
    G = Psi.T @ Psi
    if np.max(np.abs(G - np.eye(r))) > 1e-13:
        Hm = Psi.T @ (At @ Psi)
        Hm = 0.5 * (Hm + Hm.T)
        G = 0.5 * (G + G.T)
        try:
            lam2, Z = sla.eigh(Hm, G)
        except np.linalg.LinAlgError:
            raise RuntimeError("spectrum slicing: computed eigenvectors are linearly dependent") from None
        Psi = Psi @ Z
        # the subspace is invariant to ~tol, so Ritz values keep the order
        lam = lam2
        # one more (cheap) pass against roundoff of the Rayleigh-Ritz step
        Gc = Psi.T @ Psi
        if np.max(np.abs(Gc - np.eye(r))) > 1e-13:
            Lc = np.linalg.cholesky(0.5 * (Gc + Gc.T))
            Psi = sla.solve_triangular(Lc, Psi.T, lower=True).T
    if info is not None:
        info.update(stats)
    return lam, Psi, normA


def _band(fac, factor, At, sigma, d, c_lo, count, need, kb, b, tol_T, res_tol_abs,
          eps_lam, normA, rng, stats):
    """Compute all eigenvalues in [c_lo, c_next) for one shift sigma.

    Band 0 (``c_lo is None``): sigma < 0 lies below the spectrum and the window
    is the ``kb`` smallest eigenvalues.  Later bands: sigma = c_lo + d and the
    window is [c_lo, sigma + d].  Once every Ritz value in the window has
    converged, a cut point ``c_next`` is put in a gap of the converged values,
    ``A~ - c_next I`` is factorised and the iteration goes on until exactly
    ``N(c_next) - count`` converged Ritz values lie in [c_lo, c_next)
    (N = number of negative pivots = number of eigenvalues below).

    Returns (lam, Y, c_next, N(c_next)) or None if the Krylov budget ran out.
    """
    n = At.shape[0]
    sigma, (solve, n_sigma) = factor(sigma)
    if c_lo is None:
        if n_sigma != 0:
            raise ValueError(
                f"A is not positive semidefinite: A~ - sigma I has {n_sigma} negative pivots "
                f"at sigma={sigma:.3e} < 0")
        lo = -np.inf
    else:
        lo = c_lo
    n_lower = n_sigma - count  # eigenvalues in [c_lo, sigma)

    def apply_T(X):
        stats["solves"] += X.shape[1]
        return solve(X)

    m_budget = int(max(8 * kb + 4 * b, 12 * b))
    m_budget = int(max(min(m_budget, 5e7 // max(n, 1)), 3 * b))  # <= ~400 MB of basis
    m_budget = max(min(m_budget, n - b), b)
    lz = _BlockLanczos(apply_T, n, b, m_budget, rng)
    gap_tol = max(100.0 * res_tol_abs, 1e-10 * normA)
    min_k = max(b, min(kb, m_budget // 2))
    c_next = n_next = None
    kb_w = kb
    d_w = d
    while True:
        if lz.full:
            return None
        lz.step()
        if lz.k < min_k:
            continue
        theta, S, resT = lz.ritz()
        if _DEBUG:
            _o = np.argsort(-np.abs(theta))[:kb + 5]
            print(f"  k={lz.k} sigma={sigma:.4g} nconv={np.count_nonzero(resT <= tol_T * np.abs(theta))} "
                  f"worst_in_kb={np.max(resT[_o[:kb]] / np.abs(theta[_o[:kb]])):.2e}")
        ok = np.abs(theta) > 0
        with np.errstate(divide="ignore"):
            lam = np.where(ok, sigma + 1.0 / np.where(ok, theta, 1.0), np.inf)
        conv = ok & (resT <= tol_T * np.abs(theta))
        order = np.argsort(lam)
        lam_s, conv_s = lam[order], conv[order]
        # ---- converged values, contiguous from the lower end of the band ----
        fin = np.isfinite(lam_s)
        if c_lo is None:
            # band 0: sigma < 0 is below the spectrum; converged prefix from the bottom
            nbad = np.flatnonzero(~conv_s & fin)
            p = nbad[0] if nbad.size else int(np.count_nonzero(fin))
            Cw = lam_s[:p]
            nxt = lam_s[p] if p < lam_s.size and fin[p] else np.inf
            if Cw.size < min(kb, need + 1):
                continue
            base = Cw[0]
        else:
            low = (lam_s >= lo) & (lam_s < sigma)
            if not np.all(conv_s[low]) or np.count_nonzero(low) < n_lower:
                continue
            up = np.flatnonzero((lam_s >= sigma) & fin)
            nbad = np.flatnonzero(~conv_s[up])
            p = nbad[0] if nbad.size else up.size
            Cw = np.concatenate([lam_s[low], lam_s[up[:p]]])
            nxt = lam_s[up[p]] if p < up.size else np.inf
            base = sigma
        pad = 0
        if Cw.size == 0:
            Cw = np.array([lo])  # empty band so far: measure the gap from lo
            pad = 1
        if c_next is not None and np.min(np.abs(lam_s[fin] - c_next)) < 0.5 * gap_tol:
            c_next = n_next = None  # a Ritz value moved onto the cut: choose a new one
        if c_next is None:
            # ---- choose the cut point in a gap of the converged values ----
            # gaps between consecutive converged values; the gap between the
            # last one and the next (unconverged) Ritz value is a last resort
            ext = np.append(Cw, nxt)
            gaps = np.diff(ext)
            with np.errstate(invalid="ignore"):
                gpt = 0.5 * (ext[1:] + ext[:-1])
            dd = d if d is not None else max(Cw[-1] - base, gap_tol)
            if gpt.size:
                # the last gap borders an unconverged Ritz value: cut no further
                # than the band is expected to reach (the inertia check decides)
                if not np.isfinite(nxt):
                    gaps[-1] = np.inf
                    gpt[-1] = ext[-2] + max(gap_tol, 0.5 * dd)
                gpt[-1] = min(gpt[-1], max(base + 1.2 * dd, ext[-2] + gap_tol))
            valid = gaps > gap_tol
            inner = valid.copy()
            if inner.size:
                inner[-1] = False
            c_try = None
            if Cw.size - pad >= need:
                # final band: first gap above the need-th eigenvalue of the band
                cand = np.flatnonzero(valid & (np.arange(gaps.size) >= need - 1 + pad))
                if cand.size:
                    c_try = float(gpt[cand[0]])
            else:
                # highest gap of decent size in the upper part of the band
                spacing = (Cw[-1] - Cw[0]) / max(Cw.size - 1, 1)
                upper = inner & (gpt >= base + 0.3 * dd)
                good = upper & (gaps >= 0.3 * spacing)
                if np.any(good):
                    c_try = float(gpt[np.flatnonzero(good)[-1]])
                elif np.any(upper) and Cw[-1] >= base + 0.5 * dd:
                    cand = np.flatnonzero(upper)
                    c_try = float(gpt[cand[np.argmax(gaps[cand] * (1.0 + 1e-3 * np.arange(cand.size)))]])
                elif (valid.size and valid[-1] and (c_lo is not None or Cw.size >= kb)
                      and gpt[-1] >= base + 0.3 * dd):
                    c_try = float(gpt[-1])
            if c_try is None:
                continue  # no usable gap yet: more Ritz values have to converge
            c_next, (_, n_next) = factor(c_try)
            if np.min(np.abs(lam_s[fin] - c_next)) < 0.5 * gap_tol:
                c_next = n_next = None
                continue
        # ---- verify the count in [c_lo, c_next) with the inertia ----
        sel = conv & (lam < c_next)
        if c_lo is not None:
            sel &= lam >= lo
        n_found = int(np.count_nonzero(sel))
        n_true = n_next - count
        if n_found < n_true:
            continue  # an eigenvalue below the cut has not converged yet
        if n_found > n_true:
            raise RuntimeError(
                f"spectrum slicing: {n_found} converged Ritz values in [{lo:.6e}, {c_next:.6e}) "
                f"but the inertia says there are {n_true} eigenvalues")
        idx = np.flatnonzero(sel)
        idx = idx[np.argsort(lam[idx])]
        Y = lz.vectors(S[:, idx])
        lam_sel = lam[idx]
        # explicit residual check in lambda units
        rn = np.linalg.norm(At @ Y - Y * lam_sel[None, :], axis=0)
        if np.any(rn > res_tol_abs):
            tol_T *= 0.1
            if tol_T < 1e-18:
                raise RuntimeError(
                    f"spectrum slicing: relative residual {rn.max() / normA:.3e} above tol at shift "
                    f"{sigma:.6e}")
            continue
        stats.setdefault("krylov_dims", []).append(lz.k)
        if _DEBUG:
            print(f"band: sigma={sigma:.5g} d={d} lo={lo:.5g} c_next={c_next:.5g} kb={kb} found={lam_sel.size} "
                  f"K={lz.k} second_passes={lz.n_second}/{lz.k // b}")
        return lam_sel, Y, c_next, n_next


# --------------------------------------------------------------------------
# public entry point
# --------------------------------------------------------------------------


def smallest_eigenpairs(A, M, r, *, tol: float = 1e-10,
                        progress: Optional[Callable[[int, int], None]] = None,
                        method: str = "auto", band_size: Optional[int] = None,
                        block_size: Optional[int] = None, info: Optional[dict] = None):
    """The ``r`` smallest eigenpairs of ``A phi = lam M phi``.

    Parameters
    ----------
    A : (n, n) sparse symmetric positive semidefinite (e.g. ``-igl.cotmatrix``).
    M : (n, n) sparse symmetric positive definite, diagonal for the iterative
        method (lumped mass).
    r : number of eigenpairs, ``1 <= r <= n``.
    tol : every returned pair satisfies
        ``||A phi - lam M phi||_{M^-1} <= tol * ||M^-1/2 A M^-1/2|| * ||phi||_M``
        (checked; the ``||.||`` of the scaled matrix is its Gershgorin bound).
    progress : optional ``callable(done, total)``, called after every band.
    method : ``"auto"``, ``"dense"`` or ``"bands"`` (spectrum slicing with
        shift-invert block Lanczos and inertia-verified counts).
    band_size, block_size : tuning knobs of ``"bands"`` (eigenvalues per band,
        Lanczos block size); default from ``r``.
    info : optional dict, filled with statistics of the ``"bands"`` method.

    Returns
    -------
    lam : (r,) float64, ascending; (numerically) zero eigenvalues, one per
        connected component of a Laplacian, are returned as exactly ``0.0``
        (``|lam| <= 1e-12 ||M^-1/2 A M^-1/2||``).
    Phi : (r, n) float64 ``M``-orthonormal eigenvectors, ``Phi.T @ M @ Phi = I``.
        Within a repeated eigenvalue any orthonormal basis may be returned.

    Raises
    ------
    ValueError : bad shapes, ``r < 1`` or ``r > n``, non-symmetric input,
        ``A`` not positive semidefinite, non-diagonal ``M`` with ``"bands"``.
    RuntimeError : the iteration did not converge / a result failed its
        residual, orthonormality or eigenvalue-count check.
    """
    A, M, n, r = _check_inputs(A, M, r)
    if not (tol > 0):
        raise ValueError(f"tol must be > 0, got {tol}")
    d = _diag_of(M)
    if d is not None and not np.all(d > 0):
        raise ValueError("M must be positive definite (its diagonal has entries <= 0)")
    if method == "auto":
        method = "dense" if (n <= DENSE_MAX_N or 3 * r > n or d is None and n <= 4 * DENSE_MAX_N) else "bands"
    if method == "dense":
        lam, Phi = _dense(A, M, d, r, tol)
    elif method == "bands":
        if d is None:
            raise ValueError("method='bands' needs a diagonal (lumped) mass matrix M")
        At, s = _scaled(A, d)
        lam, Psi, normA = _bands(At, r, tol, progress, band_size=band_size, block=block_size, info=info)
        res = _residuals_scaled(At, lam, Psi, normA)
        if not np.all(np.isfinite(lam)) or np.max(res) > tol:
            raise RuntimeError(
                f"spectrum slicing: max relative residual {np.max(res):.3e} above tol={tol:.1e}")
        lam = _snap_and_check(lam, normA, "spectrum slicing")
        Phi = Psi * s[:, None]
    else:
        raise ValueError(f"unknown method {method!r}; use 'auto', 'dense' or 'bands'")
    lam = np.ascontiguousarray(lam, dtype=np.float64)
    Phi = np.ascontiguousarray(Phi, dtype=np.float64)
    # final M-orthonormality check (and a cheap correction if needed)
    MPhi = (M @ Phi) if d is None else Phi * d[:, None]
    G = Phi.T @ MPhi
    err = np.max(np.abs(G - np.eye(r)))
    if err > 1e-12:
        Lc = np.linalg.cholesky(0.5 * (G + G.T))
        Phi = np.ascontiguousarray(sla.solve_triangular(Lc, Phi.T, lower=True).T)
        MPhi = (M @ Phi) if d is None else Phi * d[:, None]
        err = np.max(np.abs(Phi.T @ MPhi - np.eye(r)))
    if err > 1e-10:
        raise RuntimeError(f"eigenvectors are not M-orthonormal: max |Phi^T M Phi - I| = {err:.3e}")
    if np.any(np.diff(lam) < 0):
        raise RuntimeError("eigenvalues are not in ascending order")
    if progress is not None and method == "dense":
        progress(r, r)
    return lam, Phi
