"""The exact, untruncated gradient and bi-Laplacian kernels by sparse solves (NOTES.md §3)."""
from __future__ import annotations

from collections import OrderedDict

import numpy as np

from ..memory import check_memory
from ..mesh.poisson import form_solver, poisson_solver
from .protocol import Kernel
from .roi import roi_kernel

__all__ = ["ExactKernel", "KINDS"]

#: the exact kernels (``"bilaplacian_mesh"``: see :class:`ExactKernel`)
KINDS = ("gradient", "bilaplacian", "bilaplacian_mesh", "bilaplacian_dirichlet")


class ExactKernel(Kernel):
    """The untruncated gradient (``Σ_{λ>0} φφᵀ/λ``) or bi-Laplacian (``Σ φφᵀ/λ²``)
    kernel through one factorisation of the grounded ``A`` per mesh (NOTES.md §3).

    ``K₁ y = z`` with ``A z = (I − M N Nᵀ) y`` and ``Nᵀ M z = 0``; ``K₂ = K₁ M K₁``.
    A column costs one (gradient) or two (bi-Laplacian) back-substitutions; columns are
    kept per vertex (bounded memory), so regrouping handles reuses them. The gradient
    kernel's block ``K[H, H]`` needs no column at all when CHOLMOD is installed: sparse
    forward solves along the elimination tree (:mod:`solvers.triangular`), ~10× cheaper.

    Parameters
    ----------
    mesh : Mesh
    kind : {"gradient", "bilaplacian", "bilaplacian_mesh", "bilaplacian_dirichlet"}
        ``"bilaplacian_dirichlet"`` is another name of ``"bilaplacian"`` (scenes use it:
        there an ROI's ``"bilaplacian"`` means ``"bilaplacian_mesh"``, so that fixing
        a group through the ROI changes no result, :mod:`arap_gle.scene.roi`).
        ``"bilaplacian_mesh"`` differs from ``"bilaplacian"`` only on an ROI: the inverse of
        the whole mesh's bi-Laplacian energy restricted to the ROI, ``(L M⁻¹ L)_RR⁻¹``
        (one factorisation of that form per ROI), so that GLE at γ = 0 is
        ``igl.harmonic(..., k=2)`` with the fixed vertices as constraints; on a whole mesh
        it is the bi-Laplacian kernel.
    max_cached_bytes : int
        Memory for kept columns (default 256 MiB).
    roi : ROI, optional
        A region of interest (:class:`~arap_gle.mesh.roi.ROI`): the kernels of the ROI's
        Dirichlet problem, ``K₁ = A_RR⁻¹`` (gradient) and ``K₁ M_RR K₁`` (bi-Laplacian), zero
        outside the ROI, from one factorisation of ``A_RR`` per ROI; returned as a
        :class:`~arap_gle.kernels.roi.RoiKernel` on the mesh's ids. They equal
        ``Σ φφᵀ/μ`` over the ROI's full Dirichlet eigenbasis (μ = λ, λ²). ``K₁`` at
        γ = 0 is hard-constrained Dirichlet (gradient) editing with the fixed vertices as
        constraints; ``K₁ M_RR K₁`` is the inverse of ``A_RR M_RR⁻¹ A_RR``, which is *not*
        the full mesh's bi-Laplacian energy restricted to the ROI (``(L M⁻¹ L)_RR`` adds
        ``A_RB M_BB⁻¹ A_BR``, the Laplacian at the boundary ring; see
        :func:`~arap_gle.methods.linear.naive_laplacian` with ``roi=``, which minimises the
        full mesh's energy).

    Examples
    --------
    GLE with the exact gradient kernel is gradient editing (NOTES.md §2):

    >>> import numpy as np, arap_gle
    >>> mesh = arap_gle.shapes.icosphere(2)
    >>> K = arap_gle.ExactKernel(mesh, "gradient")
    >>> H = np.array([mesh.V[:, 2].argmin(), mesh.V[:, 2].argmax()])
    >>> D = np.array([[0, 0, 0], [0, 0, 0.5]])
    >>> U = arap_gle.gradient_editing(mesh, H, mesh.V[H] + D)
    >>> bool(np.allclose(mesh.V + arap_gle.gle_solve(K, H, D), U))
    True
    >>> B = K.block(H)          # K[H, H], no n x n matrix
    >>> B.shape, bool(np.allclose(B, B.T))
    ((2, 2), True)
    """

    def __new__(cls, mesh=None, *args, roi=None, **kwargs):
        k = roi_kernel(cls, mesh, roi, args, kwargs)
        return k if k is not None else super().__new__(cls)

    def __init__(self, mesh, kind="gradient", max_cached_bytes=2**28, roi=None):
        if kind not in KINDS:
            raise ValueError(f"unknown exact kernel {kind!r}; expected one of "
                             f"{', '.join(map(repr, KINDS))}")
        if kind == "bilaplacian_dirichlet":  # the explicit name of the ROI's K₁ M_RR K₁
            kind = "bilaplacian"
        self.mesh, self.n, self.kind = mesh, mesh.n, kind
        self.solves = True  # apply costs one (two) solves per column
        self.gradient_inverse = kind == "gradient"
        self.solver = poisson_solver(mesh)
        #: the factorisation K inverts directly (block from forward solves), if any
        self._inverse_of = self.solver if kind == "gradient" else None
        if kind == "bilaplacian_mesh":
            form = getattr(mesh, "bilaplacian_form", None)
            if form is None:  # a whole mesh: (L M⁻¹ L)⁺ is the bi-Laplacian kernel
                self.kind = "bilaplacian"
            else:
                self._inverse_of = form_solver(mesh, "bilaplacian", lambda: mesh.bilaplacian_form)
        self._cols: OrderedDict[int, np.ndarray] = OrderedDict()
        self._max_cols = max(16, int(max_cached_bytes // (8 * mesh.n)))
        self.columns_computed = 0  # back-substitution batches are observable in tests
        self.blocks_from_factor = 0  # K[H, H] made by sparse forward solves

    @property
    def null_space(self):
        return self.mesh.null_space

    def apply(self, H, a):
        """``K[:, H] a`` as ``K (Sᵀ a)``: one solve per column of ``a`` (two for the
        bi-Laplacian), O(n) memory, no kernel columns."""
        H = np.asarray(H, dtype=np.int64)
        a = np.asarray(a, dtype=np.float64)
        Y = np.zeros((self.n,) + a.shape[1:])
        np.add.at(Y, H, a)
        return self.apply_full(Y)

    def apply_full(self, Y):
        """``K Y`` for any (n, k) ``Y`` (one or two solves per column)."""
        if self.kind == "bilaplacian_mesh":
            s = self._inverse_of
            return s.solve(s.project_rhs(Y))
        s = self.solver
        Z = s.solve(s.project_rhs(Y))
        if self.kind == "bilaplacian":
            Z = s.solve(s.project_rhs(self.mesh.mass[:, None] * Z))
        return Z

    def block(self, H):
        """``K[H, H]``. Gradient kernel with CHOLMOD: from sparse forward solves
        (:meth:`PoissonSolver.inverse_block`, no column computed); otherwise from the kept
        columns' rows H (no n×l gather)."""
        H = np.asarray(H, dtype=np.int64)
        if self._inverse_of is not None and not self.has_columns(H):
            out = self._inverse_of.inverse_block(H)
            if out is not None:
                self.blocks_from_factor += 1
                return out
        self._ensure(H)
        out = np.stack([self._cols[h][H] for h in H.tolist()], axis=1)
        self._trim(H.size)
        return out

    def _ensure(self, H):
        missing = [h for h in dict.fromkeys(H.tolist()) if h not in self._cols]
        if missing:
            check_memory(40.0 * self.n * len(missing),
                         f"{len(missing)} columns of the exact kernel on {self.n} vertices (n × l)",
                         "fix the vertices that never move through a region of interest (they "
                         "become the boundary, not handles), or use fewer handles")
            Y = np.zeros((self.n, len(missing)))
            Y[missing, np.arange(len(missing))] = 1.0
            Z = np.asfortranarray(self.apply_full(Y))  # contiguous columns to keep
            self.columns_computed += len(missing)
            for i, h in enumerate(missing):
                self._cols[h] = Z[:, i].copy()

    def _trim(self, keep):
        while len(self._cols) > max(self._max_cols, keep):
            self._cols.popitem(last=False)

    def clear_columns(self):
        """Forget every kept column (the next ``columns`` / ``block`` solves afresh)."""
        self._cols.clear()

    def has_columns(self, H) -> bool:
        """Whether ``K[:, H]`` is kept already (no solve needed)."""
        return all(int(h) in self._cols for h in np.asarray(H).ravel())

    def columns(self, H):
        H = np.asarray(H, dtype=np.int64)
        self._ensure(H)
        out = np.empty((self.n, H.size), order="F")
        for i, h in enumerate(H.tolist()):
            out[:, i] = self._cols[h]
            self._cols.move_to_end(h)
        self._trim(H.size)
        return out
