"""The ARAP energy, its local step and the right-hand side of its global step.

Both energies are sums of terms ``w ‖(u_j − u_k) − R_r (v_j − v_k)‖²`` over a fixed list
of (rotation ``r``, edge ``(j, k)``, weight ``w``):

- ``"spokes"`` (Sorkine & Alexa 2007): for every vertex ``i`` and neighbour ``j``,
  ``r = i``, edge ``(i, j)``, ``w = L_ij`` (cotangent weight, ``igl.cotmatrix``);
- ``"spokes_and_rims"`` (Chao et al. 2010, libigl's default for surfaces): for every
  triangle ``t``, each of its three edges with ``w = ½ cot`` of the opposite angle
  (``igl.cotmatrix_entries``), once for each of the three corners ``r`` of ``t``. It
  needs the cotangent Laplacian: on a mesh with ``laplacian == "intrinsic"`` it is refused
  (:func:`check_rims`).
- ``"elements"`` (libigl's ``ARAP_ENERGY_TYPE_ELEMENTS``, its default for tets), on a
  :class:`~arap_gle.mesh.tetmesh.TetMesh` only: one rotation per tet,
  ``r = t``, each of the tet's edges once with ``w`` its entry of
  ``igl.cotmatrix_entries`` (the six edges of a tet in
  :data:`~arap_gle.mesh.tetmesh.TET_EDGES` order), so that ``Σ_t w = L_jk`` and ``c = 1``.

With the intrinsic Laplacian (``Mesh(..., laplacian="intrinsic")``, the default on meshes
that are not clean) the spokes energy's edges are the intrinsic triangulation's: an edge
``(i, j)`` that the intrinsic Delaunay flips created has the rest vector ``v_i − v_j`` (the
difference of its end points, not its intrinsic length), and every weight is ≥ 0.

Every vertex has one rotation. Written with the covariance scatter matrix ``CSM``
(3n × n, rows ``(a, r)``), the covariance of vertex ``r`` is ``S_r[a, b] =
(CSM U)[(a, r), b] = Σ w e_a e'_b`` (rest edge ``e``, deformed edge ``e'``) and

    E(U, R) = c (tr(UᵀAU) + tr(VᵀAV)) − 2 Σ_r tr(R_r S_r(U)),

with ``c = 2`` (spokes), ``3`` (spokes and rims) or ``1`` (elements), because each edge
term is counted by that many rotations (for elements: rows ``(a, t)``, one rotation per
tet, ``3·m × n``). ``E(·, R)`` is minimised by ``A u = b(R) = CSMᵀ R̃ / c``
(NOTES.md §4: ``b_i = Σ_j ½ w_ij (R_i + R_j)(v_i − v_j)`` for spokes).
"""
from __future__ import annotations

import igl
import numpy as np
import scipy.sparse as sp

from solvers.local_step import LocalStep, LocalStep2, csr_quadratic, csr_quadratic2
from solvers.rotations import closest_rotations

from ..cache import memo
from ..mesh.mesh import frexp_exponent

__all__ = ["ArapEnergy", "PlanarArapEnergy", "arap_energy", "planar_edit", "default_energy", "energy_terms",
           "element_terms", "n_rotations", "check_elements", "covariance_scatter", "ENERGIES", "check_rims"]

ENERGIES = ("spokes", "spokes_and_rims", "elements")


def energy_terms(mesh, energy: str = "spokes_and_rims", faces=None):
    """The terms of the energy (module docstring): ``(r, j, k, w, c)`` with one entry per
    term ``w ‖(u_j − u_k) − R_r (v_j − v_k)‖²`` and the edge multiplicity ``c``.

    ``faces`` (spokes and rims only): the terms of these faces alone (an index array or a
    slice), so that callers can go through a large mesh in chunks."""
    if energy not in ENERGIES:
        raise ValueError(f"unknown ARAP energy {energy!r}; expected one of {ENERGIES}")
    if energy == "spokes":
        if faces is not None:
            raise ValueError("the spokes energy's terms come from L, not from faces")
        L = sp.coo_matrix(mesh.L)
        off = L.row != L.col
        return L.row[off], L.row[off], L.col[off], L.data[off], 2.0
    if energy == "elements":
        return element_terms(mesh, faces)
    check_rims(mesh)
    F = mesh.F if faces is None else mesh.F[faces]
    m = F.shape[0]
    # columns: edges (1,2), (2,0), (0,1); cotangents are scale free: computed from V
    # scaled by a power of two (exact), which libigl's squares cannot overflow
    C = igl.cotmatrix_entries(np.ldexp(mesh.V, -frexp_exponent(mesh.V)), F)
    ej = F[:, [1, 2, 0]]
    ek = F[:, [2, 0, 1]]
    # every (edge, corner) pair of every face: shape (m, 3 edges, 3 corners)
    r = np.broadcast_to(F[:, None, :], (m, 3, 3)).ravel()
    j = np.broadcast_to(ej[:, :, None], (m, 3, 3)).ravel()
    k = np.broadcast_to(ek[:, :, None], (m, 3, 3)).ravel()
    w = np.broadcast_to(C[:, :, None], (m, 3, 3)).ravel()
    return r, j, k, w, 3.0


def element_terms(mesh, elements=None):
    """The terms of the ``"elements"`` energy of a tet mesh (module docstring):
    ``(r, j, k, w, 1.0)`` with ``r`` the tet, one term per edge of every tet; ``elements``
    as ``faces`` of :func:`energy_terms` (``r`` then counts the tets taken)."""
    from ..mesh.tetmesh import TET_EDGES, is_tet_mesh

    check_elements(mesh)
    E, edges = mesh.T, TET_EDGES
    E = E if elements is None else E[elements]
    m, k = E.shape[0], edges.shape[0]
    # cotangent entries computed in a frame scaled by a power of two (exact), scaled back:
    # a tet's weights are lengths
    e = frexp_exponent(mesh.V)
    C = np.ldexp(igl.cotmatrix_entries(np.ldexp(mesh.V, -e), E), e)
    r = np.repeat(np.arange(m, dtype=np.int64), k)
    return r, E[:, edges[:, 0]].ravel(), E[:, edges[:, 1]].ravel(), np.ascontiguousarray(C).ravel(), 1.0


def check_elements(mesh, energy="elements"):
    """``ValueError`` for the ``"elements"`` energy on a mesh that is not a
    :class:`~arap_gle.mesh.tetmesh.TetMesh` (triangle meshes have the spokes energies)."""
    from ..mesh.tetmesh import is_tet_mesh

    if energy == "elements" and not is_tet_mesh(mesh):
        raise ValueError(f"{mesh.name}: the 'elements' ARAP energy (one rotation per tet) needs a "
                         f"tet mesh (TetMesh); for triangle meshes use one of "
                         f"{ENERGIES[:2]}")


def element_coefficients(T, V, r, j, k, w) -> np.ndarray:
    """(m, 4, 3) the coefficient of every corner of every tet in its covariance,
    ``c_ti = Σ_{terms (j, k) of t} w (δ_{T[t,i], j} − δ_{T[t,i], k}) (v_j − v_k)``, so that
    ``S_t = Σ_i c_ti u_{T[t,i]}ᵀ`` (the rows of the covariance scatter matrix of tet ``t``,
    grouped by corner) for the terms ``(r, j, k, w)`` of :func:`element_terms`."""
    m = T.shape[0]
    we = w[:, None] * (V[j] - V[k])
    # the corner of each term's end points: its position in the tet's row
    Tr = T[r]
    slot = np.concatenate([r * 4 + np.argmax(Tr == j[:, None], axis=1),
                           r * 4 + np.argmax(Tr == k[:, None], axis=1)])
    we = np.concatenate([we, -we])
    out = np.stack([np.bincount(slot, weights=we[:, a], minlength=4 * m) for a in range(3)], axis=1)
    return out.reshape(m, 4, 3)


def n_rotations(mesh, energy) -> int:
    """The number of rotations of an energy: one per tet for ``"elements"``, one per vertex
    otherwise."""
    if energy == "elements":
        check_elements(mesh)
        return mesh.T.shape[0]
    return mesh.n


def default_energy(mesh, energy=None) -> str:
    """``energy``, or when it is ``None`` the one used when none is named: spokes and rims
    (Chao et al. 2010, libigl's default for surfaces) on the cotangent Laplacian, spokes on
    the intrinsic one (whose edges need not be the mesh's faces': :func:`check_rims`), so
    that a mesh loaded as it is distributed (the bunny, the teapot) runs with the defaults.

    >>> import arap_gle
    >>> default_energy(arap_gle.shapes.icosphere(1))
    'spokes_and_rims'
    """
    if energy is not None:
        return energy
    from ..mesh.tetmesh import is_tet_mesh
    if is_tet_mesh(mesh):
        return "elements"  # libigl's default for tets (spokes and rims has no tet form)
    return "spokes" if getattr(mesh, "laplacian", "cotan") == "intrinsic" else "spokes_and_rims"


def check_rims(mesh, energy="spokes_and_rims"):
    """:class:`~arap_gle.errors.MeshError` for the spokes-and-rims energy on a mesh whose
    Laplacian is the intrinsic one. That energy is made of the cotangent weights of the
    mesh's own triangles (its global step is ``A u = b`` only for the cotangent ``A``), which
    the intrinsic Delaunay Laplacian does not have (it may flip edges, and zero-area faces
    have no cotangents); the spokes energy is written over ``L``'s edges and runs with
    either Laplacian."""
    from ..errors import MeshError
    from ..mesh.tetmesh import is_tet_mesh

    if energy == "spokes_and_rims" and is_tet_mesh(mesh):
        raise MeshError(f"{mesh.name}: the spokes_and_rims ARAP energy is made of triangles (libigl "
                        "has no tet form either); on a tet mesh use energy='elements' (one rotation "
                        "per tet, the default) or 'spokes'")
    if energy == "spokes_and_rims" and getattr(mesh, "laplacian", "cotan") == "intrinsic":

        raise MeshError(
            f"{mesh.name}: the spokes_and_rims ARAP energy needs the cotangent Laplacian of the "
            "mesh's own triangles, and this mesh uses the intrinsic one"
            f"{'' if mesh.diagnosis.clean else ' (it is not clean: ' + mesh.diagnosis.warning() + ')'}; "
            "use energy='spokes' (over the Laplacian's edges; in a scene [method] energy = \"spokes\"), "
            "or laplacian='cotan' on a mesh with no degenerate face")


def covariance_scatter(r, j, k, w, e, n_rot, n_vert) -> sp.csr_matrix:
    """The covariance scatter matrix (``3·n_rot × n_vert``, rows ``(a, r)``) of the terms
    ``(r, j, k, w)`` with rest edges ``e = v_j − v_k``: ``(CSM U)[(a, r), b] = Σ w e_a e'_b``."""
    rows = (np.arange(3)[:, None] * n_rot + r[None, :]).ravel()
    rows = np.concatenate([rows, rows])
    cols = np.concatenate([np.tile(j, 3), np.tile(k, 3)])
    vals = (w[None, :] * e.T).ravel()
    vals = np.concatenate([vals, -vals])
    return sp.csr_matrix((vals, (rows, cols)), shape=(3 * n_rot, n_vert))


class ArapEnergy:
    """Precomputed ARAP energy of one mesh (see module docstring).

    Parameters
    ----------
    mesh : Mesh
    energy : {"spokes", "spokes_and_rims", "elements"}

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
        r, j, k, w = self._begin(mesh, energy)
        V, n = mesh.V, mesh.n
        #: number of rotations: vertices, or elements for ``"elements"``
        self.n_rot = n_rotations(mesh, energy)
        self._terms = (r, j, k, w)
        if energy == "elements":
            # per tet, the coefficients of its four corners: no covariance scatter matrix
            # (36 entries per tet) on the way (element_coefficients)
            self._CSM = None
            self.local_step = LocalStep.from_elements(mesh.T, element_coefficients(mesh.T, V, r, j, k, w), n)
        else:
            self._CSM = covariance_scatter(r, j, k, w, V[j] - V[k], self.n_rot, n)
            #: the fused local step: covariances + rotations in one pass, b(R) in another
            self.local_step = LocalStep(self._CSM, self.n_rot)
        self._end(mesh)

    def _begin(self, mesh, energy):
        """The checks and energy terms every ARAP energy starts with: ``(r, j, k, w)``."""
        if energy not in ENERGIES:
            raise ValueError(f"unknown ARAP energy {energy!r}; expected one of {ENERGIES}")
        self.mesh, self.energy = mesh, energy
        r, j, k, w, self.c = energy_terms(mesh, energy)
        return r, j, k, w

    def _end(self, mesh):
        """The Laplacian and the rest constant ``c·tr(Vᵀ A V)`` of the energy's value."""
        V = mesh.V
        self.A = mesh.A
        self._A = sp.csr_matrix(self.A)
        self._const = self.c * float(np.sum(V * (self.A @ V)))

    @property
    def CSM(self):
        """(3·n_rot, n) the covariance scatter matrix (module docstring); for the elements
        energy made on first use (the local step does not need it)."""
        if self._CSM is None:
            r, j, k, w = self._terms
            V = self.mesh.V
            self._CSM = covariance_scatter(r, j, k, w, V[j] - V[k], self.n_rot, self.mesh.n)
        return self._CSM

    @CSM.setter
    def CSM(self, value):
        # subclasses with their own scatter (the planar energy's 2 × 2 one) set it
        self._CSM = value

    def covariances(self, U) -> np.ndarray:
        """(3, n_rot, 3) ``S[a, r, b]``: the covariance ``S_r = Σ w e e'ᵀ`` of every rotation
        (a view of the (n_rot, 3, 3) array of the ``S_rᵀ``)."""
        return self.local_step.covariances(U).transpose(2, 0, 1)

    def fit_rotations(self, S) -> np.ndarray:
        """Local step: (n_rot, 3, 3) rotations ``R_r`` maximising ``tr(R_r S_r)``
        (nearest rotation to ``S_rᵀ``; reflections are flipped by the last singular vector)."""
        return closest_rotations(S.transpose(1, 2, 0))

    def local(self, U):
        """``(R, S)``: the optimal rotations for positions ``U`` and the covariances
        (one fused pass, :class:`solvers.local_step.LocalStep`)."""
        R, X = self.local_step.fit(U)
        return R, X.transpose(2, 0, 1)

    def rhs(self, R) -> np.ndarray:
        """(n, 3) ``b(R)``: ``E(·, R)`` is minimised by ``A u = b``."""
        b = self.local_step.rhs(R)
        b /= self.c
        return b

    def value(self, U, R, S=None) -> float:
        """``E(U, R)`` (module docstring); ``S`` = ``covariances(U)`` when already known."""
        if S is None:
            S = self.covariances(U)
        quad = csr_quadratic(self._A, U)
        cross = cross_term(R, S)
        # Not clamped at 0: with negative cotangent weights (obtuse angles) E can be
        # negative, e.g. the spokes energy of the rest knight is -0.29; rounding also
        # leaves about -1e-13 at a rest pose whose true value is 0.
        return self.c * quad + self._const - 2.0 * cross

    def __call__(self, U) -> float:
        """The rotation-free ARAP energy ``min_R E(U, R)`` (``U`` (n, 3), or (n, 2) on a
        planar mesh: z = 0)."""
        U = np.asarray(U, dtype=np.float64)
        if U.ndim == 2 and U.shape[1] == 2:
            U = np.hstack([U, np.zeros((U.shape[0], 1))])
        R, S = self.local(U)
        return self.value(U, R, S)


def cross_term(R, S) -> float:
    """``Σ_r tr(R_r S_r)`` for rotations ``R`` (n, 3, 3) and covariances ``S`` (3, n, 3);
    one contiguous pass when ``S`` is the transposed view :meth:`ArapEnergy.local` returns."""
    X = S.transpose(1, 2, 0)  # X_r = S_rᵀ: tr(R_r S_r) = Σ R_r ∘ X_r
    if X.flags.c_contiguous and R.flags.c_contiguous:
        return float(np.einsum("i,i->", R.reshape(-1), X.reshape(-1)))
    return float(np.einsum("rba,arb->", R, S))


class PlanarArapEnergy(ArapEnergy):
    """The ARAP energy of a planar mesh (``mesh.dim == 2``) with 2 × 2 rotations (libigl's
    ``dim = 2``): the same terms, rest and deformed edges in the plane, ``R_r`` the rotation
    nearest to ``S_rᵀ`` in closed form (:func:`solvers.rotations.closest_rotations_2d`: no
    reflection is ever fitted, as in 3-D a flipped cell would be rotated out of the plane).

    Positions are the mesh's (n, 3) with z = 0 (read in x and y); :meth:`rhs` is (n, 3) with
    a zero z column, so the global step keeps z = 0 exactly. Rotations are (n, 2, 2), the
    covariances (n, 2, 2) ``X_r = S_rᵀ``.

    Examples
    --------
    >>> import numpy as np, arap_gle
    >>> x, y = np.meshgrid(np.linspace(0, 2, 5), np.linspace(0, 1, 3))
    >>> V = np.c_[x.ravel(), y.ravel()]
    >>> F = np.array([[i + 5 * j, i + 1 + 5 * j, i + 6 + 5 * j] for j in range(2) for i in range(4)]
    ...              + [[i + 5 * j, i + 6 + 5 * j, i + 5 + 5 * j] for j in range(2) for i in range(4)])
    >>> E = arap_energy(arap_gle.Mesh(V, F), "spokes", planar=True)
    >>> c, s = np.cos(0.7), np.sin(0.7)
    >>> U = np.c_[V @ np.array([[c, -s], [s, c]]).T, np.zeros(15)]
    >>> bool(abs(E(U)) < 1e-12), bool(E(np.c_[V * [2, 1], np.zeros(15)]) > 0.1)
    (True, True)
    """

    def __init__(self, mesh, energy: str = "spokes_and_rims"):
        r, j, k, w = self._begin(mesh, energy)
        V, n = mesh.V, mesh.n
        e = V[j, :2] - V[k, :2]
        rows = np.concatenate([(np.arange(2)[:, None] * n + r[None, :]).ravel()] * 2)
        cols = np.concatenate([np.tile(j, 2), np.tile(k, 2)])
        vals = (w[None, :] * e.T).ravel()
        self.CSM = sp.csr_matrix((np.concatenate([vals, -vals]), (rows, cols)), shape=(2 * n, n))
        self.local_step = LocalStep2(self.CSM, n)
        self._end(mesh)

    def covariances(self, U) -> np.ndarray:
        """(n, 2, 2) ``X_r = S_rᵀ``."""
        return self.local_step.covariances(U)

    def fit_rotations(self, S) -> np.ndarray:
        """(n, 2, 2) rotations nearest to the ``X_r`` (:meth:`covariances`)."""
        from solvers.rotations import closest_rotations_2d
        return closest_rotations_2d(S)

    def local(self, U):
        """``(R, X)``: 2 × 2 rotations and covariances, one pass."""
        return self.local_step.fit(U)

    #: the dimension of the rotations (the global step solves the x and y columns only)
    dim = 2

    def rhs(self, R) -> np.ndarray:
        """(n, 3) ``b(R)`` with a zero z column."""
        b = np.zeros((self.mesh.n, 3))
        b[:, :2] = self.rhs_plane(R)
        return b

    def rhs_plane(self, R, rows=None, minus=None) -> np.ndarray:
        """(n, 2) the x and y columns of ``b(R)``; with ``rows`` those rows only, less
        ``minus`` (the global step's free rows and its fixed part, one pass)."""
        return self.local_step.rhs(R, rows, 1.0 / self.c, minus)

    def value(self, U, R, S=None) -> float:
        """``E(U, R)`` of the x and y of ``U`` with 2 × 2 ``R`` and ``S`` = :meth:`covariances`
        (computed when ``None``)."""
        if S is None:
            S = self.covariances(U)
        quad = csr_quadratic2(self._A, U)  # z = 0 in a planar edit
        return self.c * quad + self._const - 2.0 * float(np.einsum("rab,rab->", R, S))


def planar_edit(mesh, C, init=None) -> bool:
    """Whether an edit of ``mesh`` with (padded) targets ``C`` (l, 3) and start ``init`` stays in
    the plane, and so runs with 2 × 2 rotations: the mesh is planar (``mesh.dim == 2``), every
    target and the start have z = 0. An out-of-plane edit of a flat n x 3 mesh (a sheet bent
    up) runs in 3-D as before."""
    if getattr(mesh, "dim", 3) != 2:
        return False
    if np.any(np.asarray(C)[:, 2]):
        return False
    if init is None or isinstance(init, str):
        return True
    init = np.asarray(init)
    return init.shape[1] < 3 or not np.any(init[:, 2])


def arap_energy(mesh, energy: str = "spokes_and_rims", planar: bool = False) -> ArapEnergy:
    """The :class:`ArapEnergy` of ``mesh`` (with ``planar``: the :class:`PlanarArapEnergy`,
    2 × 2 rotations), built once per (mesh, energy, planar) and kept."""
    if planar:
        return memo(mesh, ("arap_energy2", energy), lambda: PlanarArapEnergy(mesh, energy))
    return memo(mesh, ("arap_energy", energy), lambda: ArapEnergy(mesh, energy))
