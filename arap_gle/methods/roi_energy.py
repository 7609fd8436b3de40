"""The ARAP energy of an edit confined to a region of interest, at the cost of the ROI.

With ``R`` the ROI, ``B`` its boundary (the fixed vertices adjacent to it) and every
vertex outside ``R`` at rest, classic ARAP with the fixed vertices as hard constraints
needs per iteration only

- the rotations of ``R ∪ B`` with their complete covariances: every term of every face
  around them (for the spokes energy, every edge at them, with the mesh's own ``L``);
- ``b(R)`` for the rows of ``R``: a vertex of ``R`` only meets rotations of the corners of
  its faces, which lie in ``R ∪ B``;
- the Dirichlet global step ``A_RR u_R = b_R − A_{R,fixed} V_fixed``.

A rotation outside ``R ∪ B`` sees only vertices at rest, so its energy term is a constant:
the rest energy of every rotation is computed once per mesh (:func:`rest_rotation_energies`,
in chunks of faces, so that the 655k-vertex icosphere fits) and summed outside ``R ∪ B``; with it
:meth:`RoiArapEnergy.value` is the whole mesh's ARAP energy (:class:`ArapEnergy`), not only
the ROI's part. Everything per iteration is of the size of ``R ∪ B`` and the ring of
vertices their faces touch ("the sub-mesh"); the iterate is the ROI's positions (|R| × 3).

On a planar mesh an in-plane edit (:func:`~arap_gle.methods.arap_energy.planar_edit`) takes
:class:`PlanarRoiArapEnergy`: the same terms with 2 × 2 rotations (libigl's ``dim = 2``), as
:class:`~arap_gle.methods.arap_energy.PlanarArapEnergy` on the whole mesh.
"""
from __future__ import annotations

import igl
import numpy as np
import scipy.sparse as sp

from solvers.local_step import LocalStep, LocalStep2, csr_quadratic, csr_quadratic2
from solvers.rotations import closest_rotations, closest_rotations_2d

from ..cache import memo
from ..mesh.tetmesh import is_tet_mesh
from .arap_energy import ENERGIES, check_elements, check_rims, covariance_scatter, cross_term, energy_terms

__all__ = ["RoiArapEnergy", "PlanarRoiArapEnergy", "roi_arap_energy", "rest_rotation_energies"]

#: faces per chunk of the once-per-ROI constant (bounds its temporary memory)
CHUNK_FACES = 200_000


class RoiArapEnergy:
    """The ARAP energy of an edit on an ROI (module docstring), with the interface of
    :class:`~arap_gle.methods.arap_energy.ArapEnergy` on the ROI's positions ``x`` (|R| × 3,
    local ids):

    - ``local(x)`` → ``(R, S)``: rotations and covariances of ``R ∪ B``;
    - ``rhs(R)`` → (|R|, 3) the right-hand side of the Dirichlet global step,
      ``b_R − A_{R,fixed} V_fixed``: ``E(·, R)`` over the ROI is minimised by
      ``A_RR x = rhs(R)``;
    - ``value(x, R, S)`` → the whole mesh's energy ``E(U, R)`` with ``U`` = ``x`` on the ROI
      and the rest pose elsewhere (the rotations outside ``R ∪ B`` fitted at rest);
    - ``c``: the edge multiplicity (2 spokes, 3 spokes and rims, 1 elements), as for the
      whole mesh.

    On a :class:`~arap_gle.mesh.tetmesh.TetMesh`: ``"spokes"`` as above, ``"elements"``
    with one rotation per tet that has a corner in the ROI (:attr:`elements`; every other
    tet's term is constant).

    Parameters
    ----------
    roi : ROI
    energy : {"spokes", "spokes_and_rims", "elements"}
    """

    #: the dimension of the rotations (2: :class:`PlanarRoiArapEnergy`)
    dim = 3

    def __init__(self, roi, energy: str = "spokes_and_rims"):
        if energy not in ENERGIES:
            raise ValueError(f"unknown ARAP energy {energy!r}; expected one of {ENERGIES}")
        mesh = roi.mesh
        self.roi, self.mesh, self.energy = roi, mesh, energy
        R, B = roi.vertices, roi.boundary
        n = mesh.n
        inRB = np.zeros(n, bool)
        inRB[R] = True
        inRB[B] = True
        used = np.zeros(n, bool)
        tets = is_tet_mesh(mesh)
        if energy == "elements":
            # one rotation per tet with a corner in R (the others see only vertices at rest);
            # their corners are in R ∪ B
            check_elements(mesh)
            inR = np.zeros(n, bool)
            inR[R] = True
            faces = np.flatnonzero(inR[mesh.T].any(axis=1))
            used[mesh.T[faces]] = True
        elif not tets:
            faces = np.flatnonzero(inRB[mesh.F].any(axis=1))
            used[mesh.F[faces]] = True
        else:
            check_rims(mesh, energy)  # spokes and rims has no tet form
        if energy == "spokes":
            # the Laplacian's neighbours too: with the intrinsic one, edges that are no face's
            used[sp.csc_matrix(mesh.L)[:, np.flatnonzero(inRB)].indices] = True
        outer = np.flatnonzero(used & ~inRB)
        #: sub-mesh vertex ids in mesh ids: R (the ROI's local order), B, the outer ring
        self.order = np.concatenate([R, B, outer])
        pos = np.full(n, -1, np.int64)
        pos[self.order] = np.arange(self.order.size)
        self.nR, self.nRB, self.nS = R.size, R.size + B.size, self.order.size
        V = mesh.V
        if energy == "spokes":
            # the edges at every vertex of R ∪ B, with the mesh's own weights
            RB = np.concatenate([R, B])
            C = sp.coo_matrix(mesh.L[:, RB])  # L symmetric: column r = row r
            off = C.row != RB[C.col]
            r, k, w = RB[C.col[off]], C.row[off], C.data[off]
            j = r
            self.c = 2.0
        elif energy == "elements":
            r, j, k, w, self.c = energy_terms(mesh, energy, faces=faces)  # r: 0..len(faces)-1
        else:
            r, j, k, w, self.c = energy_terms(mesh, energy, faces=faces)
            keep = inRB[r]
            r, j, k, w = r[keep], j[keep], k[keep], w[keep]
        if energy == "elements":
            #: the tets whose rotations are fitted (mesh tet ids), one rotation each
            self.elements = faces
            self.n_rot = faces.size
        else:
            self.n_rot = self.nRB
            r = pos[r]
        j, k = pos[j], pos[k]
        e = V[self.order[j]] - V[self.order[k]]
        if self.dim == 2:
            # rows (a, r) for a in {x, y} only: the planar scatter of PlanarArapEnergy
            rows = np.concatenate([(np.arange(2)[:, None] * self.n_rot + r[None, :]).ravel()] * 2)
            vals = (w[None, :] * e[:, :2].T).ravel()
            self.CSM = sp.csr_matrix((np.concatenate([vals, -vals]),
                                      (rows, np.concatenate([np.tile(j, 2), np.tile(k, 2)]))),
                                     shape=(2 * self.n_rot, self.nS))
            self.local_step = LocalStep2(self.CSM, self.n_rot)
            self._rhs_rows = np.arange(self.nR, dtype=np.int64)
        else:
            self.CSM = covariance_scatter(r, j, k, w, e, self.n_rot, self.nS)
            # fused local step; b(R) is needed on the ROI's rows only
            self.local_step = LocalStep(self.CSM, self.n_rot, rhs_rows=self.nR)
        # Σ w ‖u_j − u_k‖² over the terms of R ∪ B: every other term sees only vertices at rest,
        # so this is c·(xᵀ A_RR x + 2 xᵀ A_{R,fixed} V_fixed) plus a constant, fixed by its value
        # at rest (Σ w ‖e‖² over these terms)
        self._A = sp.csr_matrix(roi.domain.A)
        #: A_{R,fixed} V_fixed: the fixed vertices' part of the Dirichlet problem
        self.fixed_rhs = roi.domain.fixed_values
        rest_terms = float(np.sum(w * np.einsum("ij,ij->i", e, e)))
        VR = V[R]
        self._quad0 = rest_terms - self._quad(VR)
        #: the energy of every rotation outside R ∪ B (all its vertices at rest): a constant
        rest = rest_rotation_energies(mesh, energy, planar=self.dim == 2)
        if energy == "elements":
            inside = np.zeros(rest.size, bool)
            inside[faces] = True
        else:
            inside = inRB
        self.outside = float(rest[~inside].sum())
        self._const = rest_terms + self._quad0 + self.outside
        self._U = np.array(V[self.order], dtype=np.float64)  # sub-mesh positions, fixed at rest

    # ------------------------------------------------------------------ steps
    def positions(self, x) -> np.ndarray:
        """(nS, 3) sub-mesh positions: ``x`` on the ROI, the rest pose on the others."""
        U = self._U.copy()
        U[:self.nR] = x
        return U

    def covariances(self, x) -> np.ndarray:
        """(3, |R ∪ B|, 3) ``S[a, r, b]`` of every rotation of ``R ∪ B`` (a transposed view)."""
        return self.local_step.covariances(self.positions(x)).transpose(2, 0, 1)

    def fit_rotations(self, S) -> np.ndarray:
        return closest_rotations(S.transpose(1, 2, 0))

    def local(self, x):
        """``(R, S)``: the optimal rotations of ``R ∪ B`` for ROI positions ``x``."""
        R, X = self.local_step.fit(self.positions(x))
        return R, X.transpose(2, 0, 1)

    def rhs(self, R) -> np.ndarray:
        """(|R|, 3) ``b_R(R) − A_{R,fixed} V_fixed`` (class docstring)."""
        b = self.local_step.rhs(R)
        b /= self.c
        b -= self.fixed_rhs
        return b

    def _quad(self, x) -> float:
        """``c (tr(xᵀ A_RR x) + 2 tr(xᵀ A_{R,fixed} V_fixed))``."""
        return self.c * (csr_quadratic(self._A, x) + 2.0 * float(np.sum(x * self.fixed_rhs)))

    def value(self, x, R, S=None) -> float:
        """The whole mesh's ``E(U, R)`` (class docstring)."""
        if S is None:
            S = self.covariances(x)
        cross = cross_term(R, S)
        return self._quad(x) + self._const - 2.0 * cross

    def __call__(self, x) -> float:
        """The rotation-free energy ``min_R E(U, R)``."""
        R, S = self.local(x)
        return self.value(x, R, S)

    def expand(self, x) -> np.ndarray:
        """(n, 3) the whole mesh's positions: ``x`` on the ROI, the rest pose elsewhere."""
        return self.roi.expand(x)


class PlanarRoiArapEnergy(RoiArapEnergy):
    """:class:`RoiArapEnergy` of an in-plane edit of a planar mesh (``mesh.dim == 2``): 2 × 2
    rotations (:func:`solvers.rotations.closest_rotations_2d`, never a reflection), the
    positions the ROI's (|R| × 3) with z = 0, read in x and y; :meth:`rhs` has a zero z
    column, so the global step keeps z = 0. With the ROI the whole mesh it is
    :class:`~arap_gle.methods.arap_energy.PlanarArapEnergy`.

    Examples
    --------
    >>> import numpy as np, arap_gle
    >>> from arap_gle.mesh.planar import rectangle
    >>> m = rectangle((2.0, 1.0), (8, 4))
    >>> roi = arap_gle.ROI(m, np.flatnonzero(m.V[:, 0] > 0.6))
    >>> E = roi_arap_energy(roi, "spokes", planar=True)
    >>> c, s = np.cos(0.5), np.sin(0.5)
    >>> x = m.V[roi.vertices] @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T
    >>> bool(abs(E(m.V[roi.vertices])) < 1e-12), bool(E(x) > 0.1)
    (True, True)
    """

    dim = 2

    def covariances(self, x) -> np.ndarray:
        """(|R ∪ B|, 2, 2) ``X_r = S_rᵀ``."""
        return self.local_step.covariances(self.positions(x))

    def fit_rotations(self, S) -> np.ndarray:
        return closest_rotations_2d(S)

    def local(self, x):
        """``(R, X)``: 2 × 2 rotations and covariances of ``R ∪ B``, one pass."""
        return self.local_step.fit(self.positions(x))

    def rhs(self, R) -> np.ndarray:
        """(|R|, 3) the right-hand side (class docstring of :class:`RoiArapEnergy`), z = 0."""
        b = np.zeros((self.nR, 3))
        b[:, :2] = self.rhs_plane(R)
        return b

    def rhs_plane(self, R, rows=None, minus=None) -> np.ndarray:
        """(|R|, 2) its x and y columns; with ``rows`` (the ROI's local ids) those rows only,
        less ``minus`` (the global step's free rows and its handles' part)."""
        rows = self._rhs_rows if rows is None else np.asarray(rows, dtype=np.int64)
        sub = self.fixed_rhs[rows, :2]
        if minus is not None:
            sub = sub + minus
        return self.local_step.rhs(R, rows, 1.0 / self.c, sub)

    def _quad(self, x) -> float:
        return self.c * (csr_quadratic2(self._A, x) + 2.0 * float(np.sum(x[:, :2] * self.fixed_rhs[:, :2])))

    def value(self, x, R, S=None) -> float:
        """The whole mesh's ``E(U, R)`` with 2 × 2 ``R`` and ``S`` = :meth:`covariances`."""
        if S is None:
            S = self.covariances(x)
        return self._quad(x) + self._const - 2.0 * float(np.einsum("rab,rab->", R, S))


def rest_rotation_energies(mesh, energy: str = "spokes_and_rims", planar: bool = False) -> np.ndarray:
    """(n,) ``min_R Σ_{terms of r} w ‖e − R e‖²`` of every rotation ``r`` at the rest pose,
    made once per (mesh, energy) and kept on the mesh (like its operators); with ``planar``
    over 2 × 2 rotations (a planar mesh: a 3-D rotation by π about an in-plane axis would
    reflect the cell in the plane, which the planar energy does not allow).

    A rotation whose terms all have ``w ≥ 0`` has a symmetric positive semi-definite
    covariance ``Σ w e eᵀ``: its nearest rotation is the identity and its term is 0. Only
    rotations with a negative cotangent weight (an obtuse angle) can contribute, so only they
    are fitted; the faces are scanned in chunks for them (bounded memory at any size)."""
    if planar:
        return memo(mesh, ("rest_rotation_energies2", energy), lambda: _rest_energies(mesh, energy, True))
    return memo(mesh, ("rest_rotation_energies", energy), lambda: _rest_energies(mesh, energy))


def _rest_energies(mesh, energy, planar=False):
    n = mesh.n
    V = mesh.V
    out = np.zeros(n)
    cand = np.zeros(n, bool)
    if energy == "spokes":
        L = sp.coo_matrix(mesh.L)
        neg = (L.data < 0) & (L.row != L.col)
        cand[L.row[neg]] = True
    elif energy == "elements":
        return _rest_element_energies(mesh)
    else:
        F = mesh.F
        for c0 in range(0, mesh.m, CHUNK_FACES):
            f = F[c0:c0 + CHUNK_FACES]
            bad = (igl.cotmatrix_entries(V, f) < 0).any(axis=1)
            cand[f[bad].ravel()] = True
    rot = np.flatnonzero(cand)
    if rot.size == 0:
        return out
    pos = np.full(n, -1, np.int64)
    pos[rot] = np.arange(rot.size)
    if energy == "spokes":
        C = sp.coo_matrix(mesh.L[:, rot])  # L symmetric: column r holds the terms of rotation r
        off = C.row != rot[C.col]
        r, j, k, w = rot[C.col[off]], rot[C.col[off]], C.row[off], C.data[off]
    else:
        faces = np.flatnonzero(cand[mesh.F].any(axis=1))
        r, j, k, w, _ = energy_terms(mesh, energy, faces=faces)
        keep = cand[r]
        r, j, k, w = r[keep], j[keep], k[keep], w[keep]
    e = V[j] - V[k]
    p = pos[r]
    m = rot.size
    sq = np.bincount(p, weights=w * np.einsum("ij,ij->i", e, e), minlength=m)
    Sr = np.empty((m, 3, 3))                                  # [r, a, b] = Σ w e_a e_b
    for a in range(3):
        for b in range(3):
            Sr[:, a, b] = np.bincount(p, weights=w * e[:, a] * e[:, b], minlength=m)
    if planar:
        Sr = np.ascontiguousarray(Sr[:, :2, :2])
        Rm = closest_rotations_2d(np.ascontiguousarray(Sr.transpose(0, 2, 1)))
    else:
        Rm = closest_rotations(np.ascontiguousarray(Sr.transpose(0, 2, 1)))  # nearest to S_rᵀ
    cross = np.einsum("rba,rab->r", Rm, Sr)
    out[rot] = 2.0 * sq - 2.0 * cross
    return out


def _rest_element_energies(mesh):
    """(m,) the rest energy of every tet's rotation (the elements energy): nonzero only for
    tets with a negative cotangent weight (the others' covariances are positive
    semi-definite, their nearest rotation the identity), which alone are fitted."""
    out = np.zeros(mesh.T.shape[0])
    for c0 in range(0, mesh.T.shape[0], CHUNK_FACES):
        t = np.arange(c0, min(c0 + CHUNK_FACES, mesh.T.shape[0]))
        r, j, k, w, _ = energy_terms(mesh, "elements", faces=t)
        bad = np.flatnonzero(np.bincount(r, weights=(w < 0), minlength=t.size) > 0)
        if not bad.size:
            continue
        keep = np.isin(r, bad)
        r, j, k, w = r[keep], j[keep], k[keep], w[keep]
        p = np.searchsorted(bad, r)
        e = mesh.V[j] - mesh.V[k]
        sq = np.bincount(p, weights=w * np.einsum("ij,ij->i", e, e), minlength=bad.size)
        Sr = np.einsum("i,ia,ib->iab", w, e, e)
        S = np.zeros((bad.size, 3, 3))
        np.add.at(S, p, Sr)
        Rm = closest_rotations(np.ascontiguousarray(S.transpose(0, 2, 1)))
        out[t[bad]] = 2.0 * sq - 2.0 * np.einsum("rba,rab->r", Rm, S)  # Σ w ‖e − R e‖²
    return out


def roi_arap_energy(roi, energy: str = "spokes_and_rims", planar: bool = False) -> RoiArapEnergy:
    """The :class:`RoiArapEnergy` of ``roi`` (with ``planar``: the :class:`PlanarRoiArapEnergy`,
    2 × 2 rotations, for an in-plane edit of a planar mesh), built once per (ROI, energy,
    planar) and kept on the ROI's domain."""
    if planar:
        return memo(roi.domain, ("arap_energy2", energy), lambda: PlanarRoiArapEnergy(roi, energy))
    return memo(roi.domain, ("arap_energy", energy), lambda: RoiArapEnergy(roi, energy))
