"""The ARAP energy, its local step and the right-hand side of its global step.

Both energies are sums of terms ``w ‖(u_j − u_k) − R_r (v_j − v_k)‖²`` over a fixed list
of (rotation ``r``, edge ``(j, k)``, weight ``w``):

- ``"spokes"`` (Sorkine & Alexa 2007): for every vertex ``i`` and neighbour ``j``,
  ``r = i``, edge ``(i, j)``, ``w = L_ij`` (cotangent weight, ``igl.cotmatrix``);
- ``"spokes_and_rims"`` (Chao et al. 2010, libigl's default for surfaces): for every
  triangle ``t``, each of its three edges with ``w = ½ cot`` of the opposite angle
  (``igl.cotmatrix_entries``), once for each of the three corners ``r`` of ``t``.

Every vertex has one rotation. Written with the covariance scatter matrix ``CSM``
(3n × n, rows ``(a, r)``), the covariance of vertex ``r`` is ``S_r[a, b] =
(CSM U)[(a, r), b] = Σ w e_a e'_b`` (rest edge ``e``, deformed edge ``e'``) and

    E(U, R) = c (tr(UᵀAU) + tr(VᵀAV)) − 2 Σ_r tr(R_r S_r(U)),

with ``c = 2`` (spokes) or ``3`` (spokes and rims), because each edge term is counted by
that many rotations. ``E(·, R)`` is minimised by ``A u = b(R) = CSMᵀ R̃ / c``
(NOTES.md §4: ``b_i = Σ_j ½ w_ij (R_i + R_j)(v_i − v_j)`` for spokes).
"""
from __future__ import annotations

import igl
import numpy as np
import scipy.sparse as sp

from solvers.rotations import closest_rotations

from ..cache import memo
from ..mesh.mesh import frexp_exponent

__all__ = ["ArapEnergy", "arap_energy", "ENERGIES"]

ENERGIES = ("spokes", "spokes_and_rims")


class ArapEnergy:
    """Precomputed ARAP energy of one mesh (see module docstring).

    Parameters
    ----------
    mesh : Mesh
    energy : {"spokes", "spokes_and_rims"}

    Examples
    --------
    Zero for the rest pose and for any rigid motion of it, positive for a stretch:

    >>> import numpy as np, arap_gle
    >>> mesh = arap_gle.shapes.icosphere(2)
    >>> E = arap_gle.arap_energy(mesh, "spokes_and_rims")
    >>> R = arap_gle.scene.rotation_matrix([1, 2, 3], 40)
    >>> bool(abs(E(mesh.V @ R.T + [1, 0, 0])) < 1e-12), bool(E(mesh.V * [2, 1, 1]) > 1)
    (True, True)
    """

    def __init__(self, mesh, energy: str = "spokes_and_rims"):
        if energy not in ENERGIES:
            raise ValueError(f"unknown ARAP energy {energy!r}; expected one of {ENERGIES}")
        self.mesh, self.energy = mesh, energy
        V, F, n = mesh.V, mesh.F, mesh.n
        if energy == "spokes":
            L = sp.coo_matrix(mesh.L)
            off = L.row != L.col
            r, j, k, w = L.row[off], L.row[off], L.col[off], L.data[off]
            self.c = 2.0
        else:
            # columns: edges (1,2), (2,0), (0,1); cotangents are scale free: computed from V
            # scaled by a power of two (exact), which libigl's squares cannot overflow
            C = igl.cotmatrix_entries(np.ldexp(V, -frexp_exponent(V)), F)
            ej = F[:, [1, 2, 0]]
            ek = F[:, [2, 0, 1]]
            # every (edge, corner) pair of every face: shape (m, 3 edges, 3 corners)
            r = np.broadcast_to(F[:, None, :], (mesh.m, 3, 3)).ravel()
            j = np.broadcast_to(ej[:, :, None], (mesh.m, 3, 3)).ravel()
            k = np.broadcast_to(ek[:, :, None], (mesh.m, 3, 3)).ravel()
            w = np.broadcast_to(C[:, :, None], (mesh.m, 3, 3)).ravel()
            self.c = 3.0
        e = V[j] - V[k]
        rows = (np.arange(3)[:, None] * n + r[None, :]).ravel()
        rows = np.concatenate([rows, rows])
        cols = np.concatenate([np.tile(j, 3), np.tile(k, 3)])
        vals = (w[None, :] * e.T).ravel()
        vals = np.concatenate([vals, -vals])
        self.CSM = sp.csr_matrix((vals, (rows, cols)), shape=(3 * n, n))
        self.CSMt = self.CSM.T.tocsr()
        self.A = mesh.A
        self._const = self.c * float(np.sum(V * (self.A @ V)))

    def covariances(self, U) -> np.ndarray:
        """(3, n, 3) ``S[a, r, b]``: the covariance ``S_r = Σ w e e'ᵀ`` of every vertex."""
        return (self.CSM @ U).reshape(3, self.mesh.n, 3)

    def fit_rotations(self, S) -> np.ndarray:
        """Local step: (n, 3, 3) rotations ``R_r`` maximising ``tr(R_r S_r)``
        (nearest rotation to ``S_rᵀ``; reflections are flipped by the last singular vector)."""
        return closest_rotations(S.transpose(1, 2, 0))

    def local(self, U):
        """``(R, S)``: the optimal rotations for positions ``U`` and the covariances."""
        S = self.covariances(U)
        return self.fit_rotations(S), S

    def rhs(self, R) -> np.ndarray:
        """(n, 3) ``b(R)``: ``E(·, R)`` is minimised by ``A u = b``."""
        Rt = np.ascontiguousarray(R.transpose(2, 0, 1)).reshape(3 * self.mesh.n, 3)
        return (self.CSMt @ Rt) / self.c

    def value(self, U, R, S=None) -> float:
        """``E(U, R)`` (module docstring); ``S`` = ``covariances(U)`` when already known."""
        if S is None:
            S = self.covariances(U)
        quad = float(np.sum(U * (self.A @ U)))
        cross = float(np.einsum("rba,arb->", R, S))
        # Not clamped at 0: with negative cotangent weights (obtuse angles) E can be
        # negative, e.g. the spokes energy of the rest knight is -0.29; rounding also
        # leaves about -1e-13 at a rest pose whose true value is 0.
        return self.c * quad + self._const - 2.0 * cross

    def __call__(self, U) -> float:
        """The rotation-free ARAP energy ``min_R E(U, R)``."""
        R, S = self.local(U)
        return self.value(U, R, S)


def arap_energy(mesh, energy: str = "spokes_and_rims") -> ArapEnergy:
    """The :class:`ArapEnergy` of ``mesh``, built once per (mesh, energy) and kept."""
    return memo(mesh, ("arap_energy", energy), lambda: ArapEnergy(mesh, energy))
