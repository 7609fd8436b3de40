"""Smallest eigenpairs of the generalised problem ``A phi = lam M phi``.

``A`` is sparse symmetric positive *semi*-definite (typically the cotangent
stiffness matrix ``-L``), ``M`` sparse, diagonal and positive (lumped mass).
Nothing here knows about meshes.

Public API
----------
``smallest_eigenpairs(A, M, r, *, tol=1e-10, progress=None, method="auto")``
    -> ``(lam, Phi)``, ``lam`` ascending (shape ``(r,)``), ``Phi`` (n x r),
    ``Phi.T @ M @ Phi = I``.

Methods
-------
``"dense"``
    LAPACK ``eigh`` of the dense matrix (small ``n``, or ``r`` close to ``n``).
``"bands"``
    Spectrum slicing (Vallet & Levy 2008, "Spectral geometry processing with
    manifold harmonics") with exact eigenvalue counts.  With
    ``A~ = M^-1/2 A M^-1/2`` the spectrum is cut into consecutive bands
    ``[c_0, c_1), [c_1, c_2), ...`` (``c_0 = -inf``).  For band ``j`` a shift
    ``sigma_j`` is put inside the band (the first one by inertia so that about
    half the band lies below it, the later ones from the eigenvalue density
    seen so far), ``A~ - sigma_j I`` is factorised (sparse LDL^T, indefinite:
    CHOLMOD's simplicial LDL^T with METIS, or without scikit-sparse a
    pivot-free SuperLU with a symmetric fill-reducing ordering), and a
    thick-restarted block Lanczos iteration (Krylov-Schur, full
    reorthogonalisation, BLAS-3) on ``(A~ - sigma_j I)^-1`` converges the
    eigenvalues around the shift.  By Sylvester's law of inertia the number of
    negative pivots of an LDL^T factor of ``A~ - s I`` is *exactly* the number
    of eigenvalues below ``s``: the band waits until all of ``[c_j, sigma_j)``
    has converged, puts the cut ``c_{j+1}`` in a gap of the converged values
    above the shift, factorises ``A~ - c_{j+1} I`` and is accepted only when it
    holds exactly ``N(c_{j+1}) - N(c_j)`` converged eigenvalues.  So no
    eigenvalue is missed or counted twice, and a (numerically) repeated
    eigenvalue is never split between two bands.  A Rayleigh-Ritz step on all
    computed vectors makes them orthonormal to machine precision; every
    residual is checked.  Several connected components (of the graph of
    ``A``) are solved one by one and merged: identical components repeat every
    eigenvalue more often than a Lanczos block can be trusted with.
``"auto"``
    ``"dense"`` for ``n <= 2000``, ``r > n/3`` or a non-diagonal ``M``,
    ``"bands"`` otherwise.

Both run with single-threaded BLAS by default (``blas_threads=1``): they are
dominated by tall-skinny matrix products and small LAPACK calls, for which
multithreaded OpenBLAS is several times slower as soon as the cores are
shared (threadpoolctl if installed, else the OpenBLAS entry points).
"""

from __future__ import annotations

import contextlib
import ctypes
import warnings
from typing import Callable, Optional

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

__all__ = ["smallest_eigenpairs"]

DENSE_MAX_N = 2000
# |lam| <= ZERO_TOL * ||M^-1/2 A M^-1/2|| is returned as exactly 0.0
ZERO_TOL = 1e-12
_DEBUG = False
_RESTART = 3.0  # Krylov-Schur restart length / band size
_KEEP = 1.5  # Ritz vectors kept at a restart / band size
_SOLVES = 16  # solve budget of a band / band size
_CONV = 0.2  # a Ritz pair has converged at a residual <= _CONV * tol * ||A~||


# --------------------------------------------------------------------------
# BLAS threads
# --------------------------------------------------------------------------

_OPENBLAS_CTL = None


def _openblas_controls():
    """(get, set) pairs for every OpenBLAS loaded in this process (Linux)."""
    global _OPENBLAS_CTL
    if _OPENBLAS_CTL is not None:
        return _OPENBLAS_CTL
    ctl = []
    try:
        paths = set()
        with open("/proc/self/maps") as fh:
            for line in fh:
                p = line.split()[-1]
                if "openblas" in p.lower() and ".so" in p:
                    paths.add(p)
        for p in sorted(paths):
            lib = ctypes.CDLL(p)
            for pre in ("scipy_openblas", "openblas"):
                for suf in ("64_", ""):
                    try:
                        g = getattr(lib, f"{pre}_get_num_threads{suf}")
                        s = getattr(lib, f"{pre}_set_num_threads{suf}")
                    except AttributeError:
                        continue
                    g.restype = ctypes.c_int
                    s.argtypes = [ctypes.c_int]
                    ctl.append((g, s))
                    break
                else:
                    continue
                break
    except Exception:  # not Linux, no /proc, exotic BLAS: leave threads alone
        ctl = []
    _OPENBLAS_CTL = ctl
    return ctl


@contextlib.contextmanager
def _blas_threads(k):
    if k is None:
        yield
        return
    try:
        from threadpoolctl import threadpool_limits  # optional
    except ImportError:
        threadpool_limits = None
    if threadpool_limits is not None:
        with threadpool_limits(limits=int(k), user_api="blas"):
            yield
        return
    ctl = _openblas_controls()
    old = [g() for g, _ in ctl]
    try:
        for _, s in ctl:
            s(int(k))
        yield
    finally:
        for (_, s), o in zip(ctl, old):
            s(o)


# --------------------------------------------------------------------------
# input handling, dense path, factorisations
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


def _spmm(S, X):
    """S @ X for sparse S and a dense block X (scipy's kernels are several
    times faster on C-ordered blocks)."""
    return S @ np.ascontiguousarray(X)


def _residuals_scaled(At, lam, Psi, normA):
    """||A~ psi - lam psi|| / (||A~|| ||psi||) for every column."""
    R = _spmm(At, Psi) - Psi * lam[None, :]
    den = max(normA, np.finfo(float).tiny) * np.maximum(np.linalg.norm(Psi, axis=0), np.finfo(float).tiny)
    return np.linalg.norm(R, axis=0) / den


# --------------------------------------------------------------------------
# dense path
# --------------------------------------------------------------------------


#: largest n the dense path accepts (3 dense n×n float64 arrays: about 2.4 GiB)
DENSE_LIMIT_N = 10_000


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
        """(solve, n_neg) for A~ - sigma I; _SingularShift if it is (nearly)
        singular or the pivot-free factorisation is unstable."""
        B = self.matrix(sigma)
        solve, n_neg = self._factor(B)
        # LDL^T without pivoting of an indefinite matrix: check the backward error
        x = np.random.default_rng(12345).standard_normal(self.n)
        rhs = B @ x
        err = np.linalg.norm(B @ solve(rhs) - rhs) / max(np.linalg.norm(rhs), np.finfo(float).tiny)
        if not err <= 1e-8:
            raise _SingularShift(f"unstable factorisation (backward error {err:.1e})")
        return solve, n_neg

    def _factor(self, B):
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


def _orthonormalise(W, thr):
    """W = Q R by CholQR2.  Returns None when W is (nearly) rank deficient."""
    G = W.T @ W
    if np.sqrt(max(float(np.min(np.diag(G))), 0.0)) <= thr:
        return None
    try:
        R1 = np.linalg.cholesky(G).T
        Q = W @ np.linalg.inv(R1)
        R2 = np.linalg.cholesky(Q.T @ Q).T
        Q = Q @ np.linalg.inv(R2)
    except np.linalg.LinAlgError:
        return None
    R = R2 @ R1
    if np.min(np.abs(np.diag(R))) <= thr or not np.all(np.isfinite(R)):
        return None
    return np.asfortranarray(Q), R


class _BlockLanczos:
    """Thick-restarted block Lanczos (Krylov-Schur) with full
    reorthogonalisation for a symmetric operator T.

    After ``step()``, ``T Q_k = Q_k H_k + Q_next R E^T`` (E: the last block);
    ``H_k`` is block tridiagonal, plus an "arrow" after a restart.
    ``ritz()`` returns the Ritz values of ``H_k``, the coefficient vectors and
    the residual norms ``||T y - theta y||``; ``restart(S_keep, theta_keep)``
    compresses the basis to the given Ritz vectors (plus the next block).
    """

    def __init__(self, apply_T, n, b, m_max, rng):
        self.apply_T = apply_T
        self.n, self.b, self.m_max, self.rng = n, b, m_max, rng
        self.Q = np.empty((n, m_max + b), order="F")
        self.H = np.zeros((m_max + b, m_max + b))
        self.Q[:, :b] = np.linalg.qr(rng.standard_normal((n, b)))[0]
        self.m = b  # basis vectors stored
        self.k = 0  # basis vectors whose image under T is known
        self.clo = 0  # the block being expanded couples to Q[:, clo:m-b]
        self.n_second = 0
        self.restarts = 0

    @property
    def full(self):
        """No room for another block."""
        return self.m > self.m_max or self.m + self.b > self.n

    def step(self):
        b, m, Q = self.b, self.m, self.Q
        j0 = m - b
        Qj = Q[:, j0:m]
        W = np.asarray(self.apply_T(Qj), dtype=np.float64, order="F")
        wnorm = float(np.max(np.linalg.norm(W, axis=0)))
        # the (block) recurrence: subtract the known couplings ...
        Aj = Qj.T @ W
        W -= Qj @ Aj
        if self.clo < j0:
            W -= Q[:, self.clo:j0] @ self.H[self.clo:j0, j0:m]
        # ... then one pass of full reorthogonalisation (its coefficients are at
        # the level of the loss of orthogonality, so one pass suffices)
        Qm = Q[:, :m]
        C = Qm.T @ W
        W -= Qm @ C
        Aj += C[j0:m]
        qr = _orthonormalise(W, 1e-3 * wnorm)
        if qr is None:
            # strong cancellation or (near) rank deficiency: second full pass,
            # Householder QR, random fill-up of the directions that vanished
            self.n_second += 1
            thr = 1e-10 * max(wnorm, np.finfo(float).tiny)
            W2 = W - Qm @ (Qm.T @ W)
            U, s, _ = np.linalg.svd(W2, full_matrices=False)
            keep = s > thr
            nk = int(keep.sum())
            Y = np.empty((self.n, b), order="F")
            Y[:, :nk] = U[:, keep]
            Y[:, nk:] = self.rng.standard_normal((self.n, b - nk))
            for _ in range(2):
                Y -= Qm @ (Qm.T @ Y)
                Y = np.linalg.qr(Y)[0]
            Qn = np.asfortranarray(Y)
            R = Qn.T @ W
        else:
            Qn, R = qr
        self.H[j0:m, j0:m] = 0.5 * (Aj + Aj.T)
        self.H[m:m + b, j0:m] = R
        self.H[j0:m, m:m + b] = R.T
        self.k = m
        self.clo = j0
        Q[:, m:m + b] = Qn
        self.m = m + b

    def ritz(self):
        """Ritz values theta, coefficients S and ``RS = R S_last`` (b x k):
        ``T y_i - theta_i y_i = Q_next RS[:, i]``."""
        k, b = self.k, self.b
        theta, S = np.linalg.eigh(self.H[:k, :k], UPLO="L")
        RS = self.H[k:k + b, k - b:k] @ S[k - b:k, :]
        return theta, S, RS

    @property
    def next_block(self):
        return self.Q[:, self.k:self.k + self.b]

    def vectors(self, S_sel):
        return self.Q[:, :self.k] @ S_sel

    def restart(self, S_keep, theta_keep):
        """Keep the Ritz vectors ``Q_k S_keep`` (Ritz values ``theta_keep``)."""
        k, b, Q, H = self.k, self.b, self.Q, self.H
        p = S_keep.shape[1]
        E = H[k:k + b, k - b:k] @ S_keep[k - b:k, :]  # coupling to the next block
        Y = Q[:, :k] @ S_keep
        Qnext = Q[:, k:k + b].copy()
        Q[:, :p] = Y
        Q[:, p:p + b] = Qnext
        H[:, :] = 0.0
        H[:p, :p] = np.diag(theta_keep)
        H[p:p + b, :p] = E
        H[:p, p:p + b] = E.T
        self.k = p
        self.m = p + b
        self.clo = 0
        self.restarts += 1


# --------------------------------------------------------------------------
# spectrum slicing
# --------------------------------------------------------------------------


def _bands(At, r, tol, progress, band_size=None, block=None, seed=0, info=None, mass_total=None):
    n = At.shape[0]
    normA = _norm_est(At)
    stats = dict(bands=0, factorizations=0, solves=0, retries=0, krylov_dims=[], band_sizes=[])
    if normA == 0.0:  # A == 0: every vector is an eigenvector with eigenvalue 0
        Q, _ = np.linalg.qr(np.random.default_rng(seed).standard_normal((n, r)))
        stats["orthonormality"] = float(np.max(np.abs(Q.T @ Q - np.eye(r))))
        if info is not None:
            info.update(stats)
        return np.zeros(r), Q, normA
    if mass_total is None:
        mass_total = float(n)
    fac = _ShiftedLDL(At)
    stats["backend"] = fac.backend
    rng = np.random.default_rng(seed)
    # band size: large bands have fewer slowly converging edges and need fewer
    # factorisations; the restarted Krylov basis (_RESTART * band) must fit in
    # ~500 MB
    kb_mem = int(6e7 // max(n, 1) / _RESTART)
    kb_nom = int(band_size) if band_size else int(max(10, min(max(30, (2 * r) // 3), 200, kb_mem)))
    b = int(block) if block else int(min(12, max(4, kb_nom // 8)))
    b = max(1, min(b, n // 4 if n >= 8 else 1))
    res_tol_abs = tol * normA  # acceptance, absolute in eigenvalue units

    def factor(sigma):
        for attempt in range(8):
            try:
                stats["factorizations"] += 1
                return sigma, fac.factor(sigma)
            except _SingularShift:  # hit an eigenvalue / zero pivot: nudge
                sigma = sigma + (attempt + 1) * 1e-8 * max(abs(sigma), 1e-6 * normA)
        raise RuntimeError(f"spectrum slicing: could not factorise A~ - sigma I near sigma={sigma:.6e}")

    # A is PSD: no eigenvalue below a small negative shift
    s0, (_, n0) = factor(-1e-6 * normA)
    if n0 != 0:
        raise ValueError(
            f"A is not positive semidefinite: A~ - sigma I has {n0} negative pivots at sigma={s0:.3e} < 0")
    lam_acc, vec_acc = [], []
    count = 0  # exact number of eigenvalues below c_lo (inertia)
    c_lo = -np.inf  # lower end of the current band
    density = None
    while count < r:
        need = r - count
        if density is None:
            # first band, centred by the inertia: about kb/2 eigenvalues below
            # sigma.  Initial guess from Weyl's law for surfaces,
            # N(lam) ~ trace(M) lam / (4 pi), corrected by the counts.
            kb = min(kb_nom, need + max(4, need // 8)) if need < 1.5 * kb_nom else kb_nom
            target = max(1.0, 0.5 * kb)
            sigma = 4.0 * np.pi * target / max(mass_total, np.finfo(float).tiny)
            for _ in range(6):
                sigma, fs = factor(sigma)
                if 0.3 * kb <= fs[1] <= 0.7 * kb or (fs[1] <= 0.7 * kb and sigma > 0.5 * normA):
                    break
                sigma *= target / fs[1] if fs[1] > 0 else 4.0
            d = sigma
        else:
            kb = need + max(6, need // 8) if need + max(6, need // 8) <= 1.5 * kb_nom else kb_nom
            d = 0.5 * kb / density
            sigma, fs = factor(c_lo + d)
            d = sigma - c_lo
        out = None
        m_budget = int(max(_SOLVES * max(kb, kb_nom) + 4 * b, 16 * b))  # solves per band
        for attempt in range(4):
            out = _band(At, factor, fs, sigma, d, c_lo, count, need, kb, b, res_tol_abs,
                        normA, m_budget, rng, stats)
            if out is not None:
                break
            # Krylov budget exhausted: a narrower band, a larger budget
            stats["retries"] += 1
            m_budget = int(1.5 * m_budget)
            kb = max(4, kb // 2)
            d *= 0.5
            sigma, fs = factor((c_lo if np.isfinite(c_lo) else 0.0) + d)
        if out is None:
            raise RuntimeError(
                f"spectrum slicing: block Lanczos did not converge in the band above "
                f"{(c_lo if np.isfinite(c_lo) else 0.0):.6e} (found {count} of {r} eigenpairs)")
        lam_b, Y_b, c_next, n_next = out
        lam_acc.append(lam_b)
        vec_acc.append(Y_b)
        stats["band_sizes"].append(int(lam_b.size))
        # Weyl: the counting function of a surface grows linearly in lambda,
        # so the cumulative density is a stable estimate for the next band
        if c_next > 0 and n_next > 0:
            density = n_next / c_next
        elif density is None:
            density = 1.0 / max(abs(c_next), 1e-14 * normA)
        count = n_next
        c_lo = c_next
        stats["bands"] += 1
        if progress is not None:
            progress(min(count, r), r)
    lam = np.concatenate(lam_acc)
    Psi = np.concatenate(vec_acc, axis=1) if len(vec_acc) > 1 else vec_acc[0]
    order = np.argsort(lam, kind="stable")[:r]
    lam = lam[order]
    Psi = np.asfortranarray(Psi[:, order])
    # Rayleigh-Ritz on the computed (invariant to ~tol) subspace: orthonormal
    # to machine precision, eigenvalues unchanged to ~tol^2
    G = Psi.T @ Psi
    Hm = Psi.T @ _spmm(At, Psi)
    try:
        lam, Z = sla.eigh(0.5 * (Hm + Hm.T), 0.5 * (G + G.T))
    except np.linalg.LinAlgError:
        raise RuntimeError("spectrum slicing: computed eigenvectors are linearly dependent") from None
    Psi = Psi @ Z
    # Gram matrix of the result (Psi Z)^T (Psi Z) = Z^T G Z, without another n r^2 product
    stats["orthonormality"] = float(np.max(np.abs(Z.T @ G @ Z - np.eye(r))))
    if info is not None:
        info.update(stats)
    return lam, Psi, normA


def _band(At, factor, fs, sigma, d, lo, count, need, kb, b, res_tol_abs, normA,
          m_budget, rng, stats):
    """All eigenvalues in [lo, c_next) for the shift sigma = lo + d.

    ``fs = (solve, N(sigma))`` is the factorisation of ``A~ - sigma I``;
    exactly ``count`` eigenvalues lie below ``lo`` (``lo = -inf``, ``count =
    0`` for the first band, then ``d`` is the distance to 0), so exactly
    ``N(sigma) - count`` lie in [lo, sigma).  Once those and a contiguous run
    of eigenvalues above ``sigma`` have converged, a cut ``c_next`` is put in a
    gap of the converged values, ``A~ - c_next I`` is factorised, and the band
    is accepted when exactly ``N(c_next) - count`` converged Ritz values lie in
    [lo, c_next).

    Returns ``(lam, Y, c_next, N(c_next))`` or ``None`` if the Krylov budget
    ran out.

    Convergence: a Ritz pair with ``T y = theta y + Q_next R s`` has
    ``(A~ - lam) y = -(A~ - sigma) Q_next R s / theta``, so its residual is
    known from ``(A~ - sigma) Q_next`` (b sparse products) without forming
    ``y``; the accepted pairs are checked explicitly.
    """
    n = At.shape[0]
    solve, n_sigma = fs
    n_lower = n_sigma - count  # eigenvalues in [lo, sigma)

    def apply_T(X):
        stats["solves"] += X.shape[1]
        return solve(X)

    # restart length (Krylov-Schur); at most ~500 MB of basis vectors
    m_rst = int(max(_RESTART * kb, 8 * b, kb + 4 * b))
    m_rst = int(max(min(m_rst, 6e7 // max(n, 1)), 4 * b))
    m_rst = max(min(m_rst, n - 2 * b), b)
    p_keep = int(min(m_rst - 2 * b, max(_KEEP * kb, 2 * b)))
    lz = _BlockLanczos(apply_T, n, b, m_rst, rng)
    gap_tol = max(100.0 * res_tol_abs, 1e-10 * normA)
    min_k = max(b, min(kb, m_rst - b))
    c_next = n_next = None
    solves0 = stats["solves"]
    # convergence is judged by the eigen-residual in lambda units, which the
    # Lanczos relation gives without forming Ritz vectors: for T y = theta y +
    # Q_next R s, (A~ - lam) y = -(A~ - sigma) Q_next R s / theta
    res_conv = _CONV * res_tol_abs
    last = None
    while True:
        used = stats["solves"] - solves0
        if lz.full:
            if lz.m + lz.b > n or used >= m_budget or p_keep < b:
                return None
            theta_l, S_l = last if last is not None else lz.ritz()[:2]
            keep = np.sort(np.argsort(-np.abs(theta_l))[:p_keep])
            lz.restart(S_l[:, keep], theta_l[keep])
        last = None
        lz.step()
        if lz.k < min_k and not lz.full:
            continue
        theta, S, RS = lz.ritz()
        last = (theta, S)
        ok = theta != 0
        lam = np.full(theta.shape, np.inf)
        lam[ok] = sigma + 1.0 / theta[ok]
        Qn = lz.next_block
        Z = _spmm(At, Qn) - sigma * Qn
        GZ = Z.T @ Z
        res_lam = np.full(theta.shape, np.inf)
        res_lam[ok] = np.sqrt(np.maximum(np.einsum("ij,ik,kj->j", RS[:, ok], GZ, RS[:, ok]), 0.0)) / np.abs(theta[ok])
        conv = ok & (res_lam <= res_conv)
        fin = np.isfinite(lam)
        if _DEBUG:
            print(f"  k={lz.k} sigma={sigma:.5g} nconv={int(conv.sum())}")
        # ---- converged values, contiguous from the lower end of the band ----
        low = (lam >= lo) & (lam < sigma)
        if not np.all(conv[low]) or np.count_nonzero(low) < n_lower:
            continue
        up = np.flatnonzero((lam >= sigma) & fin)
        up = up[np.argsort(lam[up])]
        bad = np.flatnonzero(~conv[up])
        p = int(bad[0]) if bad.size else up.size
        Cw = np.concatenate([np.sort(lam[low]), lam[up[:p]]])
        nxt = lam[up[p]] if p < up.size else np.inf
        base = sigma
        if Cw.size == 0 and not np.isfinite(lo):
            continue
        if c_next is not None and np.min(np.abs(lam[fin] - c_next), initial=np.inf) < 0.5 * gap_tol:
            c_next = n_next = None  # a Ritz value moved onto the cut: choose another
        if c_next is None:
            relaxed = used >= 0.75 * m_budget
            c_try = _choose_cut(Cw, nxt, base, lo, d, need, gap_tol,
                                final=(kb >= need and not relaxed))
            if c_try is None:
                continue  # no usable gap yet: more Ritz values have to converge
            c_next, (_, n_next) = factor(c_try)
            if np.min(np.abs(lam[fin] - c_next), initial=np.inf) < 0.5 * gap_tol:
                c_next = n_next = None
                continue
        # ---- verify the count in [lo, c_next) with the inertia ----
        sel = conv & (lam < c_next) & (lam >= lo)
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
        rn = np.linalg.norm(_spmm(At, Y) - Y * lam_sel[None, :], axis=0)
        if np.any(rn > 0.25 * res_tol_abs):  # margin for the final Rayleigh-Ritz
            # the estimate was off (inexact solves): converge further
            stats["residual_retries"] = stats.get("residual_retries", 0) + 1
            if _DEBUG:
                bad = np.argsort(-rn)[:3]
                print(f"  residual retry at sigma={sigma:.5g}: worst lam={lam_sel[bad]} "
                      f"rn/thr={rn[bad] / (0.25 * res_tol_abs)}")
            res_conv *= min(0.5, 0.125 * res_tol_abs / float(np.max(rn)))
            if res_conv < 1e-8 * res_tol_abs:
                raise RuntimeError(
                    f"spectrum slicing: relative residual {rn.max() / normA:.3e} above tol at "
                    f"shift {sigma:.6e}")
            continue
        stats["krylov_dims"].append(int(lz.k))
        if _DEBUG:
            print(f"band: sigma={sigma:.6g} lo={lo:.6g} c_next={c_next:.6g} found={lam_sel.size} "
                  f"K={lz.k} solves={stats['solves'] - solves0} restarts={lz.restarts} second={lz.n_second}")
        return lam_sel, Y, c_next, n_next


def _choose_cut(Cw, nxt, base, lo, d, need, gap_tol, final=False):
    """A cut point in a gap of the converged values ``Cw`` (ascending).

    ``Cw`` holds every eigenvalue of the band from its lower end up to
    ``Cw[-1]`` (if nothing was missed; the inertia check decides), ``nxt`` is
    the next, unconverged Ritz value; the gap towards it is a last resort.
    ``base`` is the shift, ``d`` its distance to the lower end of the band.
    ``final``: the band is meant to reach the need-th eigenvalue, do not cut
    before it.  Returns None when no acceptable cut exists yet.
    """
    pad = 0
    if Cw.size == 0:
        Cw = np.array([lo])  # nothing in [lo, ...) converged yet: measure from lo
        pad = 1
    ext = np.append(Cw, nxt)
    gaps = np.diff(ext)
    with np.errstate(invalid="ignore"):
        gpt = 0.5 * (ext[1:] + ext[:-1])
    dd = d
    if not np.isfinite(nxt):
        gaps[-1] = np.inf
        gpt[-1] = Cw[-1] + max(gap_tol, 0.5 * dd)
    # never cut much further than the band was meant to reach
    gpt[-1] = min(gpt[-1], max(base + 1.2 * dd, Cw[-1] + gap_tol))
    valid = gaps > gap_tol
    inner = valid.copy()
    inner[-1] = False
    idx = np.arange(gaps.size)
    if Cw.size - pad >= need:
        # final band: the first gap above the need-th eigenvalue of the band
        cand = np.flatnonzero(inner & (idx >= need - 1 + pad))
        if not cand.size:
            cand = np.flatnonzero(valid & (idx >= need - 1 + pad))
        return float(gpt[cand[0]]) if cand.size else None
    if final:
        return None
    # the highest gap of decent size in the upper part of the band
    spacing = (Cw[-1] - Cw[0]) / max(Cw.size - 1, 1)
    upper = inner & (gpt >= base + 0.3 * dd)
    good = upper & (gaps >= 0.3 * spacing)
    if np.any(good):
        return float(gpt[np.flatnonzero(good)[-1]])
    if np.any(upper) and Cw[-1] >= base + 0.5 * dd:
        cand = np.flatnonzero(upper)
        return float(gpt[cand[np.argmax(gaps[cand] * (1.0 + 1e-3 * np.arange(cand.size)))]])
    if valid[-1] and gpt[-1] >= base + 0.3 * dd:
        return float(gpt[-1])
    return None


def _by_components(A, M, r, ncomp, labels, tol, progress, band_size, block_size,
                   blas_threads, info):
    """Eigenpairs of a block-diagonal pencil, one connected component at a time."""
    n = A.shape[0]
    parts = []
    done = 0
    stats = dict(components=int(ncomp), component_info=[])
    for k in range(ncomp):
        idx = np.flatnonzero(labels == k)
        rk = min(r, idx.size)
        sub = "bands" if (idx.size > DENSE_MAX_N and 3 * rk <= idx.size) else "dense"
        if sub == "bands" and idx.size < 8 * max(rk, 16):
            sub = "dense"
        ik = {}
        lam_k, Phi_k = smallest_eigenpairs(A[idx][:, idx], M[idx][:, idx], rk, tol=tol, method=sub,
                                           band_size=band_size, block_size=block_size,
                                           blas_threads=blas_threads, info=ik)
        stats["component_info"].append(dict(n=int(idx.size), r=int(rk), method=sub, **ik))
        parts.append((lam_k, idx, Phi_k))
        done += rk
        if progress is not None:
            progress(min(done, r) if k < ncomp - 1 else r, r)
    lam_all = np.concatenate([p[0] for p in parts])
    comp = np.concatenate([np.full(p[0].size, j) for j, p in enumerate(parts)])
    col = np.concatenate([np.arange(p[0].size) for p in parts])
    order = np.argsort(lam_all, kind="stable")[:r]
    lam = np.ascontiguousarray(lam_all[order])
    Phi = np.zeros((n, r))
    for j, (c, i) in enumerate(zip(comp[order], col[order])):
        _, idx, Phi_k = parts[c]
        Phi[idx, j] = Phi_k[:, i]
    if info is not None:
        info.update(stats)
    return lam, Phi


# --------------------------------------------------------------------------
# public entry point
# --------------------------------------------------------------------------


def smallest_eigenpairs(A, M, r, *, tol: float = 1e-10,
                        progress: Optional[Callable[[int, int], None]] = None,
                        method: str = "auto", band_size: Optional[int] = None,
                        block_size: Optional[int] = None, blas_threads: Optional[int] = 1,
                        info: Optional[dict] = None):
    """The ``r`` smallest eigenpairs of ``A phi = lam M phi``.

    Parameters
    ----------
    A : (n, n) sparse symmetric positive semidefinite (e.g. ``-igl.cotmatrix``).
    M : (n, n) sparse symmetric positive definite; diagonal (lumped mass) for
        the iterative method.
    r : number of eigenpairs, ``1 <= r <= n``.
    tol : every returned pair satisfies ``||A~ psi - lam psi|| <= tol ||A~|| ||psi||``
        with ``A~ = M^-1/2 A M^-1/2``, ``psi = M^1/2 phi`` (i.e. the residual
        ``A phi - lam M phi`` measured in the ``M^-1`` norm); ``||A~||`` is its
        Gershgorin bound (>= lam_max).  Checked on the result.  Eigenvalues
        are far more accurate than that (they agree with ARPACK's to ~1e-13).
    progress : optional ``callable(done, total)``, called after every band
        (after every connected component when they are solved one by one;
        once at the end for the dense method).
    method : ``"auto"`` (dense for ``n <= 2000``, ``r > n/3`` or a
        non-diagonal ``M``, else ``"bands"``), ``"dense"`` or ``"bands"``
        (spectrum slicing, see the module docstring; a pencil with several
        connected components is solved component by component).
    band_size, block_size : tuning knobs of ``"bands"`` (target eigenvalues per
        band, Lanczos block size); by default chosen from ``r``.
    blas_threads : BLAS threads during the computation (``None``: leave as
        is).  Default 1: on shared cores multithreaded BLAS is several times
        slower for these (tall-skinny / small) products.
    info : optional dict, filled with statistics of ``"bands"`` (bands,
        factorizations, solves, krylov_dims, band_sizes, backend,
        orthonormality, max_residual; components/component_info).

    Returns
    -------
    lam : (r,) float64, ascending.  Zero eigenvalues (one per connected
        component of a Laplacian; their number is exact) are returned as
        exactly ``0.0`` (``|lam| <= 1e-12 ||A~||``).
    Phi : (n, r) float64, ``Phi.T @ M @ Phi = I``.  Within a repeated
        eigenvalue any orthonormal basis of the eigenspace may be returned.

    Raises
    ------
    ValueError : bad shapes or types, ``r < 1`` or ``r > n``, non-symmetric
        input, ``A`` not positive semidefinite, ``M`` not positive, a
        non-diagonal ``M`` with ``method="bands"`` (or with ``n > 8000``),
        unknown ``method``.
    RuntimeError : the iteration did not converge, or the result failed its
        residual, orthonormality or eigenvalue-count checks.
    """
    A, M, n, r = _check_inputs(A, M, r)
    if not (tol > 0):
        raise ValueError(f"tol must be > 0, got {tol}")
    d = _diag_of(M)
    if d is not None and not np.all(d > 0):
        raise ValueError("M must be positive definite (its diagonal has entries <= 0)")
    if method not in ("auto", "dense", "bands"):
        raise ValueError(f"unknown method {method!r}; use 'auto', 'dense' or 'bands'")
    if method == "auto":
        if d is None and n > 4 * DENSE_MAX_N:
            raise ValueError(
                f"M is not diagonal: only the dense method handles a consistent mass matrix, "
                f"and n={n} is too large for it (lump M, e.g. igl.MASSMATRIX_TYPE_VORONOI)")
        method = "dense" if (n <= DENSE_MAX_N or 3 * r > n or d is None) else "bands"
    if method == "bands" and d is None:
        raise ValueError("method='bands' needs a diagonal (lumped) mass matrix M")
    if method == "dense" and n > DENSE_LIMIT_N:
        # a dense n×n pencil needs about 3·8·n² bytes: refuse before running out of memory
        raise ValueError(
            f"{r} eigenpairs of a {n}-vertex pencil would need the dense solver "
            f"({3 * 8 * n * n / 2**30:.1f} GiB); ask for r <= n/3 = {n // 3} "
            f"(the banded solver) or use a smaller mesh")
    if method == "bands":
        # several connected components: solve them one by one.  (Identical
        # components repeat every eigenvalue, a multiplicity a block Krylov
        # method cannot be trusted with; the cost is the same to leading order.)
        from scipy.sparse.csgraph import connected_components

        ncomp, labels = connected_components(A, directed=False)
        if ncomp > 1:
            return _by_components(A, M, r, ncomp, labels, tol, progress, band_size,
                                  block_size, blas_threads, info)
    orth_err = None
    if method == "dense":
        with _blas_threads(blas_threads):
            lam, Phi = _dense(A, M, d, r, tol)
    else:
        At, s = _scaled(A, d)
        stats = {}
        with _blas_threads(blas_threads):
            lam, Psi, normA = _bands(At, r, tol, progress, band_size=band_size,
                                     block=block_size, info=stats, mass_total=float(np.sum(d)))
            res = _residuals_scaled(At, lam, Psi, normA)
        orth_err = stats["orthonormality"]
        stats["max_residual"] = float(np.max(res))
        if info is not None:
            info.update(stats)
        if not np.all(np.isfinite(lam)) or np.max(res) > tol:
            raise RuntimeError(
                f"spectrum slicing: max relative residual {np.max(res):.3e} above tol={tol:.1e}")
        lam = _snap_and_check(lam, normA, "spectrum slicing")
        Phi = Psi * s[:, None]
    lam = np.ascontiguousarray(lam, dtype=np.float64)
    Phi = np.ascontiguousarray(Phi, dtype=np.float64)
    # final M-orthonormality check (for "bands" from the r x r Gram identity)
    if orth_err is None:
        MPhi = (M @ Phi) if d is None else Phi * d[:, None]
        orth_err = float(np.max(np.abs(Phi.T @ MPhi - np.eye(r))))
    if not orth_err <= 1e-10:
        raise RuntimeError(f"eigenvectors are not M-orthonormal: max |Phi^T M Phi - I| = {orth_err:.3e}")
    if np.any(np.diff(lam) < 0):
        raise RuntimeError("eigenvalues are not in ascending order")
    if progress is not None and method == "dense":
        progress(r, r)
    return lam, Phi
