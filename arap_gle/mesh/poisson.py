"""Solves with the singular cotangent stiffness ``A = −L``, factored once per mesh.

``A`` has the component indicators as its null space. One vertex per connected component
is grounded, which makes an SPD system; the solution of
``A z = y`` (``y`` summing to zero over every component) is then made ``M``-orthogonal to
the null space ``N`` (NOTES.md §3). Both the exact GLE kernels and the editor's
reconstruction ``u(R)`` use the same factorisation.

The "mesh" may be any domain with ``n``, ``A``, ``mass`` and ``null_space``: a region of
interest's Dirichlet problem (:class:`~arap_gle.mesh.roi.RoiDomain`) has a positive
definite ``A_RR`` wherever its components touch a fixed vertex, and only its free-floating
components (the columns of its ``null_space``) are grounded.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from solvers.cholesky import cholesky
from solvers.triangular import lower_cholesky

from ..cache import memo
from ..memory import check_memory

__all__ = ["PoissonSolver", "poisson_solver", "form_solver"]


class PoissonSolver:
    """Factorisation of the grounded ``A`` of one mesh (see module docstring), or of another
    form ``matrix`` with the same null space (e.g. an ROI's bi-Laplacian energy).

    Grounding adds ``e_g e_gᵀ`` for one vertex ``g`` of every component instead of removing
    its row and column: ``A + Σ e_g e_gᵀ`` is SPD with the same sparsity, and for a
    right-hand side ``y`` that sums to zero over every component its solution ``z`` has
    ``z_g = Σ y = 0`` and so solves ``A z = y``. No index gathering per solve.
    """

    def __init__(self, mesh, matrix=None):
        self.mesh = mesh
        A = mesh.A if matrix is None else matrix  # any form with the null space of A
        self.N = mesh.null_space
        # the first vertex of every null-space component (for a mesh: of every connected
        # component; for an ROI: of every component that touches no fixed vertex)
        ground = np.argmax(self.N != 0, axis=0) if self.N.shape[1] else np.zeros(0, np.int64)
        self.ground = ground
        G = sp.csc_matrix((np.ones(ground.size), (ground, ground)), shape=(mesh.n, mesh.n))
        self._Q = (A + G).tocsc()
        self.factor = cholesky(self._Q)
        self.MN = mesh.mass[:, None] * self.N
        self._lower = None

    def solve(self, Y, project=True):
        """``z`` with ``A z = Y`` (``Y`` (n,) or (n, k), zero-sum per component) and, when
        ``project``, ``Nᵀ M z = 0`` (otherwise the translation of ``z`` is unspecified)."""
        Z = self.factor(np.asarray(Y, dtype=np.float64))
        if project and self.N.shape[1]:
            Z -= self.N @ (self.MN.T @ Z)
        return Z

    def lower(self):
        """The CHOLMOD lower factor of the grounded ``A`` (:mod:`solvers.triangular`),
        made on first use, or ``None`` when CHOLMOD is not installed."""
        if self._lower is None:
            lc = lower_cholesky(self._Q)
            if lc is None:
                self._lower = False
                return None
            # L^{-1} P M N: the null-space part of every projected unit right-hand side
            z = lc.forward(self.MN) if self.MN.shape[1] else np.zeros((self.mesh.n, 0))
            self._lower = (lc, z)
        return self._lower[0] if self._lower else None

    def inverse_block(self, H):
        """``K[H, H]`` of ``K = (I − N Nᵀ M) A_g^{-1} (I − M N Nᵀ)`` (the exact gradient
        kernel, NOTES.md §3) from sparse forward solves only, or ``None`` without CHOLMOD.

        With ``L Lᵀ = P A_g Pᵀ``, ``Y = L^{-1} P E_H`` (sparse: etree paths) and
        ``z = L^{-1} P M N``: ``K[H, H] = ŶᵀŶ`` with ``Ŷ = Y − z N_Hᵀ``. O(l · path) work
        instead of the l full back-substitutions of ``K[:, H]``.
        """
        if self.lower() is None:
            return None
        lc, z = self._lower
        H = np.asarray(H, dtype=np.int64)
        l = H.size
        # Y has one etree path per handle (12 bytes per entry), Yᵀ Y at most l² entries as a
        # sparse product and the dense l × l results
        check_memory(12.0 * lc.forward_unit_nnz(H) + 12.0 * l * l + 40.0 * l * l,
                     f"K[H, H] for {l} handles on {self.mesh.n} vertices (elimination-tree forward "
                     "solves)",
                     "fix the vertices that never move through a region of interest "
                     "(roi=ROI.complement(mesh, fixed): they become the boundary, not handles), "
                     "use fewer handles, or soft constraints (gamma > 0) on a truncated basis")
        Y = lc.forward_unit(H)
        Gram = (Y.T @ Y).toarray()
        if self.N.shape[1] == 0:
            return 0.5 * (Gram + Gram.T)
        NH = self.N[H]
        Yz = np.asarray(Y.T @ z)
        out = Gram - Yz @ NH.T - NH @ Yz.T + NH @ (z.T @ z) @ NH.T
        return 0.5 * (out + out.T)

    def project_rhs(self, Y):
        """``(I − M N Nᵀ) Y``: removes the part of ``Y`` that ``A`` cannot produce (nothing
        when the null space is empty, e.g. a Dirichlet ROI)."""
        if self.N.shape[1] == 0:
            return Y
        return Y - self.MN @ (self.N.T @ Y)


def poisson_solver(mesh) -> PoissonSolver:
    """The mesh's :class:`PoissonSolver`, made once and kept on the mesh."""
    return memo(mesh, ("poisson_solver",), lambda: PoissonSolver(mesh))


def form_solver(mesh, name, matrix):
    """A :class:`PoissonSolver` of ``matrix`` (a form with the null space of ``mesh.A``),
    made once per (mesh, ``name``) and kept on the mesh."""
    return memo(mesh, ("form_solver", name), lambda: PoissonSolver(mesh, matrix()))
