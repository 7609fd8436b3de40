"""Sylvester inertia of ``S − σI`` by sparse LDLᵀ, for many shifts ``σ``.

``S`` is sparse symmetric. For every shift the symmetric factorisation

    P (S − σI) Pᵀ = L D Lᵀ          (P a fill-reducing permutation, chosen once)

has, by Sylvester's law of inertia, exactly as many negative pivots ``D_ii`` as ``S`` has
eigenvalues below ``σ`` (and as many positive ones as above, when no pivot is zero). The
same factorisation solves ``(S − σI) x = b``. Used by the eigen-solver's spectrum slicing
(:mod:`solvers.eigen.slicing`: eigenvalues below a cut) and by the sparse diffusion wavelets
(:mod:`solvers.diffusion_wavelets_sparse`: eigenvalues of ``T`` above a level threshold).

Backends (:func:`solvers.backends.factor_backend` decides):

- CHOLMOD's simplicial LDLᵀ: the symbolic analysis (ordering, elimination tree) is done
  once for all shifts, the shift enters through CHOLMOD's ``beta`` (it factors
  ``S + βI``, ``β = −σ``);
- without CHOLMOD, qdldl (a wheel): QDLDL's LDLᵀ with AMD's ordering, the same
  factorisation as CHOLMOD's simplicial one (ordering and symbolic analysis per shift: AMD
  costs little next to the numeric factorisation); its solves are
  :func:`solvers.triangular.unit_ldlt_solve` (many right-hand sides at once);
- without either, SuperLU's LU with no pivoting (``diag_pivot_thresh=0``, natural order)
  of ``P (S − σI) Pᵀ``, ``P`` a COLAMD ordering of the pattern used symmetrically: without
  pivoting the LU of a symmetric matrix is ``L (D Lᵀ)``, so the diagonal of ``U`` is ``D``.

None pivots, which is what keeps the inertia readable, but a pivot-free factorisation
of an indefinite matrix can be unstable: :meth:`ShiftedLDLT.factor` checks the backward
error on a random vector and refuses the shift (:class:`SingularShift`) when it is large.
When qdldl breaks down (an exact zero pivot, a non-finite pivot or a large backward error)
the same shift is factored again by SuperLU before it is refused, and the reason is kept in
:attr:`ShiftedLDLT.fallbacks`.
"""
from __future__ import annotations

import warnings

import numpy as np
import scipy.sparse as sp

from .backends import factor_backend

__all__ = ["ShiftedLDLT", "SingularShift"]


class SingularShift(Exception):
    """``S − σI`` is (numerically) singular, or its pivot-free factorisation broke down or
    is unstable: choose another shift."""


def _with_diagonal(S):
    """``S`` with every diagonal entry stored (explicit zeros where ``S`` has none), values
    unchanged, pattern otherwise the same; and the positions of the diagonal in ``data``."""
    n = S.shape[0]
    C = S.tocoo()
    rows = np.concatenate([C.row, np.arange(n)])
    cols = np.concatenate([C.col, np.arange(n)])
    vals = np.concatenate([C.data, np.zeros(n)])
    K = sp.csc_matrix((vals, (rows, cols)), shape=(n, n))  # sums duplicates, keeps zeros
    K.sort_indices()
    cols_of = np.repeat(np.arange(n), np.diff(K.indptr))
    dpos = np.flatnonzero(K.indices == cols_of)
    assert dpos.size == n
    return K, dpos


class ShiftedLDLT:
    """Factorisations of ``S − σI`` giving solves and the inertia; see the module docstring.

    Parameters
    ----------
    S : (n, n) sparse symmetric matrix. Its stored pattern (explicit zeros included) is
        what is analysed.
    orderings : CHOLMOD ordering methods, tried in turn (the first one compiled in wins).

    Attributes
    ----------
    backend : ``"cholmod"``, ``"qdldl"`` or ``"superlu"``.
    fallbacks : list of ``(sigma, reason)``: the shifts at which qdldl broke down and SuperLU
        factored instead.

    Examples
    --------
    >>> import numpy as np, scipy.sparse as sp
    >>> S = sp.diags([[-1.0] * 4, [2.0] * 5, [-1.0] * 4], [-1, 0, 1]).tocsc()
    >>> solve, n_neg = ShiftedLDLT(S).factor(1.5)   # eigenvalues 2 − 2cos(kπ/6)
    >>> n_neg, int(np.sum(np.linalg.eigvalsh(S.toarray()) < 1.5))
    (2, 2)
    """

    def __init__(self, S, orderings=("metis", "default")):
        S = sp.csc_matrix(S, dtype=np.float64)
        if S.shape[0] != S.shape[1]:
            raise ValueError(f"S must be square, got shape {S.shape}")
        if not S.has_sorted_indices:
            S = S.sorted_indices()
        self.n = S.shape[0]
        self._S = S
        self._K = None  # S with its diagonal stored, made when first needed (matrix())
        self.backend = None
        self._an = None
        self._perm = None
        self.fallbacks = []
        fb = factor_backend()
        if fb == "qdldl":
            self.backend = "qdldl"
        elif fb == "cholmod":
            from sksparse.cholmod import analyze

            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                for om in orderings:
                    try:
                        self._an = analyze(S, mode="simplicial", ordering_method=om)
                        break
                    except Exception:  # ordering not compiled in
                        self._an = None
            if self._an is not None:
                self.backend = "cholmod"
        if self.backend is None:
            self._superlu_ordering()
            self.backend = "superlu"

    def _superlu_ordering(self):
        """The COLAMD ordering the SuperLU path factors ``S − σI`` in."""
        if self._perm is None:
            from scipy.sparse.linalg import splu

            if self._K is None:
                self._store_diagonal()
            # COLAMD of the pattern (SuperLU's column ordering depends on the pattern only;
            # the values here just keep this one LU, with pivoting, from breaking down)
            P = self._K.copy()
            P.data[:] = -1.0
            P.data[self._dpos] = np.diff(P.indptr) + 1.0  # diagonally dominant
            lu = splu(P, permc_spec="COLAMD")
            self._perm = np.argsort(lu.perm_c)

    def _store_diagonal(self):
        # S − σI with the diagonal stored: SuperLU's matrix, and the backward-error check's
        self._K, self._dpos = _with_diagonal(self._S)
        self._kdiag = self._K.data[self._dpos].copy()

    def matrix(self, sigma) -> sp.csc_matrix:
        """``S − σI`` (the diagonal stored)."""
        if self._K is None:
            self._store_diagonal()
        B = self._K.copy()
        B.data[self._dpos] = self._kdiag - sigma
        return B

    def factorize(self, sigma):
        """``(D, solve)`` for ``S − σI``: the pivots (n,) in the factor's order and
        ``solve(B)`` applying ``(S − σI)^{-1}`` to an (n,) or (n, k) array. No checks but
        the backend's own: :class:`SingularShift` when it cannot factor at all."""
        if self.backend == "cholmod":
            from sksparse.cholmod import CholmodError

            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    f = self._an.cholesky(self._S, beta=-sigma)
                    D = f.D()
            except CholmodError as e:  # a zero pivot: CHOLMOD stops there
                raise SingularShift(str(e)) from None

            def solve(X, f=f):
                return f.solve_A(X)

            return D, solve
        if self.backend == "qdldl":
            from .triangular import qdldl_factors, unit_ldlt_solve

            try:
                Lu, D, perm = qdldl_factors(self.matrix(sigma))
            except (RuntimeError, ValueError) as e:  # an exactly zero pivot
                raise SingularShift(f"qdldl: {e}") from None

            def solve(X, Lu=Lu, D=D, perm=perm):
                return unit_ldlt_solve(Lu, D, perm, X)

            return D, solve
        return self._factorize_superlu(sigma)

    def _factorize_superlu(self, sigma):
        from scipy.sparse.linalg import splu

        self._superlu_ordering()
        p = self._perm
        Bp = self.matrix(sigma)[p][:, p].tocsc()
        try:
            lu = splu(Bp, permc_spec="NATURAL", diag_pivot_thresh=0.0,
                      options=dict(SymmetricMode=True))
        except RuntimeError as e:  # exactly singular
            raise SingularShift(str(e)) from None
        if not (np.array_equal(lu.perm_r, np.arange(self.n)) and np.array_equal(lu.perm_c, np.arange(self.n))):
            raise SingularShift("SuperLU pivoted: inertia unavailable")
        D = lu.U.diagonal()

        def solve(X, lu=lu, p=p):
            Y = np.empty_like(X)
            Y[p] = lu.solve(np.ascontiguousarray(X[p]))
            return Y

        return D, solve

    def factor(self, sigma):
        """``(solve, n_neg)`` for ``S − σI``, ``n_neg = #{λ(S) < σ}``; :class:`SingularShift`
        if it is (nearly) singular or the pivot-free factorisation is unstable. When qdldl
        breaks down at ``sigma``, SuperLU factors it before the shift is refused (the
        reason is appended to :attr:`fallbacks`)."""
        try:
            return self._checked(sigma, self.factorize(sigma))
        except SingularShift as e:
            if self.backend != "qdldl":
                raise
            self.fallbacks.append((float(sigma), str(e)))
            try:
                return self._checked(sigma, self._factorize_superlu(sigma))
            except SingularShift as e2:
                raise SingularShift(f"{e}; SuperLU: {e2}") from None

    def _checked(self, sigma, fact):
        D, solve = fact
        if not np.all(np.isfinite(D)) or np.any(D == 0.0):
            raise SingularShift("zero pivot")
        n_neg = int(np.count_nonzero(D < 0.0))
        # LDL^T without pivoting of an indefinite matrix: check the backward error
        B = self.matrix(sigma)
        x = np.random.default_rng(12345).standard_normal(self.n)
        rhs = B @ x
        err = np.linalg.norm(B @ solve(rhs) - rhs) / max(np.linalg.norm(rhs), np.finfo(float).tiny)
        if not err <= 1e-8:
            raise SingularShift(f"unstable factorisation (backward error {err:.1e})")
        return solve, n_neg
