"""Smoothed rotations: SR-ARAP (Levi & Gotsman 2015, CGAL's ``SRE_ARAP``) and a kernel-smoothed
local step, each wrapping an ARAP energy (:mod:`arap_gle.methods.arap_energy`).

``energy="smoothed"`` adds to the ARAP energy ``E(U, R)`` the rotation-smoothness term

    α · area · Σ_i Σ_{j ∈ N(i)} w_ij ‖R_i − R_j‖²_F,

``w_ij`` the cotangent weights (``L_ij``), ``area`` the mesh's total area (so that α is free of
the mesh's scale) and α ≥ 0 the ``smooth_weight``. For fixed ``R`` it does not depend on
``U``: the global step is ARAP's. The local step minimises over the rotations with the others
fixed one colour class at a time (a greedy colouring of the vertex graph: no two neighbours in
one class), where each ``R_i`` is the rotation nearest to ``X_i + 2α·area Σ_j w_ij R_j``
(``X_i = S_iᵀ`` the ARAP covariance). Every class update minimises the total exactly over its
rotations, so with plain iterations the total never increases (CGAL updates all rotations at
once from the previous ones, which does not guarantee it). The sweeps start from the previous
local step's rotations, kept by the energy object (one object per run). With α = 0 it *is*
the plain energy (the same object, the same numbers).

``energy="kernel_smoothed"`` is the comparison the issue asks for: the ARAP local step's
rotations smoothed by a GLE kernel, ``R ← nearest rotations to K R``, with ``K = (M + t A)⁻¹ M``
(the GLE kernel of penalties ``μ_k = 1 + t λ_k`` on the mesh's eigenbasis, applied by one sparse
solve, ``t = α · area``). It minimises no energy (its traces are the plain ARAP energy).
"""
from __future__ import annotations

import numba
import numpy as np
import scipy.sparse as sp

from solvers.cholesky import cholesky
from solvers.rotations import closest_rotations, closest_rotations_2d

__all__ = ["SMOOTHED", "SmoothedEnergy", "KernelSmoothedEnergy", "smoothed_energy", "greedy_colouring",
           "rotation_jump"]

#: the energies of this module (``energy=`` of :func:`arap_gle.arap` and the editor)
SMOOTHED = ("smoothed", "kernel_smoothed")


@numba.njit(cache=True)
def _greedy(indptr, indices, out):
    n = indptr.size - 1
    mark = np.full(n + 1, -1, np.int64)
    for i in range(n):
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            if j < i:
                mark[out[j]] = i
        c = 0
        while mark[c] == i:
            c += 1
        out[i] = c


def greedy_colouring(W) -> np.ndarray:
    """(n,) a colour per vertex of the graph of the sparse ``W`` (n × n): neighbours differ
    (greedy, in vertex order: at most max degree + 1 colours).

    >>> import scipy.sparse as sp
    >>> greedy_colouring(sp.csr_matrix(np.array([[0, 1, 1], [1, 0, 1], [1, 1, 0.0]]))).tolist()
    [0, 1, 2]
    """
    W = sp.csr_matrix(W)
    out = np.zeros(W.shape[0], np.int64)
    _greedy(W.indptr.astype(np.int64), W.indices.astype(np.int64), out)
    return out


def _area(mesh) -> float:
    return float(np.sum(mesh.mass))


def _weights(mesh) -> sp.csr_matrix:
    """The cotangent weights ``w_ij = L_ij`` off the diagonal (n × n, symmetric)."""
    W = sp.csr_matrix(mesh.L, copy=True)
    W.setdiag(0.0)
    W.eliminate_zeros()
    return W


class SmoothedEnergy:
    """SR-ARAP (module docstring) over a base ARAP energy ``E`` (3-D or planar).

    Parameters
    ----------
    base : ArapEnergy or PlanarArapEnergy
    smooth_weight : float ≥ 0
        α.
    sweeps : int ≥ 1
        Colour-class sweeps per local step.

    Attributes
    ----------
    c : float
        The base energy's edge multiplicity.
    R : ndarray or None
        The rotations of the last local step (where the next one starts).
    """

    def __init__(self, base, smooth_weight: float, sweeps: int = 1):
        self.base, self.mesh, self.c = base, base.mesh, base.c
        self.alpha = float(smooth_weight)
        self.sweeps = int(sweeps)
        self.W = _weights(self.mesh)
        self._deg = np.asarray(self.W.sum(axis=1)).ravel()
        self.coef = self.alpha * _area(self.mesh)
        colours = greedy_colouring(self.W)
        self.classes = [np.flatnonzero(colours == k) for k in range(int(colours.max()) + 1)]
        self._rows = [self.W[idx] for idx in self.classes]
        from .arap_energy import PlanarArapEnergy
        self.planar = isinstance(base, PlanarArapEnergy)
        self.R = None

    def _fit(self, Y):
        return closest_rotations_2d(Y) if Y.shape[1] == 2 else closest_rotations(Y)

    def local(self, U):
        """``(R, X)``: colour-class sweeps from the last rotations (the plain fit the first
        time), ``X`` the ARAP covariances of ``U`` (n, d, d) (as ``base.local``'s, whose
        layout :meth:`value` takes)."""
        R0, S = self.base.local(U)
        # X_r = S_rᵀ: the planar energy's S is (n, 2, 2) X already, the 3-D one's the (3, n, 3) view
        X = S if self.planar else S.transpose(1, 2, 0)
        R = R0 if self.R is None else self.R.copy()
        d = R.shape[1]
        k = 2.0 * self.coef
        for _ in range(self.sweeps):
            for idx, Wi in zip(self.classes, self._rows):
                Y = X[idx] + k * (Wi @ R.reshape(-1, d * d)).reshape(-1, d, d)
                R[idx] = self._fit(Y)
        self.R = R
        return R, S

    def smoothness(self, R) -> float:
        """``α·area Σ_i Σ_j w_ij ‖R_i − R_j‖²``."""
        Rf = R.reshape(R.shape[0], -1)
        s = 2.0 * float(np.sum(self._deg * np.einsum("ij,ij->i", Rf, Rf))) - 2.0 * float(np.sum(Rf * (self.W @ Rf)))
        return self.coef * s

    def rhs(self, R):
        return self.base.rhs(R)

    def value(self, U, R, S=None) -> float:
        """The total: ``E(U, R)`` plus the smoothness of ``R``."""
        return self.base.value(U, R, S) + self.smoothness(R)

    def __call__(self, U) -> float:
        R, S = self.local(U)
        return self.value(U, R, S)


class KernelSmoothedEnergy:
    """The ARAP energy whose local step's rotations are smoothed by the kernel
    ``(M + tA)⁻¹ M`` and projected back to rotations (module docstring). :meth:`value` is the
    base energy."""

    def __init__(self, base, smooth_weight: float):
        self.base, self.mesh, self.c = base, base.mesh, base.c
        mesh = self.mesh
        self.t = float(smooth_weight) * _area(mesh)
        self._m = mesh.mass
        self._fac = cholesky((sp.diags(mesh.mass) + self.t * mesh.A).tocsc())

    def local(self, U):
        R, S = self.base.local(U)
        d = R.shape[1]
        Rs = self._fac(self._m[:, None] * R.reshape(-1, d * d)).reshape(-1, d, d)
        return (closest_rotations_2d(Rs) if d == 2 else closest_rotations(Rs)), S

    def rhs(self, R):
        return self.base.rhs(R)

    def value(self, U, R, S=None) -> float:
        return self.base.value(U, R, S)

    def __call__(self, U) -> float:
        return self.base(U)


def smoothed_energy(base, energy: str, smooth_weight: float):
    """The energy of a run: ``base`` itself when ``smooth_weight`` is 0, else a fresh
    :class:`SmoothedEnergy` (``"smoothed"``) or :class:`KernelSmoothedEnergy`
    (``"kernel_smoothed"``)."""
    from ..validate import check_choice, check_number
    check_choice(energy, SMOOTHED, "energy")
    w = check_number(smooth_weight, "smooth_weight", lo=0)
    if w == 0:
        return base
    if getattr(base, "n_rot", base.mesh.n) != base.mesh.n:
        from ..errors import MeshError
        # the smoothness term couples neighbouring vertices' rotations; the elements energy
        # has one rotation per element (a tet mesh), which it does not define
        raise MeshError(f"energy={energy!r} smooths one rotation per vertex; {base.mesh.name} has "
                        f"{base.n_rot} rotations (one per element): use energy='spokes' with it")
    return SmoothedEnergy(base, w) if energy == "smoothed" else KernelSmoothedEnergy(base, w)


def rotation_jump(mesh, R) -> np.ndarray:
    """(e,) ``‖R_i − R_j‖_F`` over the mesh's edges ``(i, j)``: how much the rotation field
    jumps between neighbours (a kink at a point handle shows as a few large jumps)."""
    E = sp.triu(sp.coo_matrix(_weights(mesh)), k=1)
    Rf = R.reshape(R.shape[0], -1)
    return np.linalg.norm(Rf[E.row] - Rf[E.col], axis=1)
