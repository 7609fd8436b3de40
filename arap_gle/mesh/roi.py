"""Regions of interest (paper §5; NOTES.md §5): the free vertices of an edit.

An :class:`ROI` holds the vertices an edit may move; every other vertex is *fixed* at its
rest position, exactly (``np.array_equal``). The ROI's own problem is the Dirichlet problem
on its vertices: with ``A_RR`` the rows and columns of the cotangent stiffness ``A = −L``
that belong to the ROI and ``M_RR`` the (full mesh's) Voronoi areas of its vertices,

- every connected component of the ROI that touches a fixed vertex has a positive definite
  ``A_RR`` block: no null space, and basis functions that vanish on the fixed vertices;
- a component that touches no fixed vertex (a whole component of the mesh inside the ROI)
  keeps its constants as the null space, as without an ROI.

:attr:`ROI.domain` is that problem as an object of the same shape as a
:class:`~arap_gle.mesh.mesh.Mesh` (``n``, ``A``, ``M``, ``mass``, ``null_space``,
``component_labels``, ``require_pinned``, ``content_hash``, ``cache``, ...), on ROI-local ids
``0 .. |R| − 1`` (local id ``i`` is mesh vertex ``roi.vertices[i]``). Everything built for a
mesh (exact kernels, eigenbases, wavelets, the Poisson factorisation) is built on the
domain unchanged, at a cost that follows the ROI, not the mesh.

Distances: :meth:`ROI.within` uses Dijkstra's shortest paths along the mesh edges (edge
lengths of the rest mesh; an upper bound of the geodesic distance, within a few percent
on well-shaped meshes, and O(ROI) work). libigl's heat geodesics would need a
factorisation of the whole mesh per call.

Examples
--------
>>> import numpy as np
>>> from arap_gle import shapes
>>> from arap_gle.mesh.roi import ROI
>>> mesh = shapes.icosphere(2)
>>> top = int(mesh.V[:, 2].argmax())
>>> roi = ROI.grow(mesh, [top], 2)
>>> roi.n, roi.boundary.size, roi.domain.null_space.shape
(19, 16, (19, 0))
>>> ROI.complement(mesh, roi.fixed).n == roi.n
True
"""
from __future__ import annotations

import hashlib
from functools import cached_property

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from ..cache import memo
from ..errors import HandleError, MeshError, RoiError

__all__ = ["ROI", "RoiDomain", "resolve_roi", "same_roi", "edge_graph"]


def _list(ids, limit=8):
    ids = [int(i) for i in ids]
    s = ", ".join(str(i) for i in ids[:limit])
    return s + (f", ... ({len(ids)} in all)" if len(ids) > limit else "")


def edge_graph(mesh) -> sp.csr_matrix:
    """(n, n) symmetric CSR pattern of the mesh's edges (values: rest edge lengths), made
    once per mesh from the faces (a tet mesh: its tets' edges; not from ``L``, whose
    cotangent weights can be 0); with
    the intrinsic Laplacian also ``L``'s edges that are not the faces' (made by intrinsic
    flips), so that an ROI's boundary ring holds every vertex its Laplacian couples to it."""
    def make():
        n = np.int64(mesh.n)
        if isinstance(getattr(mesh, "T", None), np.ndarray):  # a TetMesh: its tets' edges
            I, J = mesh.edges[:, 0], mesh.edges[:, 1]
        else:
            F = mesh.F
            I = F[:, [0, 1, 2]].ravel()
            J = F[:, [1, 2, 0]].ravel()
        if getattr(mesh, "laplacian", "cotan") == "intrinsic":
            Lc = sp.coo_matrix(mesh.L)
            off = Lc.row != Lc.col
            I = np.concatenate([I, Lc.row[off].astype(np.int64)])
            J = np.concatenate([J, Lc.col[off].astype(np.int64)])
        key = np.unique(np.minimum(I, J) * n + np.maximum(I, J))  # 1-D: far faster than axis=0
        a, b = key // n, key % n
        w = np.linalg.norm(mesh.V[a] - mesh.V[b], axis=1)
        G = sp.csr_matrix((np.concatenate([w, w]), (np.concatenate([a, b]), np.concatenate([b, a]))),
                          shape=(mesh.n, mesh.n))
        G.sort_indices()
        return G
    return memo(mesh, ("edge_graph",), make)


def _ids(values, n, what, error=RoiError) -> np.ndarray:
    """A 1-D int64 array of distinct vertex ids in 0..n-1 (``error`` naming the element)."""
    a = np.asarray(values)
    if a.ndim == 0:
        a = a.reshape(1)
    if a.ndim != 1:
        raise error(f"{what} must be a 1-D array of vertex ids, got shape {a.shape}")
    if a.size and not np.issubdtype(a.dtype, np.integer):
        if np.issubdtype(a.dtype, np.floating) and np.all(np.isfinite(a)) and np.all(a == np.round(a)):
            a = a.astype(np.int64)
        elif a.dtype == bool:
            raise error(f"{what} must be vertex ids, got a boolean array (use np.flatnonzero)")
        else:
            raise error(f"{what} must be integer vertex ids, got dtype {a.dtype}")
    a = a.astype(np.int64)
    bad = np.flatnonzero((a < 0) | (a >= n))
    if bad.size:
        raise error(f"{what}: vertex id {int(a[bad[0]])} (entry #{int(bad[0])}) is out of range "
                    f"(the mesh has {n} vertices, ids 0..{n - 1})"
                    + (f"; {bad.size} ids out of range in all" if bad.size > 1 else ""))
    u, c = np.unique(a, return_counts=True)
    if np.any(c > 1):
        v = int(u[c > 1][0])
        raise error(f"{what}: vertex {v} is listed {int(c[c > 1][0])} times (entries "
                    f"#{_list(np.flatnonzero(a == v))})")
    return a


class ROI:
    """The free vertices of an edit; every other vertex stays at its rest position.

    Parameters
    ----------
    mesh : Mesh
    vertices : (k,) array_like of int
        The ROI's vertex ids, any order, no repeats, at least one.

    Attributes
    ----------
    mesh : Mesh
    vertices : (|R|,) int64, sorted: local id ``i`` is mesh vertex ``vertices[i]``
    fixed : (n − |R|,) int64, sorted: every other vertex
    boundary : int64, sorted: the fixed vertices adjacent (by an edge) to the ROI
    n : int, ``|R|``

    An ROI of all vertices is the same as no ROI (:attr:`is_full`; every method then takes
    its usual path).

    Raises
    ------
    RoiError
        Empty, not integers, out of range or repeated ids (the message names the id).
    """

    def __init__(self, mesh, vertices):
        R = _ids(vertices, mesh.n, "ROI vertices")
        if R.size == 0:
            raise RoiError(f"{mesh.name}: empty ROI: a region of interest needs at least one vertex")
        self.mesh = mesh
        self.vertices = np.sort(R)
        self.vertices.setflags(write=False)

    # ------------------------------------------------------------ constructors
    @classmethod
    def grow(cls, mesh, seeds, rings: int) -> "ROI":
        """The seeds and every vertex within ``rings`` edges of them (k-ring growth)."""
        S = _ids(seeds, mesh.n, "ROI seeds")
        if S.size == 0:
            raise RoiError("ROI.grow: no seed vertices")
        rings = int(rings)
        if rings < 0:
            raise RoiError(f"ROI.grow: rings must be >= 0, got {rings}")
        G = edge_graph(mesh)
        inside = np.zeros(mesh.n, bool)
        inside[S] = True
        front = S
        for _ in range(rings):
            nb = np.unique(G[front].indices)  # rows of a CSR matrix: O(edges of the front)
            front = nb[~inside[nb]]
            if front.size == 0:
                break
            inside[front] = True
        return cls(mesh, np.flatnonzero(inside))

    @classmethod
    def within(cls, mesh, seeds, distance: float) -> "ROI":
        """The vertices whose distance from the seeds is at most ``distance``: shortest paths
        along the rest mesh's edges (Dijkstra, ``scipy.sparse.csgraph``; module docstring)."""
        from scipy.sparse.csgraph import dijkstra

        S = _ids(seeds, mesh.n, "ROI seeds")
        if S.size == 0:
            raise RoiError("ROI.within: no seed vertices")
        d = float(distance)
        if not (np.isfinite(d) and d >= 0):
            raise RoiError(f"ROI.within: distance must be a finite number >= 0, got {distance!r}")
        # the graph holds both directions of every edge: directed=True spares scipy a
        # symmetrisation of the whole graph per call
        dist = dijkstra(edge_graph(mesh), directed=True, indices=S, limit=d * (1 + 1e-12),
                        min_only=True)
        return cls(mesh, np.flatnonzero(dist <= d))

    @classmethod
    def complement(cls, mesh, fixed) -> "ROI":
        """Every vertex but ``fixed``."""
        Fx = _ids(fixed, mesh.n, "fixed vertices")
        keep = np.ones(mesh.n, bool)
        keep[Fx] = False
        if not keep.any():
            raise RoiError(f"{mesh.name}: empty ROI: all {mesh.n} vertices are fixed")
        return cls(mesh, np.flatnonzero(keep))

    # -------------------------------------------------------------- structure
    @property
    def n(self) -> int:
        return int(self.vertices.size)

    @property
    def is_full(self) -> bool:
        """Whether the ROI holds every vertex (the same as no ROI)."""
        return self.n == self.mesh.n

    @cached_property
    def mask(self) -> np.ndarray:
        """(n,) bool, ``True`` on the ROI."""
        m = np.zeros(self.mesh.n, bool)
        m[self.vertices] = True
        m.setflags(write=False)
        return m

    @cached_property
    def local_index(self) -> np.ndarray:
        """(n,) int64: the local id of every mesh vertex, −1 outside the ROI."""
        idx = np.full(self.mesh.n, -1, np.int64)
        idx[self.vertices] = np.arange(self.n)
        idx.setflags(write=False)
        return idx

    @cached_property
    def fixed(self) -> np.ndarray:
        f = np.flatnonzero(~self.mask)
        f.setflags(write=False)
        return f

    @cached_property
    def boundary(self) -> np.ndarray:
        G = edge_graph(self.mesh)
        nb = np.unique(G[self.vertices].indices)
        b = nb[~self.mask[nb]]
        b.setflags(write=False)
        return b

    @cached_property
    def key(self) -> str:
        """SHA-1 of the mesh's content and the ROI's vertices (cache key)."""
        h = hashlib.sha1()
        h.update(self.mesh.content_hash.encode())
        h.update(self.vertices.tobytes())
        return h.hexdigest()

    @property
    def domain(self) -> "RoiDomain":
        """The Dirichlet problem on the ROI (:class:`RoiDomain`), made once per (mesh, ROI
        vertices) and kept on the mesh, so that ROI objects with the same vertices share its
        factorisations."""
        return memo(self.mesh, ("roi_domain", self.key), lambda: RoiDomain(self), limit=4)

    def to_local(self, ids, what="handle") -> np.ndarray:
        """Local ids of mesh vertices ``ids``; :class:`~arap_gle.errors.HandleError` naming
        the first one outside the ROI."""
        ids = np.asarray(ids, dtype=np.int64)
        loc = self.local_index[ids]
        bad = np.flatnonzero(loc < 0)
        if bad.size:
            raise HandleError(
                f"{what} vertex {int(ids[bad[0]])} (#{int(bad[0])}) is outside the region of "
                f"interest ({self.n} of {self.mesh.n} vertices), where every vertex is fixed"
                + (f"; {bad.size} {what}s outside in all" if bad.size > 1 else "")
                + ": grow the ROI or drop the handle")
        return loc

    def expand(self, X, base=None) -> np.ndarray:
        """(n, k) rows ``X`` (|R|, k) on the ROI, ``base`` (default: the rest positions
        ``mesh.V``; ``0`` for zeros) on the fixed vertices."""
        X = np.asarray(X)
        if base is None:
            out = np.array(self.mesh.V, dtype=np.float64, copy=True)
        elif np.isscalar(base):
            out = np.full((self.mesh.n,) + X.shape[1:], float(base))
        else:
            out = np.array(base, dtype=np.float64, copy=True)
        out[self.vertices] = X
        return out

    def summary(self) -> dict:
        """``{"vertices": |R|, "fixed": n − |R|, "boundary": |B|}`` (what reports record)."""
        return {"vertices": self.n, "fixed": int(self.mesh.n - self.n),
                "boundary": int(self.boundary.size)}

    def __repr__(self):
        return (f"ROI({self.mesh.name!r}, {self.n} of {self.mesh.n} vertices, "
                f"{self.boundary.size} on the boundary)")


def resolve_roi(mesh, roi):
    """``None`` for no ROI or an ROI of every vertex (the same thing), else ``roi`` after
    checking that it belongs to ``mesh``."""
    if roi is None:
        return None
    if not isinstance(roi, ROI):
        raise RoiError(f"roi must be an arap_gle.ROI, got {type(roi).__name__}")
    if roi.mesh is not mesh and roi.mesh.content_hash != mesh.content_hash:
        raise RoiError(f"the ROI was made for another mesh ({roi.mesh.name}, {roi.mesh.n} vertices) "
                       f"than {mesh.name} ({mesh.n} vertices)")
    return None if roi.is_full else roi


def same_roi(a, b) -> bool:
    """Whether two ROIs (or ``None``) are the same region (full ROIs count as ``None``)."""
    a = None if a is None or a.is_full else a
    b = None if b is None or b.is_full else b
    if a is None or b is None:
        return a is None and b is None
    return a.key == b.key


class RoiDomain:
    """The Dirichlet problem on an ROI, on local ids (module docstring), with the members a
    kernel or a solver needs of a mesh.

    ``A`` = ``A_RR``, ``M`` = ``M_RR`` (the full mesh's Voronoi areas of the ROI vertices),
    ``null_space`` = the ``M_RR``-normalised constants of the ROI components that touch no
    fixed vertex (none when every component does), ``content_hash`` = hash of the mesh and
    the ROI's vertices (disk caches of eigenbases and wavelets are keyed by it), ``cache`` its
    own memo dict. ``A_cols`` = ``A[:, R]`` (n × |R|) and :attr:`fixed_rhs` serve the
    Dirichlet right-hand sides.
    """

    def __init__(self, roi: ROI):
        mesh = roi.mesh
        R = roi.vertices
        self.roi = roi
        self.parent = mesh
        self.n = R.size
        self.name = f"{mesh.name} ROI ({self.n} of {mesh.n} vertices)"
        #: A[:, R]: a major-axis slice of the CSC matrix, O(nnz of the ROI's columns)
        self.A_cols = mesh.A[:, R].tocsc()
        A = self.A_cols.T.tocsr()[:, R]  # rows R of the symmetric A, then columns R
        self.A = A.tocsc()
        self.A.sort_indices()
        self.mass = np.array(mesh.mass[R])
        self.M = sp.diags(self.mass).tocsc()
        self.V = np.array(mesh.V[R])
        self.V.setflags(write=False)
        self.cache: dict = {}
        h = hashlib.sha1(b"roi-domain-v1")
        h.update(roi.key.encode())
        self.content_hash = h.hexdigest()
        G = edge_graph(mesh)
        GR = G[R][:, R]
        k, labels = connected_components(GR, directed=False)
        self.n_components = int(k)
        self.component_labels = labels.astype(np.int64)
        touches = np.zeros(k, bool)
        if roi.boundary.size:
            # ROI vertices with a fixed neighbour: the nonzero rows of G[R][:, B]
            near = np.unique(G[roi.boundary].indices)
            near = roi.local_index[near]
            near = near[near >= 0]
            touches[self.component_labels[near]] = True
        #: components that touch no fixed vertex (their constants are the null space)
        self.floating = np.flatnonzero(~touches)

    @cached_property
    def bbox_diagonal(self) -> float:
        return float(np.linalg.norm(self.V.max(axis=0) - self.V.min(axis=0))) or 1.0

    @property
    def L(self):
        """``−A_RR``."""
        return -self.A

    @cached_property
    def null_space(self) -> np.ndarray:
        """(|R|, k0): the ``M_RR``-normalised indicator of every floating component."""
        N = np.zeros((self.n, self.floating.size))
        for j, c in enumerate(self.floating):
            on = self.component_labels == c
            N[on, j] = 1.0 / np.sqrt(self.mass[on].sum())
        return N

    @cached_property
    def fixed_values(self) -> np.ndarray:
        """``A_{R,fixed} V_fixed`` (|R|, 3): what the fixed vertices at rest add to the
        Dirichlet problem (``A_RR u_R = b_R − fixed_values``)."""
        B = self.roi.boundary
        if B.size == 0:
            return np.zeros((self.n, 3))
        ARB = self.A_cols.T.tocsr()[:, B]
        return np.asarray(ARB @ self.parent.V[B])

    @cached_property
    def bilaplacian_form(self) -> sp.csc_matrix:
        """(|R|, |R|) the whole mesh's bi-Laplacian energy on the ROI's values (0 on the
        fixed vertices): ``(L M⁻¹ L)_RR = A_RR M_RR⁻¹ A_RR + A_RB M_BB⁻¹ A_BR``, from the ROI's
        columns of ``A`` (their nonzero rows: the ROI and its boundary)."""
        AC = self.A_cols
        Q = (AC.T @ (sp.diags(1.0 / self.parent.mass) @ AC)).tocsc()
        return (0.5 * (Q + Q.T)).tocsc()

    def free_vertices(self, handles) -> np.ndarray:
        """(k,) sorted local ids of the vertices in ROI components that touch no fixed
        vertex and have no vertex in ``handles`` (local ids): they stay at rest."""
        if self.floating.size == 0:
            return np.zeros(0, np.int64)
        have = np.zeros(self.n_components, bool)
        h = np.asarray(handles, dtype=np.int64)
        if h.size:
            have[self.component_labels[h]] = True
        free = np.zeros(self.n_components, bool)
        free[self.floating] = True
        free &= ~have
        if not free.any():
            return np.zeros(0, np.int64)
        return np.flatnonzero(free[self.component_labels])

    def require_pinned(self, handles, what="this method"):
        """:class:`~arap_gle.errors.MeshError` naming every ROI component that touches no
        fixed vertex and has no vertex in ``handles`` (local ids): it could float freely."""
        if self.floating.size == 0:
            return
        have = np.zeros(self.n_components, bool)
        h = np.asarray(handles, dtype=np.int64)
        if h.size:
            have[self.component_labels[h]] = True
        free = self.floating[~have[self.floating]]
        if free.size:
            c = int(free[0])
            on = np.flatnonzero(self.component_labels == c)
            v = int(self.roi.vertices[on[0]])
            raise MeshError(
                f"{self.name}: ROI component {_list(free)} touches no fixed vertex and has no "
                f"handle, which {what} needs (component {c} contains vertex {v} of the mesh, "
                f"{on.size} vertices): add a handle there or fix part of it")

    def __repr__(self):
        return f"RoiDomain({self.name!r}, floating components: {self.floating.size})"
