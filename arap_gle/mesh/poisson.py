"""Solves with the singular cotangent stiffness ``A = −L``, factored once per mesh.

``A`` has the component indicators as its null space. One vertex per connected component
is grounded, which makes an SPD system; the solution of
``A z = y`` (``y`` summing to zero over every component) is then made ``M``-orthogonal to
the null space ``N`` (NOTES.md §3). Both the exact GLE kernels and the editor's
reconstruction ``u(R)`` use the same factorisation.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from solvers.cholesky import cholesky
from solvers.triangular import lower_cholesky

from ..cache import memo

__all__ = ["PoissonSolver", "poisson_solver"]


class PoissonSolver:
    """Factorisation of the grounded ``A`` of one mesh (see module docstring).

    Grounding adds ``e_g e_gᵀ`` for one vertex ``g`` of every component instead of removing
    its row and column: ``A + Σ e_g e_gᵀ`` is SPD with the same sparsity, and for a
    right-hand side ``y`` that sums to zero over every component its solution ``z`` has
    ``z_g = Σ y = 0`` and so solves ``A z = y``. No index gathering per solve.
    """

    def __init__(self, mesh):
        self.mesh = mesh
        labels = mesh.component_labels
        _, ground = np.unique(labels, return_index=True)  # first vertex of every component
        self.ground = ground
        G = sp.csc_matrix((np.ones(ground.size), (ground, ground)), shape=(mesh.n, mesh.n))
        self._Q = (mesh.A + G).tocsc()
        self.factor = cholesky(self._Q)
        self.N = mesh.null_space
        self.MN = mesh.mass[:, None] * self.N
        self._lower = None

    def solve(self, Y, project=True):
        """``z`` with ``A z = Y`` (``Y`` (n,) or (n, k), zero-sum per component) and, when
        ``project``, ``Nᵀ M z = 0`` (otherwise the translation of ``z`` is unspecified)."""
        Z = self.factor(np.asarray(Y, dtype=np.float64))
        if project:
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
            self._lower = (lc, lc.forward(self.MN))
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
        Y = lc.forward_unit(H)
        NH = self.N[H]
        Yz = np.asarray(Y.T @ z)
        out = (Y.T @ Y).toarray() - Yz @ NH.T - NH @ Yz.T + NH @ (z.T @ z) @ NH.T
        return 0.5 * (out + out.T)

    def project_rhs(self, Y):
        """``(I − M N Nᵀ) Y``: removes the part of ``Y`` that ``A`` cannot produce."""
        return Y - self.MN @ (self.N.T @ Y)


def poisson_solver(mesh) -> PoissonSolver:
    """The mesh's :class:`PoissonSolver`, made once and kept on the mesh."""
    return memo(mesh, ("poisson_solver",), lambda: PoissonSolver(mesh))
