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

__all__ = ["Mesh"]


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
        Non-finite coordinates, faces that are not triangles, indices out of range,
        degenerate (zero-area) faces, non-manifold edges (shared by more than two
        faces) or unreferenced vertices; the message names the offending elements.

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
        #: Per-mesh store for derived data that is expensive to make (factorisations,
        #: kernel columns); keyed by the caller. Cleared with the mesh.
        self.cache: dict = {}

    def _check_degenerate(self):
        V, F = self.V, self.F
        e1 = V[F[:, 1]] - V[F[:, 0]]
        e2 = V[F[:, 2]] - V[F[:, 0]]
        dbl_area = np.linalg.norm(np.cross(e1, e2), axis=1)
        longest = np.max([np.linalg.norm(e1, axis=1), np.linalg.norm(e2, axis=1),
                          np.linalg.norm(V[F[:, 2]] - V[F[:, 1]], axis=1)], axis=0)
        # Zero area relative to the face's own size, so that the test is scale free.
        bad = np.flatnonzero((dbl_area <= 1e-12 * longest**2) | (longest == 0)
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
    def L(self) -> sp.csc_matrix:
        """(n, n) cotangent matrix ``igl.cotmatrix``: negative semi-definite,
        ``L_ij = ½(cot α_ij + cot β_ij)``."""
        return igl.cotmatrix(self.V, self.F).tocsc()

    @cached_property
    def A(self) -> sp.csc_matrix:
        """(n, n) ``A = −L``, positive semi-definite (NOTES.md, notation)."""
        return (-self.L).tocsc()

    @cached_property
    def M(self) -> sp.csc_matrix:
        """(n, n) lumped Voronoi mass matrix ``igl.massmatrix(..., VORONOI)``, diagonal."""
        return igl.massmatrix(self.V, self.F, igl.MASSMATRIX_TYPE_VORONOI).tocsc()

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
