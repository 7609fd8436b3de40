"""Triangle meshes: validation, diagnosis, connected components and the Laplacian.

A :class:`Mesh` is immutable once built: its operators (the Laplacian ``L`` — libigl's
cotangent matrix, or the intrinsic Delaunay Laplacian of ``robust_laplacian`` on meshes
that are not clean — its negation ``A = -L``, the lumped mass matrix ``M``) are computed
on first use and kept, so every method that takes the same mesh object shares them, and so do the
factorisations kept in ``mesh.cache``.
"""
from __future__ import annotations

import hashlib
from functools import cached_property

import igl
import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from ..errors import MeshError
from .diagnosis import diagnose, frexp_exponent, id_list, strict_error

__all__ = ["Mesh", "frexp_exponent", "LAPLACIANS"]


#: the operators ``Mesh(..., laplacian=...)`` builds
LAPLACIANS = ("auto", "cotan", "intrinsic")

#: ``robust_laplacian.mesh_laplacian``'s mollification, relative to the mean edge length:
#: its default, which gives zero-area faces a positive area
MOLLIFY_FACTOR = 1e-5


def component_free_vertices(labels, k, handles) -> np.ndarray:
    have = np.zeros(k, bool)
    have[labels[np.asarray(handles, dtype=np.int64)]] = True
    if have.all():
        return np.zeros(0, np.int64)
    return np.flatnonzero(~have[labels])


class Mesh:
    """A triangle mesh with its Laplacian and mass matrix.

    Parameters
    ----------
    V : (n, 3) or (n, 2) array_like of float
        Vertex positions. An n x 2 array is a planar mesh: it is kept as n x 3 with z = 0
        (``V``), :attr:`dim` is 2 and the methods' results are n x 2 again
        (:meth:`output`); an n x 3 array whose z column is all zero is planar too
        (``dim == 2``) with n x 3 results.
    F : (m, 3) array_like of int
        Triangles, indices into ``V``.
    name : str, optional
        Shown in error messages and reports (the file name for :func:`load_mesh`).
    strict : bool, default False
        Refuse, as before issue 18, degenerate (zero-area) faces, non-manifold edges (in more
        than two faces), unreferenced vertices and non-manifold vertices (faces in fans that
        share no edge, a "bowtie"), with the message naming them. Otherwise every one of them
        is accepted and recorded in :attr:`diagnosis`.
    laplacian : {"auto", "cotan", "intrinsic"}
        The operators: ``"cotan"`` is libigl's cotangent matrix and Voronoi mass matrix;
        ``"intrinsic"`` the intrinsic Delaunay Laplacian of the tufted cover and its lumped
        mass (Sharp & Crane 2020, ``robust_laplacian.mesh_laplacian``, mollified so that
        zero-area faces get a positive area); ``"auto"`` takes ``"cotan"`` where
        ``diagnosis.clean`` (manifold, no degenerate face, no unreferenced vertex) and
        ``"intrinsic"`` otherwise. :attr:`laplacian` says which is in use. An unreferenced
        vertex has no Laplacian entries and the mean mass of the other vertices.

    Raises
    ------
    MeshError
        Non-finite coordinates, faces that are not triangles, indices out of range
        (negative ones too), an unknown ``laplacian``, ``laplacian="cotan"`` on degenerate
        faces, no face that is not degenerate, and with ``strict=True`` the defects listed there; the message names the
        offending elements. Coordinates beyond about 1e154 in magnitude (where areas, the
        squares of edge lengths, overflow) are refused when the mass matrix is made. The
        checks are scale free: a mesh has the same findings scaled by any power of ten that
        keeps its coordinates finite.

    Attributes
    ----------
    diagnosis : MeshDiagnosis
        Findings, components, boundary loops, genus, smallest angle
        (:mod:`arap_gle.mesh.diagnosis`).
    laplacian : str
        ``"cotan"`` or ``"intrinsic"``.

    Examples
    --------
    >>> import numpy as np
    >>> from arap_gle import Mesh
    >>> V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
    >>> F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    >>> mesh = Mesh(V, F)
    >>> mesh.n, mesh.n_components
    (4, 1)
    """

    def __init__(self, V, F, name: str = "mesh", *, strict: bool = False, laplacian: str = "auto"):
        self.name = name
        if laplacian not in LAPLACIANS:
            raise MeshError(f"{name}: unknown laplacian {laplacian!r}; expected one of "
                            f"{', '.join(map(repr, LAPLACIANS))}")
        V = np.asarray(V)
        F = np.asarray(F)
        if V.ndim != 2 or V.shape[1] not in (2, 3):
            raise MeshError(f"{name}: vertices must be an n x 3 (or n x 2, planar) array, got shape {V.shape}")
        #: 2 when the vertices were given as an n x 2 array (results are then n x 2), else 3
        self.input_dim = int(V.shape[1])
        if not np.issubdtype(V.dtype, np.number):
            raise MeshError(f"{name}: vertex coordinates must be numbers, got dtype {V.dtype}")
        V = np.array(V, dtype=np.float64, order="C", copy=True)  # frozen below: never the caller's
        if self.input_dim == 2:
            # planar: kept as n x 3 with z = 0 exactly, so that every operator and reader of
            # V is the 3-D one; the ARAP energies fit 2 x 2 rotations (``dim``)
            V = np.ascontiguousarray(np.hstack([V, np.zeros((V.shape[0], 1))])) if V.size else V.reshape(0, 3)
        bad = np.flatnonzero(~np.isfinite(V).all(axis=1))
        if bad.size:
            raise MeshError(f"{name}: non-finite coordinates at vertex {id_list(bad)}")
        if F.ndim != 2 or F.shape[0] == 0:
            raise MeshError(f"{name}: faces must be a non-empty m x 3 array, got shape {F.shape}")
        if F.shape[1] != 3:
            raise MeshError(
                f"{name}: non-triangle faces: every face has {F.shape[1]} corners; "
                "triangulate the mesh first")
        if not np.issubdtype(F.dtype, np.integer):
            if np.issubdtype(F.dtype, np.floating) and np.all(np.isfinite(F)) and np.all(F == np.round(F)):
                F = F.astype(np.int64)
            else:
                raise MeshError(f"{name}: face indices must be integers, got dtype {F.dtype}")
        F = np.array(F, dtype=np.int64, order="C", copy=True)
        n = V.shape[0]
        bad = np.flatnonzero(((F < 0) | (F >= n)).any(axis=1))
        if bad.size:
            f = int(bad[0])
            raise MeshError(
                f"{name}: face index out of range (mesh has {n} vertices) at face {id_list(bad)}; "
                f"face {f} is {F[f].tolist()}")
        self.V = V
        self.F = F
        self.V.setflags(write=False)
        self.F.setflags(write=False)
        #: what is wrong with the mesh (:class:`~arap_gle.mesh.diagnosis.MeshDiagnosis`)
        self.diagnosis = diagnose(V, F, name, laplacian)
        if strict:
            err = strict_error(self.diagnosis, V, F, name)
            if err is not None:
                raise err
        #: the Laplacian in use: ``"cotan"`` or ``"intrinsic"``
        self.laplacian = self.diagnosis.laplacian
        if self.diagnosis.ids("degenerate-face").size == F.shape[0]:
            raise MeshError(f"{name}: every face is degenerate (zero area): the mesh has no surface "
                            "to build a Laplacian on")
        if self.laplacian == "cotan":
            deg = self.diagnosis.ids("degenerate-face")
            if deg.size:
                raise MeshError(
                    f"{name}: the cotangent Laplacian is undefined on degenerate (zero-area) faces: "
                    f"{id_list(deg)}; use laplacian='intrinsic' (or 'auto')")
        #: Per-mesh store for derived data that is expensive to make (factorisations,
        #: kernel columns); keyed by the caller. Cleared with the mesh.
        self.cache: dict = {}

    # ------------------------------------------------------------------ sizes
    @property
    def n(self) -> int:
        """Number of vertices."""
        return self.V.shape[0]

    @property
    def m(self) -> int:
        """Number of faces."""
        return self.F.shape[0]

    @cached_property
    def dim(self) -> int:
        """2 for a planar mesh (given as n x 2, or n x 3 with every z exactly 0), else 3.
        On a planar mesh ARAP fits 2 x 2 rotations (in-plane edits stay in the plane to
        round-off: :func:`arap_gle.methods.planar.planar_edit`)."""
        return 2 if self.input_dim == 2 or not np.any(self.V[:, 2]) else 3

    def output(self, U):
        """``U`` as the caller gave the mesh: its first two columns when the vertices were an
        n x 2 array (:attr:`input_dim`), else ``U`` itself."""
        if self.input_dim == 2 and U is not None and np.ndim(U) == 2 and U.shape[1] == 3:
            return U[:, :2]
        return U

    @cached_property
    def bbox_diagonal(self) -> float:
        """Length of the bounding-box diagonal (the unit of every tolerance in tests)."""
        return float(np.linalg.norm(self.V.max(axis=0) - self.V.min(axis=0)))

    @cached_property
    def content_hash(self) -> str:
        """SHA-1 of the vertex and face arrays (and of the Laplacian when it is the intrinsic
        one, which has other eigenbases): the key of on-disk caches."""
        h = hashlib.sha1()
        h.update(self.V.tobytes())
        h.update(self.F.tobytes())
        if self.laplacian != "cotan":
            h.update(f"laplacian={self.laplacian};mollify={MOLLIFY_FACTOR!r}".encode())
        return h.hexdigest()

    @cached_property
    def unreferenced(self) -> np.ndarray:
        """(k,) the vertices in no face (they stay at rest and cannot be handles)."""
        return self.diagnosis.ids("unreferenced-vertex")

    # ------------------------------------------------------------- components
    @cached_property
    def _components(self):
        n = self.n
        I = self.F[:, [0, 1, 2]].ravel()
        J = self.F[:, [1, 2, 0]].ravel()
        G = sp.coo_matrix((np.ones(I.size), (I, J)), shape=(n, n))
        k, labels = connected_components(G, directed=False)
        return k, labels.astype(np.int64)

    @property
    def n_components(self) -> int:
        """Number of connected components."""
        return self._components[0]

    @property
    def component_labels(self) -> np.ndarray:
        """(n,) component id of every vertex, 0 .. n_components-1."""
        return self._components[1]

    def free_vertices(self, handles) -> np.ndarray:
        """(k,) sorted ids of the vertices in connected components with no vertex in
        ``handles`` (every unreferenced vertex among them): nothing moves them, so every
        method keeps them at their rest positions."""
        return component_free_vertices(self.component_labels, self.n_components, handles)

    def require_pinned(self, handles, what="this method"):
        """Raise :class:`MeshError` naming every connected component with no vertex in
        ``handles`` (such a component could float freely: the problem has no unique
        solution)."""
        have = np.zeros(self.n_components, bool)
        have[self.component_labels[np.asarray(handles, dtype=np.int64)]] = True
        free = np.flatnonzero(~have)
        if free.size:
            c = int(free[0])
            v = int(np.flatnonzero(self.component_labels == c)[0])
            raise MeshError(
                f"{self.name}: connected component {id_list(free)} has no handle, which {what} "
                f"needs (component {c} contains vertex {v}, "
                f"{int(np.sum(self.component_labels == c))} vertices)")

    # -------------------------------------------------------------- operators
    @cached_property
    def _scale_exponent(self) -> int:
        """The operators are computed from ``V / 2^e`` (:func:`frexp_exponent`), where
        libigl's squared and fourth-power edge lengths neither overflow nor underflow (in
        ``V`` itself they do beyond about 1e±77)."""
        return frexp_exponent(self.V)

    def _operator_error(self, what) -> MeshError:
        return MeshError(
            f"{self.name}: {what} overflow for coordinates this large (largest |coordinate| "
            f"{float(np.abs(self.V).max()):.3g}); rescale the mesh")

    @cached_property
    def _intrinsic(self):
        """``(L, M)`` of ``robust_laplacian.mesh_laplacian`` in the scaled frame: ``L``
        negated (its Laplacian is positive semi-definite), unreferenced vertices' rows and
        columns dropped (it puts 1 on their diagonal), ``M`` still in the scaled frame's
        units."""
        import robust_laplacian

        Vs = np.ldexp(self.V, -self._scale_exponent)
        Lp, M = robust_laplacian.mesh_laplacian(Vs, self.F, mollify_factor=MOLLIFY_FACTOR)
        L = (-Lp).tocsc()
        unref = self.unreferenced
        if unref.size:
            keep = np.ones(self.n, bool)
            keep[unref] = False
            D = sp.diags(keep.astype(np.float64))
            L = (D @ L @ D).tocsc()
            L.eliminate_zeros()
        return L, sp.csc_matrix(M)

    @cached_property
    def L(self) -> sp.csc_matrix:
        """(n, n) the Laplacian, negative semi-definite, symmetric, zero row sums. With
        ``laplacian == "cotan"`` the cotangent matrix ``igl.cotmatrix``,
        ``L_ij = ½(cot α_ij + cot β_ij)``; with ``"intrinsic"`` the same formula on the
        intrinsic Delaunay triangulation of the tufted cover (weights ≥ 0). Scale free:
        computed in the scaled frame."""
        if self.laplacian == "intrinsic":
            L = self._intrinsic[0]
        else:
            L = igl.cotmatrix(np.ldexp(self.V, -self._scale_exponent), self.F).tocsc()
        if not np.all(np.isfinite(L.data)):
            raise self._operator_error("the cotangent weights")
        return L

    @cached_property
    def A(self) -> sp.csc_matrix:
        """(n, n) ``A = −L``, positive semi-definite (NOTES.md, notation)."""
        return (-self.L).tocsc()

    @cached_property
    def M(self) -> sp.csc_matrix:
        """(n, n) lumped mass matrix, diagonal: ``igl.massmatrix(..., VORONOI)`` with the
        cotangent Laplacian, the intrinsic triangulation's lumped (barycentric) areas with the
        intrinsic one; an unreferenced vertex gets the mean of the other vertices' masses."""
        e = self._scale_exponent
        if self.laplacian == "intrinsic":
            M = self._intrinsic[1].copy()
        else:
            M = igl.massmatrix(np.ldexp(self.V, -e), self.F, igl.MASSMATRIX_TYPE_VORONOI).tocsc()
        with np.errstate(over="ignore"):  # reported below
            M.data = np.ldexp(M.data, 2 * e)  # areas scale with the square
        if not np.all(np.isfinite(M.data)):
            raise self._operator_error("the Voronoi areas")
        unref = self.unreferenced
        if unref.size:
            d = M.diagonal()
            on = np.ones(self.n, bool)
            on[unref] = False
            d[unref] = d[on].mean()
            M = sp.diags(d).tocsc()
        return M

    @cached_property
    def mass(self) -> np.ndarray:
        """(n,) diagonal of ``M``."""
        d = self.M.diagonal().copy()
        bad = np.flatnonzero(~(d > 0))
        if bad.size:
            raise MeshError(f"{self.name}: zero or negative Voronoi area at vertex {id_list(bad)}")
        return d

    @cached_property
    def null_space(self) -> np.ndarray:
        """(n, k0) the ``M``-normalised indicator of every connected component: the
        functions with zero Laplacian energy (NOTES.md §2, ``N``)."""
        k = self.n_components
        N = np.zeros((self.n, k))
        N[np.arange(self.n), self.component_labels] = 1.0
        area = N.T @ self.mass
        return N / np.sqrt(area)

    def __repr__(self):
        return f"Mesh({self.name!r}, n={self.n}, m={self.m}, components={self.n_components})"
