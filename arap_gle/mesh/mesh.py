"""Triangle meshes: loading, validation, connected components and the cotangent operators.

A :class:`Mesh` is immutable once built: its operators (cotangent matrix ``L``, its
negation ``A = -L``, the Voronoi mass matrix ``M``) are computed by libigl on first use
and kept, so every method that takes the same mesh object shares them, and so do the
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

__all__ = ["Mesh", "frexp_exponent"]


def frexp_exponent(X) -> int:
    """``e`` with ``max |X| / 2^e`` in [0.5, 1) (0 for an all-zero ``X``): dividing by
    ``2^e`` is exact and brings coordinates of any size to where squares and fourth powers
    (libigl's edge lengths and areas) neither overflow nor underflow."""
    top = float(np.abs(X).max()) if np.size(X) else 0.0
    return int(np.frexp(top)[1]) if top > 0 else 0


def _list(ids, limit=8):
    ids = [int(i) for i in ids]
    s = ", ".join(str(i) for i in ids[:limit])
    return s + (f", ... ({len(ids)} in all)" if len(ids) > limit else "")


class Mesh:
    """A validated triangle mesh.

    Parameters
    ----------
    V : (n, 3) array_like of float
        Vertex positions.
    F : (m, 3) array_like of int
        Triangles, indices into ``V``.
    name : str, optional
        Shown in error messages and reports (the file name for :func:`load_mesh`).

    Raises
    ------
    MeshError
        Non-finite coordinates, faces that are not triangles, indices out of range
        (negative ones too), degenerate (zero-area) faces, non-manifold edges (shared by
        more than two faces), unreferenced vertices or non-manifold vertices (faces in
        two fans that share no edge, a "bowtie"); the message names the offending
        elements. The checks are scale free: a valid mesh stays valid scaled by any
        power of ten that keeps its coordinates finite.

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

    def __init__(self, V, F, name: str = "mesh"):
        self.name = name
        V = np.asarray(V)
        F = np.asarray(F)
        if V.ndim != 2 or V.shape[1] != 3:
            raise MeshError(f"{name}: vertices must be an n x 3 array, got shape {V.shape}")
        if not np.issubdtype(V.dtype, np.number):
            raise MeshError(f"{name}: vertex coordinates must be numbers, got dtype {V.dtype}")
        V = np.array(V, dtype=np.float64, order="C", copy=True)  # frozen below: never the caller's
        bad = np.flatnonzero(~np.isfinite(V).all(axis=1))
        if bad.size:
            raise MeshError(f"{name}: non-finite coordinates at vertex {_list(bad)}")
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
                f"{name}: face index out of range (mesh has {n} vertices) at face {_list(bad)}; "
                f"face {f} is {F[f].tolist()}")
        self.V = V
        self.F = F
        self.V.setflags(write=False)
        self.F.setflags(write=False)
        self._check_degenerate()
        self._check_manifold_edges()
        unref = np.setdiff1d(np.arange(n), F.ravel())
        if unref.size:
            raise MeshError(f"{name}: unreferenced vertices (in no face): {_list(unref)}")
        self._check_manifold_vertices()
        #: Per-mesh store for derived data that is expensive to make (factorisations,
        #: kernel columns); keyed by the caller. Cleared with the mesh.
        self.cache: dict = {}

    def _check_degenerate(self):
        F = self.F
        # Zero area relative to the face's own size, so that the test is scale free, and in
        # a scaled frame, so that it neither overflows (coordinates near 1e154 square to
        # inf) nor underflows (near 1e-160, to 0). Scaling by powers of two is exact: the
        # coordinates by the largest one, then every face by its longest edge component.
        V = np.ldexp(self.V, -frexp_exponent(self.V))
        P0, P1, P2 = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
        e1, e2, e3 = P1 - P0, P2 - P0, P2 - P1
        size = np.max(np.abs(np.hstack([e1, e2, e3])), axis=1)
        exp = np.frexp(np.where(size > 0, size, 1.0))[1][:, None]
        e1, e2, e3 = np.ldexp(e1, -exp), np.ldexp(e2, -exp), np.ldexp(e3, -exp)
        dbl_area = np.linalg.norm(np.cross(e1, e2), axis=1)
        longest = np.max([np.linalg.norm(e1, axis=1), np.linalg.norm(e2, axis=1),
                          np.linalg.norm(e3, axis=1)], axis=0)
        bad = np.flatnonzero((dbl_area <= 1e-12 * longest**2) | (size == 0)
                             | (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 0] == F[:, 2]))
        if bad.size:
            f = int(bad[0])
            raise MeshError(
                f"{self.name}: degenerate (zero-area) faces: {_list(bad)}; "
                f"face {f} is {F[f].tolist()}")

    def _check_manifold_edges(self):
        F = self.F
        E = np.sort(F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
        uniq, inv, counts = np.unique(E, axis=0, return_inverse=True, return_counts=True)
        inv = inv.ravel()
        bad = np.flatnonzero(counts > 2)
        if bad.size:
            e = uniq[bad[0]]
            faces = np.flatnonzero((inv.reshape(-1, 3) == bad[0]).any(axis=1))
            raise MeshError(
                f"{self.name}: non-manifold edges (shared by more than two faces): "
                f"{len(bad)} edge(s); edge ({e[0]}, {e[1]}) is shared by faces {_list(faces)}")

    def _check_manifold_vertices(self):
        """Reject a vertex whose faces form more than one fan (two cones meeting at a point,
        a "bowtie"): its one rotation would couple pieces that share no edge. Faces around
        a vertex are in one fan when they are linked through edges at that vertex; with
        every edge in at most two faces, the fans are the connected components of the
        corners (face, vertex) linked across those edges."""
        F, n = self.F, self.n
        m = F.shape[0]
        corner_v = F.ravel()                                   # corner 3f + c is at F[f, c]
        corners = np.arange(3 * m).reshape(m, 3)
        # every corner touches the two edges (v, next) and (v, prev) of its face
        key = np.concatenate([corner_v * n + F[:, [1, 2, 0]].ravel(),
                              corner_v * n + F[:, [2, 0, 1]].ravel()])   # the edge (v, w)
        node = np.concatenate([corners.ravel(), corners.ravel()])
        order = np.argsort(key, kind="stable")
        key, node = key[order], node[order]
        same = key[1:] == key[:-1]                             # two corners across one edge
        G = sp.coo_matrix((np.ones(int(same.sum())), (node[:-1][same], node[1:][same])),
                          shape=(3 * m, 3 * m))
        _, fan = connected_components(G, directed=False)
        pairs = np.unique(fan.astype(np.int64) * n + corner_v)  # distinct (fan, vertex) pairs
        fans = np.bincount(pairs % n, minlength=n)
        bad = np.flatnonzero(fans > 1)
        if bad.size:
            v = int(bad[0])
            faces = np.flatnonzero((F == v).any(axis=1))
            raise MeshError(
                f"{self.name}: non-manifold vertices (their faces form separate fans that share "
                f"no edge): {_list(bad)}; vertex {v} has {int(fans[v])} fans "
                f"(faces {_list(faces)}); split it into one vertex per fan")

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
    def bbox_diagonal(self) -> float:
        """Length of the bounding-box diagonal (the unit of every tolerance in tests)."""
        return float(np.linalg.norm(self.V.max(axis=0) - self.V.min(axis=0)))

    @cached_property
    def content_hash(self) -> str:
        """SHA-1 of the vertex and face arrays: the key of on-disk caches."""
        h = hashlib.sha1()
        h.update(self.V.tobytes())
        h.update(self.F.tobytes())
        return h.hexdigest()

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
                f"{self.name}: connected component {_list(free)} has no handle, which {what} "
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
    def L(self) -> sp.csc_matrix:
        """(n, n) cotangent matrix ``igl.cotmatrix``: negative semi-definite,
        ``L_ij = ½(cot α_ij + cot β_ij)`` (scale free: computed in the scaled frame)."""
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
        """(n, n) lumped Voronoi mass matrix ``igl.massmatrix(..., VORONOI)``, diagonal."""
        e = self._scale_exponent
        M = igl.massmatrix(np.ldexp(self.V, -e), self.F, igl.MASSMATRIX_TYPE_VORONOI).tocsc()
        with np.errstate(over="ignore"):  # reported below
            M.data = np.ldexp(M.data, 2 * e)  # areas scale with the square
        if not np.all(np.isfinite(M.data)):
            raise self._operator_error("the Voronoi areas")
        return M

    @cached_property
    def mass(self) -> np.ndarray:
        """(n,) diagonal of ``M``."""
        d = self.M.diagonal().copy()
        bad = np.flatnonzero(~(d > 0))
        if bad.size:
            raise MeshError(f"{self.name}: zero or negative Voronoi area at vertex {_list(bad)}")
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
