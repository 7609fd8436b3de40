"""The GLE solve (paper eq. 2, corrected for the null space: NOTES.md §2).

For one coordinate at a time, GLE minimises ``Σ_i w_i (f(p_i) − d_i)² + γ Σ_k μ_k c_k²``;
its minimiser is ``f = K[:, H] a + N b`` with

    [ γW + K_HH   N_H ] [a]   [D]
    [ N_Hᵀ         0  ] [b] = [0],        W = diag(1/w_i).

With ``null_space=False`` the paper's own system ``(γW + K_HH) a = D``, ``f = K[:, H] a``
is solved instead; it forbids the unpenalised functions (for Laplacian kernels: it
forces a zero-mean displacement) and is kept only to compare with the paper.

A kernel supported on a region of interest (``kernel.roi``, :mod:`arap_gle.kernels.roi`)
is solved in the ROI's local coordinates: the handles are mapped to local ids (a handle
outside the ROI is an error naming it), the system is the ROI kernel's, and only
:meth:`GLEProblem.solve` zero-extends the field to the mesh (:meth:`GLEProblem.solve_local`
does not).
"""
from __future__ import annotations

import warnings

import numpy as np
import scipy.linalg as sla

from solvers.dense import tall_matmul
from solvers.threads import single_threaded_blas

from .errors import HandleError
from .handles import check_handle_ids, check_referenced, check_weights
from .memory import check_memory
from .validate import check_gamma

__all__ = ["gle_solve", "GLEProblem", "check_finite_displacements"]


def check_finite_displacements(D, H):
    """``D`` unchanged if finite; otherwise :class:`HandleError` naming the first handle (its
    position in ``H`` and its vertex) whose displacement is not finite."""
    bad = np.flatnonzero(~np.isfinite(D).all(axis=1))
    if bad.size:
        k = int(bad[0])
        v = np.asarray(H).ravel()[k] if np.asarray(H).size > k else "?"
        raise HandleError(f"displacements must be finite: handle #{k} (vertex {v}) has {D[k].tolist()}"
                          + (f" ({bad.size} handles in all)" if bad.size > 1 else ""))
    return D


class GLEProblem:
    """The GLE system for one kernel and one handle set, factored once.

    ``solve(D)`` is then O(l² + n·l) (or O(n·r) for spectral kernels): changing the
    targets re-solves without new kernel columns. A new kernel (e.g. new penalties of the
    same eigenbasis) needs a new problem, which costs only ``kernel.block(H)``.

    Parameters
    ----------
    kernel : a kernel (see :mod:`arap_gle.kernels`)
    handles : (l,) int array, distinct vertex indices
    gamma : float ≥ 0
    weights : (l,) positive, optional
    null_space : bool
        Use the augmented system (default) or the paper's plain one.

    Attributes
    ----------
    handles : the handles as given (mesh ids)
    roi : the kernel's region of interest, or ``None``
    kernel, H, N : the kernel, handles and null space the system is made of: for an ROI
        kernel its local kernel (``kernel.local``), the handles' local ids and the local
        null space.
    """

    def __init__(self, kernel, handles, gamma=0.0, weights=None, null_space=True):
        H = check_handle_ids(handles, kernel.n)
        if kernel.mesh is not None:
            check_referenced(kernel.mesh, H)
        gamma = check_gamma(gamma)
        w = check_weights(weights, H.size)
        self.handles, self.outer = H, kernel
        self.roi = getattr(kernel, "roi", None)
        if self.roi is not None:
            H = self.roi.to_local(H)
            kernel = kernel.local
        self.kernel, self.H, self.gamma, self.w = kernel, H, gamma, w
        #: (k,) the vertices (kernel ids) of components with no handle: their field is 0
        self.rest = (kernel.mesh.free_vertices(H) if hasattr(kernel.mesh, "free_vertices")
                     else np.zeros(0, np.int64))
        N = kernel.null_space if null_space else np.zeros((kernel.n, 0))
        k_all = N.shape[1]
        if k_all and self.rest.size:
            N = _handled_null_space(N, H)
        self.N = N
        self._reduced = N.shape[1] != k_all  # the kernel's own N is not the system's
        l, k0 = H.size, N.shape[1]
        # the system, its LU factors and the block: a few (l + k0)² arrays
        check_memory(8.0 * 4 * (l + k0) ** 2, f"the GLE system of {l} handles ((l + k0)², dense)",
                     "fix the vertices that never move through a region of interest "
                     "(roi=ROI.complement(mesh, fixed): the boundary, not handles), or use fewer "
                     "handles")
        S = np.zeros((l + k0, l + k0))
        with single_threaded_blas():  # small products: OpenBLAS's spinning threads would
            KHH = kernel.block(H)     # then slow the numba products that follow (16 ms vs 0.1)
        S[:l, :l] = KHH + np.diag(gamma / w)
        S[:l, l:] = N[H]
        S[l:, :l] = N[H].T
        self.system = S
        self.l, self.k0 = l, k0
        try:
            self._lu = sla.lu_factor(S, check_finite=True)
            ok = np.all(np.isfinite(self._lu[0])) and np.min(np.abs(np.diag(self._lu[0]))) > 1e-13 * max(np.abs(S).max(), 1e-300)
        except (sla.LinAlgError, ValueError):
            ok = False
        self._factor_map = None
        self._solves, self._KH = 0, None
        #: how the system is solved: "lu", "coefficient space" (K[H, H] = B Bᵀ too
        #: ill-conditioned to factor) or "least squares" (constraints that cannot all be met)
        self.solver = "lu"
        if not ok:
            self._lu = None
            with single_threaded_blas():
                B = kernel.block_factor(H)
            if B is not None:
                # ill-conditioned rather than infeasible, e.g. wavelet weights over 17 orders
                # of magnitude: solve in coefficient space, where cond(B) replaces cond(B Bᵀ)
                self._factor_map = self._coefficient_space_map(np.asarray(B, dtype=np.float64))
            self.solver = "coefficient space"
            if self._factor_map is None:
                self.solver = "least squares"
                # e.g. hard constraints (γ = 0) on more handles than a truncated basis can fit
                warnings.warn("GLE system is singular (more independent constraints than the "
                              "kernel can satisfy, e.g. gamma = 0 with a truncated basis); using "
                              "least squares", RuntimeWarning, stacklevel=2)

    def _coefficient_space_map(self, B):
        """``(Y, Cm)`` with ``y = Y D``, ``c = Cm D`` minimising, per column of ``D``,

            Σ_i w_i ((B y + N_H c)_i − D_i)² + γ ‖y‖²        (hard: min ‖y‖ s.t. B y + N_H c = D),

        the GLE problem with ``c_P = W^{1/2} y`` (``K_HH = B Bᵀ``, ``kernel.block_factor``);
        the field is ``kernel.apply_factor(y) + N c``. ``c`` is eliminated by the weighted
        complement ``Z`` of ``range(Ω N_H)``, ``Ω = diag(√(w/γ))`` (``√w`` when γ = 0), and
        the rest is an SVD of ``G = Zᵀ Ω B``: ``y = V φ(s) Uᵀ Zᵀ Ω D`` with ``φ = s/(s² + 1)``
        (γ > 0) or ``1/s`` (γ = 0: the minimum-norm solution). ``None`` when γ = 0 and ``G``
        has rank below l − k0 at 1e-13 relative: the hard constraints cannot all be met, and
        a minimum-norm least-squares fit would amplify the tiny singular values (measured on
        the knight with r = 40: 443 diagonals from the exact kernel against 0.95 for least
        squares on the GLE system, which truncates at the square root of that level)."""
        l, k0 = self.l, self.k0
        with single_threaded_blas():
            om = np.sqrt(self.w / self.gamma) if self.gamma > 0 else np.sqrt(self.w)
            NH = self.N[self.H]
            Q, R = np.linalg.qr(om[:, None] * NH, mode="complete")
            Q1, Z, R1 = Q[:, :k0], Q[:, k0:], R[:k0]
            G = Z.T @ (om[:, None] * B)
            U, sv, Vt = np.linalg.svd(G, full_matrices=False)
            if self.gamma > 0:
                phi = sv / (sv * sv + 1.0)
            else:
                if sv.size < l - k0 or (sv.size and sv.min() <= 1e-13 * sv.max()):
                    return None  # the hard constraints cannot all be met: least squares
                phi = 1.0 / sv
            Y = Vt.T @ (phi[:, None] * (U.T @ (Z.T * om[None, :])))         # q × l
            Cm = np.zeros((k0, l))
            if k0:
                Cm = sla.solve_triangular(R1, Q1.T * om[None, :] @ (np.eye(l) - B @ Y))
        return Y, Cm

    def _displacements(self, D):
        """``D`` as an (l, k) float64 array; HandleError naming the first non-finite row."""
        D = np.asarray(D, dtype=np.float64)
        if D.ndim != 2 or D.shape[0] != self.l:
            raise HandleError(f"displacements must have shape ({self.l}, k), got {D.shape}")
        return check_finite_displacements(D, self.H)

    def coefficients(self, D):
        """``(a, b)`` for displacements ``D`` (l, k)."""
        D = self._displacements(D)
        rhs = np.zeros((self.l + self.k0, D.shape[1]))
        rhs[: self.l] = D
        with single_threaded_blas():  # a small system: threads only cost here
            if self._lu is not None:
                x = sla.lu_solve(self._lu, rhs)
            else:
                x = np.linalg.lstsq(self.system, rhs, rcond=None)[0]
        return x[: self.l], x[self.l:]

    @property
    def least_squares(self) -> bool:
        """Whether the system is solved by least squares: the hard constraints cannot all be
        met (e.g. more handles than a truncated basis can fit); a warning said so."""
        return self.solver == "least squares"

    #: memory allowed for keeping ``K[:, H]`` between solves (bytes)
    column_budget = 2**28

    def solve(self, D):
        """(n, k) displacement field ``f = K[:, H] a + N b`` (zero outside an ROI).

        From the second solve on (an interactive session moving the targets), ``K[:, H]``
        is kept when it fits ``column_budget``: a re-solve then reads n×l numbers instead
        of the kernel's n×r basis (or l sparse solves)."""
        f = self.solve_local(D)
        if self.roi is None:
            return f
        out = np.zeros((self.roi.mesh.n,) + f.shape[1:])
        out[self.roi.vertices] = f
        return out

    def solve_local(self, D):
        """The field of :meth:`solve` on the kernel's own ids: the ROI's local ids for an
        ROI kernel (|R|, k), the mesh's otherwise. Components with no handle
        (:attr:`rest`) get 0 exactly."""
        f = self._solve_local(D)
        if self.rest.size:
            f[self.rest] = 0.0
        return f

    def _solve_local(self, D):
        if self._factor_map is not None:
            D = self._displacements(D)
            Y, Cm = self._factor_map
            f = self.kernel.apply_factor(Y @ D)
            return f + self.N @ (Cm @ D) if self.k0 else f
        a, b = self.coefficients(D)
        self._solves += 1
        KH = self._KH
        # worth it only where K[:, H] (n×l) is smaller than what apply reads (n×rank for
        # basis kernels; l solves for exact ones)
        rank = self.kernel.rank
        cheaper = self.l < (self.kernel.n if rank is None else rank)
        if KH is None and cheaper and self._solves >= 2 and self.kernel.n * self.l * 8 <= self.column_budget:
            KH = self._KH = np.ascontiguousarray(self.kernel.columns(self.H))
        return self._field(a, b, KH)

    def field(self, a, b) -> np.ndarray:
        """The GLE field ``K[:, H] a + N b`` of coefficients ``(a, b)`` (:meth:`coefficients`)
        on the kernel's own ids, through ``kernel.apply`` (no kernel columns kept, whatever
        the number of solves so far); components with no handle get 0 exactly, as in
        :meth:`solve_local`."""
        f = self._field(a, b, None)
        if self.rest.size:
            f[self.rest] = 0.0
        return f

    def _field(self, a, b, KH):
        with single_threaded_blas():
            if KH is None and self.k0 and not self._reduced:
                return self.kernel.apply_field(self.H, a, b)  # basis kernels: one pass
            f = tall_matmul(KH, a) if KH is not None else self.kernel.apply(self.H, a)
        if self.k0:
            f += self.N @ b
        return f


def _handled_null_space(N, H):
    """The part of ``span(N)`` that the handles see: ``N`` without the columns that vanish
    on every handle (the constants of components with no handle, which no constraint
    determines), or, when the columns mix components (eigenvectors of a repeated zero
    eigenvalue), ``N Q`` for the right singular vectors ``Q`` of ``N_H`` with non-zero
    singular values. Columns stay ``M``-orthonormal."""
    NH = N[H]
    seen = np.any(NH != 0, axis=0)
    if np.linalg.matrix_rank(NH[:, seen]) == int(seen.sum()):
        return N if seen.all() else np.ascontiguousarray(N[:, seen])
    _, s, Vt = np.linalg.svd(NH, full_matrices=False)
    r = int(np.sum(s > 1e-10 * max(float(s.max(initial=0.0)), 1e-300)))
    return np.ascontiguousarray(N @ Vt[:r].T)


def gle_solve(kernel, handles, displacements, gamma=0.0, weights=None, null_space=True):
    """Generalized Linear Editing: spread handle displacements by a kernel.

    Parameters
    ----------
    kernel : kernel object (:class:`~arap_gle.SpectralKernel`, :class:`~arap_gle.ExactKernel`, ...)
    handles : (l,) array_like of int, distinct vertex indices
    displacements : (l, 3) array_like: ``D = targets − V_H``
    gamma : float ≥ 0
        0 gives hard constraints.
    weights : (l,) array_like, optional
        Handle weights ``w_i`` (``W = diag(1/w_i)``).
    null_space : bool, default True
        Augmented system of NOTES.md §2 (right) or the paper's plain eq. (2) (kept to compare).

    Returns
    -------
    f : (n, 3) displacement field; the edited positions are ``V + f``.

    Examples
    --------
    >>> import numpy as np, arap_gle
    >>> mesh = arap_gle.shapes.icosphere(2)
    >>> K = arap_gle.ExactKernel(mesh, "bilaplacian")
    >>> H = np.array([mesh.V[:, 2].argmin(), mesh.V[:, 2].argmax()])
    >>> f = arap_gle.gle_solve(K, H, [[0, 0, 0], [0, 0, 1.0]])
    >>> U = arap_gle.naive_laplacian(mesh, H, mesh.V[H] + [[0, 0, 0], [0, 0, 1.0]])
    >>> bool(np.allclose(mesh.V + f, U))
    True
    """
    D = np.asarray(displacements, dtype=np.float64)
    H = np.asarray(handles)
    if D.ndim != 2 or D.shape[0] != H.size or D.shape[1] not in (2, 3):
        raise HandleError(f"displacements must have shape ({H.size}, 3) (or ({H.size}, 2) on a planar "
                          f"mesh), got {D.shape}")
    check_finite_displacements(D, H)
    return GLEProblem(kernel, H, gamma, weights, null_space).solve(D)
