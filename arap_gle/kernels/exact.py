"""The exact, untruncated gradient and bi-Laplacian kernels by sparse solves (NOTES.md §3)."""
from __future__ import annotations

from collections import OrderedDict

import numpy as np

from ..mesh.poisson import poisson_solver
from .protocol import Kernel

__all__ = ["ExactKernel"]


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
    kind : {"gradient", "bilaplacian"}
    max_cached_bytes : int
        Memory for kept columns (default 256 MiB).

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

    def __init__(self, mesh, kind="gradient", max_cached_bytes=2**28):
        if kind not in ("gradient", "bilaplacian"):
            raise ValueError(f"unknown exact kernel {kind!r}; expected 'gradient' or 'bilaplacian'")
        self.mesh, self.n, self.kind = mesh, mesh.n, kind
        self.solves = True  # apply costs one (two) solves per column
        self.gradient_inverse = kind == "gradient"
        self.solver = poisson_solver(mesh)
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
        if self.kind == "gradient" and not self.has_columns(H):
            out = self.solver.inverse_block(H)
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
