"""Solves with the singular cotangent stiffness ``A = −L``, factored once per mesh.

``A`` has the component indicators as its null space. One vertex per connected component
is grounded (its row and column removed) and the rest is an SPD system; the solution of
``A z = y`` (``y`` summing to zero over every component) is then made ``M``-orthogonal to
the null space ``N`` (NOTES.md §3). Both the exact GLE kernels and the editor's
reconstruction ``u(R)`` use the same factorisation.
"""
from __future__ import annotations

import numpy as np

from solvers.cholesky import cholesky

from .cache import memo

__all__ = ["PoissonSolver", "poisson_solver"]


class PoissonSolver:
    """Factorisation of the grounded ``A`` of one mesh (see module docstring)."""

    def __init__(self, mesh):
        self.mesh = mesh
        labels = mesh.component_labels
        # the first vertex of every component is grounded
        _, ground = np.unique(labels, return_index=True)
        self.ground = ground
        keep = np.ones(mesh.n, bool)
        keep[ground] = False
        self.keep = np.flatnonzero(keep)
        A = mesh.A
        self.factor = cholesky(A[self.keep][:, self.keep])
        self.N = mesh.null_space
        self.MN = mesh.mass[:, None] * self.N

    def solve(self, Y, project=True):
        """``z`` with ``A z = Y`` (``Y`` (n,) or (n, k), zero-sum per component) and, when
        ``project``, ``Nᵀ M z = 0``; otherwise ``z`` is zero at the grounded vertices."""
        Y = np.asarray(Y, dtype=np.float64)
        Z = np.zeros_like(Y)
        Z[self.keep] = self.factor(Y[self.keep])
        if project:
            Z -= self.N @ (self.MN.T @ Z)
        return Z

    def project_rhs(self, Y):
        """``(I − M N Nᵀ) Y``: removes the part of ``Y`` that ``A`` cannot produce."""
        return Y - self.MN @ (self.N.T @ Y)


def poisson_solver(mesh) -> PoissonSolver:
    """The mesh's :class:`PoissonSolver`, made once and kept on the mesh."""
    return memo(mesh, ("poisson_solver",), lambda: PoissonSolver(mesh))
