"""Tetrahedral meshes: validation, the volumetric cotangent Laplacian and mass, the boundary
surface, and generated test solids.

A :class:`TetMesh` serves the same operator interface as the triangle
:class:`~arap_gle.mesh.mesh.Mesh` (``n``, ``V``, ``L``, ``A = −L``, ``M``, ``mass``,
``null_space``, components, ``free_vertices``, ``cache``), so every method that needs only
the operators — linear editing, the exact and spectral kernels, GLE, the Poisson
factorisation, the editor, classic ARAP with the ``"spokes"`` energy — runs on it unchanged.
What is made of triangles (``mesh.F``) is not there: reaching a triangle-only path with a
tet mesh is a :class:`~arap_gle.errors.MeshError` saying so, never a result computed on the
boundary surface. The boundary surface itself is :attr:`TetMesh.boundary_faces` (for
rendering and picking).

The operators are libigl's, bit for bit: ``L = igl.cotmatrix(V, T)`` (``L_ij = Σ_t
(1/6) l_kl cot θ_kl`` over the tets with edge ``ij``, ``θ_kl`` the dihedral angle at the
opposite edge ``kl``) and ``M = igl.massmatrix(V, T)`` (barycentric: a quarter of every
incident tet's volume).
"""
from __future__ import annotations

import hashlib
import itertools
from functools import cached_property

import igl
import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from ..errors import MeshError
from .diagnosis import frexp_exponent, id_list
from .mesh import Mesh

__all__ = ["TetMesh", "TET_EDGES", "is_tet_mesh", "surface_faces", "write_medit", "tet_grid", "tet_ball", "signed_volumes"]

#: the six edges of a tet ``(a, b)`` in libigl's order (the columns of
#: ``igl.cotmatrix_entries`` on tets)
TET_EDGES = np.array([[1, 2], [2, 0], [0, 1], [3, 0], [3, 1], [3, 2]])

#: a tet whose ``6·|volume|`` is at most this times the cube of its longest edge is
#: degenerate (zero volume: its four corners are coplanar to rounding)
ZERO_VOLUME = 1e-12


def is_tet_mesh(mesh) -> bool:
    """Whether ``mesh`` is a :class:`TetMesh` (or a domain made of one)."""
    return isinstance(getattr(mesh, "T", None), np.ndarray)


def surface_faces(mesh) -> np.ndarray:
    """(k, 3) the triangles to draw or write of ``mesh``: a tet mesh's boundary surface
    (:attr:`TetMesh.boundary_faces`), a triangle mesh's faces. Indices are into the whole
    vertex array (a tet mesh's interior vertices are in no face)."""
    return mesh.boundary_faces if is_tet_mesh(mesh) else mesh.F


def write_medit(path, mesh, U=None) -> bytes:
    """The bytes of a MEDIT ``.mesh`` file of ``mesh`` (a :class:`TetMesh`) at positions
    ``U`` (default its own): vertices, tets and the boundary triangles, as
    ``igl.writeMESH`` writes them (read back by ``igl.readMESH`` / :func:`load_mesh`)."""
    import os
    import tempfile

    P = mesh.V if U is None else np.ascontiguousarray(U, dtype=np.float64)
    with tempfile.TemporaryDirectory() as d:
        tmp = os.path.join(d, "frame.mesh")
        try:
            igl.writeMESH(tmp, P, mesh.T, mesh.boundary_faces)
        except RuntimeError as exc:  # a temporary file: the environment, not the user
            raise OSError(f"{path}: libigl could not write the .mesh file: {exc}") from None
        with open(tmp, "rb") as fh:
            return fh.read()


def signed_volumes(V, T) -> np.ndarray:
    """(m,) the signed volumes of the tets, ``igl.volume``'s sign convention (positive for
    ``(0, e_x, e_y, e_z)``), computed as ``det[b − a, c − a, d − a] / 6``."""
    a, b, c, d = (V[T[:, i]] for i in range(4))
    return np.einsum("ij,ij->i", b - a, np.cross(c - a, d - a)) / 6.0


class TetMesh:
    """A tetrahedral mesh with its volumetric Laplacian and mass matrix.

    Parameters
    ----------
    V : (n, 3) array_like of float
        Vertex positions.
    T : (m, 4) array_like of int
        Tetrahedra, indices into ``V``. Every tet has the orientation of the whole (the sign
        of the total signed volume; both orientations are accepted, consistently).
    name : str, optional
        Shown in error messages (the file name for :func:`~arap_gle.load_mesh`).

    Raises
    ------
    MeshError
        Not n × 3 / m × 4, non-finite coordinates, non-integer or out-of-range indices,
        zero-volume tets (repeated or coplanar corners), tets inverted against the rest,
        unreferenced vertices; the message names the tets (or vertices) and the first one's
        corners.

    Attributes
    ----------
    V : (n, 3) float64, read-only
    T : (m, 4) int64, read-only
    boundary_faces : (k, 3) int64, the boundary surface, oriented outward
    laplacian : str
        ``"cotan"`` (the only Laplacian of tet meshes here).

    Examples
    --------
    >>> import numpy as np
    >>> from arap_gle import TetMesh
    >>> V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
    >>> mesh = TetMesh(V, [[0, 1, 2, 3]])
    >>> mesh.n, mesh.m, mesh.boundary_faces.shape, float(mesh.mass.sum())
    (4, 1, (4, 3), 0.16666666666666666)
    """

    #: the operators of a tet mesh are the cotangent ones (libigl's)
    laplacian = "cotan"

    def __init__(self, V, T, name: str = "tetmesh"):
        self.name = name
        V = np.asarray(V)
        T = np.asarray(T)
        if V.ndim != 2 or V.shape[1] != 3 or V.shape[0] == 0:
            raise MeshError(f"{name}: vertices must be an n x 3 array, got shape {V.shape}")
        if not np.issubdtype(V.dtype, np.number):
            raise MeshError(f"{name}: vertex coordinates must be numbers, got dtype {V.dtype}")
        V = np.array(V, dtype=np.float64, order="C", copy=True)
        bad = np.flatnonzero(~np.isfinite(V).all(axis=1))
        if bad.size:
            raise MeshError(f"{name}: non-finite coordinates at vertex {id_list(bad)}")
        if T.ndim != 2 or T.shape[0] == 0 or T.shape[1] != 4:
            raise MeshError(f"{name}: tets must be a non-empty m x 4 array, got shape {T.shape}")
        if not np.issubdtype(T.dtype, np.integer):
            if np.issubdtype(T.dtype, np.floating) and np.all(np.isfinite(T)) and np.all(T == np.round(T)):
                T = T.astype(np.int64)
            else:
                raise MeshError(f"{name}: tet indices must be integers, got dtype {T.dtype}")
        T = np.array(T, dtype=np.int64, order="C", copy=True)
        n = V.shape[0]
        bad = np.flatnonzero(((T < 0) | (T >= n)).any(axis=1))
        if bad.size:
            t = int(bad[0])
            raise MeshError(f"{name}: tet index out of range (mesh has {n} vertices) at tet "
                            f"{id_list(bad)}; tet {t} is {T[t].tolist()}")
        # volumes in the scaled frame (exact powers of two): scale free, no overflow
        Vs = np.ldexp(V, -frexp_exponent(V))
        vol = signed_volumes(Vs, T)
        longest = np.max([np.linalg.norm(Vs[T[:, a]] - Vs[T[:, b]], axis=1) for a, b in TET_EDGES], axis=0)
        bad = np.flatnonzero(np.abs(6.0 * vol) <= ZERO_VOLUME * longest**3)
        if bad.size:
            t = int(bad[0])
            raise MeshError(f"{name}: zero-volume (degenerate) tet {id_list(bad)}; tet {t} is "
                            f"{T[t].tolist()} (repeated or coplanar corners)")
        sign = 1.0 if vol.sum() >= 0 else -1.0
        bad = np.flatnonzero(sign * vol < 0)
        if bad.size:
            t = int(bad[0])
            raise MeshError(f"{name}: inverted tet {id_list(bad)} (its signed volume has the sign "
                            f"opposite to the mesh's); tet {t} is {T[t].tolist()}")
        used = np.zeros(n, bool)
        used[T.ravel()] = True
        bad = np.flatnonzero(~used)
        if bad.size:
            raise MeshError(f"{name}: unreferenced vertices (in no tet): vertex {id_list(bad)}")
        #: +1 when the tets have ``igl.volume``'s positive orientation, −1 when all are reversed
        self.orientation = int(sign)
        self.V, self.T = V, T
        self.V.setflags(write=False)
        self.T.setflags(write=False)
        #: per-mesh store for derived data (factorisations, kernel columns), as Mesh.cache
        self.cache: dict = {}

    # ------------------------------------------------------------------ sizes
    @property
    def n(self) -> int:
        """Number of vertices."""
        return self.V.shape[0]

    @property
    def m(self) -> int:
        """Number of tets."""
        return self.T.shape[0]

    @property
    def F(self):
        """Not defined: a tet mesh has tets (:attr:`T`), not triangles. Raises
        :class:`MeshError`, so that a triangle-only path reached with a tet mesh is an error
        naming the mesh rather than a result on the boundary surface
        (:attr:`boundary_faces`)."""
        raise MeshError(f"{self.name}: this is a tetrahedral mesh (TetMesh, {self.m} tets) and this "
                        "operation needs a triangle mesh; tet meshes run the linear methods, the "
                        "kernels, the editor and ARAP with energy 'elements' or 'spokes' "
                        "(their boundary surface is mesh.boundary_faces)")

    @cached_property
    def boundary_faces(self) -> np.ndarray:
        """(k, 3) the boundary triangles (``igl.boundary_facets``), oriented outward."""
        Fb = np.asarray(igl.boundary_facets(self.T)[0], dtype=np.int64)
        if self.orientation < 0:
            Fb = Fb[:, ::-1]
        Fb = np.ascontiguousarray(Fb)
        Fb.setflags(write=False)
        return Fb

    @cached_property
    def diagnosis(self):
        """A :class:`~arap_gle.mesh.diagnosis.MeshDiagnosis` with no findings: a tet mesh is
        validated strictly when built (``n_faces`` counts its boundary triangles)."""
        from .diagnosis import MeshDiagnosis

        return MeshDiagnosis(self.name, (), self.n, int(self.boundary_faces.shape[0]),
                             self.n_components, 0, None, float("nan"), True, True, "cotan")

    @cached_property
    def edges(self) -> np.ndarray:
        """(e, 2) the unique edges ``(i, j)``, ``i < j``, sorted."""
        n = np.int64(self.n)
        I = self.T[:, TET_EDGES[:, 0]].ravel()
        J = self.T[:, TET_EDGES[:, 1]].ravel()
        key = np.unique(np.minimum(I, J) * n + np.maximum(I, J))
        return np.stack([key // n, key % n], axis=1)

    @cached_property
    def content_hash(self) -> str:
        """SHA-1 of the vertex and tet arrays (the key of on-disk caches; never that of a
        triangle mesh)."""
        h = hashlib.sha1(b"tets;")
        h.update(self.V.tobytes())
        h.update(self.T.tobytes())
        return h.hexdigest()

    @property
    def unreferenced(self) -> np.ndarray:
        """(0,) a tet mesh has no unreferenced vertex (refused when built)."""
        return np.zeros(0, np.int64)

    # ------------------------------------------------------------- components
    @cached_property
    def _components(self):
        E = self.edges
        G = sp.coo_matrix((np.ones(E.shape[0]), (E[:, 0], E[:, 1])), shape=(self.n, self.n))
        k, labels = connected_components(G, directed=False)
        return k, labels.astype(np.int64)

    # One implementation with Mesh: these read only V, L, mass and _components (a tet mesh's
    # components are those of its tet edges), so the two classes cannot drift apart.
    bbox_diagonal = Mesh.bbox_diagonal
    n_components = Mesh.n_components
    component_labels = Mesh.component_labels
    free_vertices = Mesh.free_vertices
    require_pinned = Mesh.require_pinned
    A = Mesh.A
    null_space = Mesh.null_space

    #: the coordinates the mesh was given with (a solid is 3-D; :class:`Mesh` may be 2-D)
    input_dim = 3

    @property
    def dim(self) -> int:
        """3: a tetrahedral mesh is never planar (the planar path is :class:`Mesh`'s)."""
        return 3

    def output(self, U):
        """``U`` as the caller gets it back: (n, 3), as the mesh was given."""
        return U

    # -------------------------------------------------------------- operators
    @cached_property
    def _scale_exponent(self) -> int:
        # libigl's squared lengths and volumes are computed from V / 2^e and scaled back
        # exactly (powers of two), so that they neither overflow nor underflow
        return frexp_exponent(self.V)

    def _check(self, X, what):
        if not np.all(np.isfinite(X.data)):
            raise MeshError(f"{self.name}: {what} overflow for coordinates this large (largest "
                            f"|coordinate| {float(np.abs(self.V).max()):.3g}); rescale the mesh")
        return X

    @cached_property
    def L(self) -> sp.csc_matrix:
        """(n, n) ``igl.cotmatrix(V, T)``: the volumetric cotangent Laplacian, negative
        semi-definite, zero row sums (it scales with length)."""
        e = self._scale_exponent
        L = igl.cotmatrix(np.ldexp(self.V, -e), self.T).tocsc()
        with np.errstate(over="ignore"):
            L.data = np.ldexp(L.data, e)
        return self._check(L, "the cotangent weights")

    @cached_property
    def M(self) -> sp.csc_matrix:
        """(n, n) ``igl.massmatrix(V, T)``: barycentric lumped volumes (a quarter of every
        incident tet's volume), diagonal."""
        e = self._scale_exponent
        M = igl.massmatrix(np.ldexp(self.V, -e), self.T, igl.MASSMATRIX_TYPE_BARYCENTRIC).tocsc()
        with np.errstate(over="ignore"):
            M.data = np.ldexp(M.data, 3 * e)  # volumes scale with the cube
        return self._check(M, "the tet volumes")

    @cached_property
    def mass(self) -> np.ndarray:
        """(n,) diagonal of ``M`` (positive: every vertex is in a tet of positive volume)."""
        d = self.M.diagonal().copy()
        bad = np.flatnonzero(~(d > 0))
        if bad.size:
            raise MeshError(f"{self.name}: zero volume at vertex {id_list(bad)}")
        return d

    def __repr__(self):
        return f"TetMesh({self.name!r}, n={self.n}, tets={self.m}, components={self.n_components})"


# ---------------------------------------------------------------- generated solids
def _kuhn_grid(k):
    """Vertices of a grid on [0, 1]³ with ``k`` = (kx, ky, kz) voxels and its Kuhn tets (6 per
    voxel, all sharing the voxel's main diagonal, so neighbouring voxels conform),
    positively oriented."""
    k = np.broadcast_to(np.asarray(k, dtype=np.int64), (3,))
    if np.any(k < 1):
        raise MeshError(f"a tet grid needs at least one voxel per side, got {k.tolist()}")
    g = [np.linspace(0.0, 1.0, int(q) + 1) for q in k]
    X, Y, Z = np.meshgrid(*g, indexing="ij")
    V = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
    ijk = np.stack(np.meshgrid(*(np.arange(q) for q in k), indexing="ij"), axis=-1).reshape(-1, 3)
    ny, nz = k[1] + 1, k[2] + 1
    tets = []
    for perm in itertools.permutations(range(3)):
        corner = np.zeros(3, np.int64)
        path = [corner.copy()]
        for ax in perm:  # walk from (0,0,0) to (1,1,1) one axis at a time
            corner[ax] = 1
            path.append(corner.copy())
        c = [ijk + p for p in path]
        tets.append(np.stack([(q[:, 0] * ny + q[:, 1]) * nz + q[:, 2] for q in c], axis=1))
    T = np.concatenate(tets)
    vol = signed_volumes(V, T)
    T[vol < 0] = T[vol < 0][:, [1, 0, 2, 3]]
    return V, T


def _jittered(V, h, jitter, seed, keep=None):
    if not jitter:
        return V
    rng = np.random.default_rng(seed)
    D = rng.uniform(-jitter * h, jitter * h, V.shape)
    if keep is not None:
        D[keep] = 0.0
    return V + D


def tet_grid(k=4, size=1.0, jitter: float = 0.0, seed: int = 0, name: str | None = None) -> TetMesh:
    """A box ``[0, size]`` (a number: a cube, or three sides) split into ``k`` voxels per
    side (a number or three) of 6 tets each (Kuhn's subdivision): ``(k+1)³`` vertices,
    ``6k³`` tets for a cube. ``jitter`` moves the vertices off the box's faces by up to that
    fraction of a voxel (uniform, ``seed``), which makes the cotangent weights generic (the
    plain grid's right dihedral angles give zero weights).

    >>> m = tet_grid(2)
    >>> m.n, m.m, round(float(m.mass.sum()), 12)
    (27, 48, 1.0)
    >>> tet_grid([4, 1, 1], size=[4.0, 1.0, 1.0]).m
    24
    """
    V, T = _kuhn_grid(k)
    on_box = np.any((V == 0.0) | (V == 1.0), axis=1)
    kk = np.broadcast_to(np.asarray(k, dtype=np.float64), (3,))
    V = _jittered(V, 1.0 / kk, jitter, seed, keep=on_box)
    label = k if np.ndim(k) == 0 else list(np.asarray(k).tolist())
    return TetMesh(V * np.asarray(size, dtype=np.float64), T, name or f"tet_grid({label})")


def tet_ball(k: int = 8, radius: float = 1.0, jitter: float = 0.0, seed: int = 0, name: str | None = None) -> TetMesh:
    """A tetrahedralised ball: the Kuhn grid of ``[−radius, radius]³`` with ``k`` voxels per
    side, keeping the tets whose centroid lies inside the sphere (a voxelised ball; the
    unused vertices dropped, the others in grid order). ``jitter`` as :func:`tet_grid`
    (every vertex).

    >>> m = tet_ball(6)
    >>> m.n_components, bool(abs(m.mass.sum() - 4 / 3 * np.pi) < 0.5)
    (1, True)
    """
    V, T = _kuhn_grid(int(k))
    V = (V * 2.0 - 1.0) * radius
    inside = np.linalg.norm(V[T].mean(axis=1), axis=1) < radius
    T = T[inside]
    used = np.unique(T)
    remap = np.full(V.shape[0], -1, np.int64)
    remap[used] = np.arange(used.size)
    V, T = V[used], remap[T]
    V = _jittered(V, 2.0 * radius / k, jitter, seed)
    return TetMesh(V, T, name or f"tet_ball({k})")
