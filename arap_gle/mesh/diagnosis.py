"""What a triangle mesh is and what is wrong with it: the findings of :class:`MeshDiagnosis`.

:func:`diagnose` collects, in one pass over the faces, everything that today's strict
checks refused (degenerate faces, non-manifold edges and vertices, unreferenced vertices)
plus duplicated faces, negative cotangent weights, the boundary loops, the connected
components, the genus and the smallest angle. :class:`~arap_gle.mesh.mesh.Mesh` keeps the
result as ``mesh.diagnosis`` and, with ``strict=True``, raises the first refusal with
today's message (:func:`strict_error`).

Every check is scale free: it runs on coordinates divided by a power of two (exact), and
the zero-area test compares a face's doubled area with its own longest edge.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

__all__ = ["Finding", "MeshDiagnosis", "diagnose", "strict_error", "KINDS", "frexp_exponent"]

#: the kinds of findings, in the order :meth:`MeshDiagnosis.summary` lists them
KINDS = ("non-manifold-vertex", "non-manifold-edge", "degenerate-face", "duplicate-face",
         "unreferenced-vertex", "negative-cotan-weight")

#: how many ids a finding keeps
MAX_IDS = 8

#: an edge weight ½(cot α + cot β) below ``-NEGATIVE_WEIGHT`` counts as negative (the
#: right angles of a regular grid give ±1e-17 from rounding)
NEGATIVE_WEIGHT = 1e-12


def frexp_exponent(X) -> int:
    """``e`` with ``max |X| / 2^e`` in [0.5, 1) (0 for an all-zero ``X``): dividing by
    ``2^e`` is exact and brings coordinates of any size to where squares and fourth powers
    (libigl's edge lengths and areas) neither overflow nor underflow."""
    top = float(np.abs(X).max()) if np.size(X) else 0.0
    return int(np.frexp(top)[1]) if top > 0 else 0


def _list(ids, limit=MAX_IDS):
    ids = [int(i) for i in ids]
    s = ", ".join(str(i) for i in ids[:limit])
    return s + (f", ... ({len(ids)} in all)" if len(ids) > limit else "")


@dataclass(frozen=True)
class Finding:
    """One kind of defect found on a mesh.

    Attributes
    ----------
    kind : str
        One of :data:`KINDS`.
    element : {"vertex", "edge", "face"}
    count : int
        How many elements have it.
    ids : tuple
        The first ≤ 8 of them: vertex or face ids, edges as ``(i, j)`` vertex pairs, ``i < j``.
    message : str
        One line for people, including what the operators do about it.
    """

    kind: str
    element: str
    count: int
    ids: tuple
    message: str

    def to_dict(self) -> dict:
        ids = [list(map(int, e)) if isinstance(e, tuple) else int(e) for e in self.ids]
        return {"kind": self.kind, "element": self.element, "count": int(self.count),
                "ids": ids, "message": self.message}


@dataclass(frozen=True)
class MeshDiagnosis:
    """What :func:`diagnose` found (``mesh.diagnosis``).

    Attributes
    ----------
    name : str
    findings : tuple of Finding
        One per kind found, in the order of :data:`KINDS`.
    n_vertices, n_faces : int
    n_components : int
        Connected components of the faces (an unreferenced vertex is none; the mesh's
        ``n_components``, which sizes its null space, counts each as its own).
    boundary_loops : int
        Connected components of the boundary edges (edges in exactly one face).
    genus : int or None
        Total genus ``Σ g_c`` from ``χ = V − E + F = Σ (2 − 2 g_c − b_c)``, for manifold
        meshes (no non-manifold edge or vertex, no duplicated face); ``None`` otherwise or
        when that ``χ`` gives no whole non-negative genus (a non-orientable surface).
    smallest_angle : float
        The smallest corner angle in degrees over the faces that are not degenerate
        (``nan`` when every face is).
    manifold : bool
        No non-manifold vertex or edge and no duplicated face.
    clean : bool
        Manifold, no degenerate face and no unreferenced vertex: where ``laplacian="auto"``
        takes the cotangent operators.
    laplacian : str
        The Laplacian the messages describe (``"cotan"`` or ``"intrinsic"``).
    """

    name: str
    findings: tuple
    n_vertices: int
    n_faces: int
    n_components: int
    boundary_loops: int
    genus: int | None
    smallest_angle: float
    manifold: bool
    clean: bool
    laplacian: str = "cotan"
    _full: dict = field(default_factory=dict, repr=False, compare=False)

    def finding(self, kind):
        """The :class:`Finding` of ``kind``, or ``None``."""
        for f in self.findings:
            if f.kind == kind:
                return f
        return None

    def ids(self, kind) -> np.ndarray:
        """Every id of ``kind`` (not only the first 8): (k,) vertex or face ids, (k, 2) edges."""
        return self._full.get(kind, np.zeros((0, 2) if kind.endswith("edge") or kind.endswith("weight")
                                             else 0, np.int64))

    def to_dict(self) -> dict:
        """JSON-able."""
        return {"name": self.name, "n_vertices": self.n_vertices, "n_faces": self.n_faces,
                "n_components": self.n_components, "boundary_loops": self.boundary_loops,
                "genus": self.genus,
                "smallest_angle": None if not np.isfinite(self.smallest_angle) else float(self.smallest_angle),
                "manifold": self.manifold, "clean": self.clean, "laplacian": self.laplacian,
                "findings": [f.to_dict() for f in self.findings]}

    def summary(self) -> str:
        """Several lines for people: what the mesh is, then every finding."""
        genus = "undefined" if self.genus is None else str(self.genus)
        lines = [f"{self.name}: {self.n_vertices} vertices, {self.n_faces} faces, "
                 f"{self.n_components} component(s), {self.boundary_loops} boundary loop(s), "
                 f"genus {genus}, smallest angle {self.smallest_angle:.3g} degrees",
                 f"  {'manifold' if self.manifold else 'not manifold'}; "
                 f"{'clean' if self.clean else 'not clean'}; Laplacian: {self.laplacian}"]
        lines += [f"  {f.message}" for f in self.findings]
        if not self.findings:
            lines.append("  no findings")
        return "\n".join(lines)

    def warning(self) -> str:
        """One short line naming what makes the mesh not clean ("" when it is clean). Negative
        cotangent weights alone (any mesh with obtuse triangles) say nothing here: they are
        in :meth:`summary`."""
        parts = [f"{f.count} {_NOUNS[f.kind]}" for f in self.findings if f.kind != "negative-cotan-weight"]
        if not parts:
            return ""
        return (f"{self.name}: {', '.join(parts)}; using the {self.laplacian} Laplacian "
                "(arap-gle inspect for details)")


_NOUNS = {"non-manifold-vertex": "non-manifold vertices", "non-manifold-edge": "non-manifold edges",
          "degenerate-face": "degenerate faces", "duplicate-face": "duplicated faces",
          "unreferenced-vertex": "unreferenced vertices",
          "negative-cotan-weight": "negative cotangent weights"}

_ELEMENT = {"non-manifold-vertex": "vertex", "non-manifold-edge": "edge", "degenerate-face": "face",
            "duplicate-face": "face", "unreferenced-vertex": "vertex", "negative-cotan-weight": "edge"}


def _treatment(kind, laplacian):
    """What the operators (and methods) do about ``kind``, for the Laplacian in use."""
    intrinsic = laplacian == "intrinsic"
    return {
        "non-manifold-vertex": "kept as one vertex; " + (
            "the intrinsic Laplacian handles it" if intrinsic else "the cotangent Laplacian sums its fans"),
        "non-manifold-edge": ("the intrinsic Laplacian of the tufted cover handles them" if intrinsic
                              else "the cotangent Laplacian sums the weights of every face on them"),
        "degenerate-face": ("the intrinsic Laplacian's mollification gives them a positive area" if intrinsic
                            else "the cotangent Laplacian is undefined on them"),
        "duplicate-face": ("the intrinsic Laplacian treats each copy as a sheet of the tufted cover"
                           if intrinsic else "the cotangent Laplacian counts each copy"),
        "unreferenced-vertex": "they stay at their rest positions and cannot be handles "
                               "(no Laplacian entries; mass: the mean of the others)",
        "negative-cotan-weight": ("the intrinsic Delaunay Laplacian has none" if intrinsic else
                                  "the spokes ARAP energy is indefinite there; laplacian='intrinsic' "
                                  "has non-negative weights"),
    }[kind]


def _finding(kind, ids, laplacian, detail=""):
    ids = np.asarray(ids, dtype=np.int64)
    count = int(ids.shape[0])
    if ids.ndim == 2:
        shown = tuple((int(a), int(b)) for a, b in ids[:MAX_IDS])
        text = ", ".join(f"({a}, {b})" for a, b in shown) + (f", ... ({count} in all)" if count > MAX_IDS else "")
    else:
        shown = tuple(int(i) for i in ids[:MAX_IDS])
        text = _list(ids)
    msg = f"{count} {_NOUNS[kind]}{detail}: {text}; {_treatment(kind, laplacian)}"
    return Finding(kind, _ELEMENT[kind], count, shown, msg)


def _degenerate(Vs, F):
    """``(bad, angles)``: the zero-area faces (relative to their own size) and the (m, 3)
    corner angles in radians, from coordinates already scaled (``Vs``) and each face scaled
    again by its longest edge component (exact powers of two)."""
    P0, P1, P2 = Vs[F[:, 0]], Vs[F[:, 1]], Vs[F[:, 2]]
    e1, e2, e3 = P1 - P0, P2 - P0, P2 - P1
    size = np.max(np.abs(np.hstack([e1, e2, e3])), axis=1)
    exp = np.frexp(np.where(size > 0, size, 1.0))[1][:, None]
    e1, e2, e3 = np.ldexp(e1, -exp), np.ldexp(e2, -exp), np.ldexp(e3, -exp)
    cr = np.cross(e1, e2)
    dbl_area = np.linalg.norm(cr, axis=1)
    l1, l2, l3 = (np.linalg.norm(e, axis=1) for e in (e1, e2, e3))
    longest = np.maximum(np.maximum(l1, l2), l3)
    bad = (dbl_area <= 1e-12 * longest**2) | (size == 0) | (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) \
        | (F[:, 0] == F[:, 2])
    # corner angles atan2(|a × b|, a · b): accurate for slivers too
    dots = np.stack([np.einsum("ij,ij->i", e1, e2), np.einsum("ij,ij->i", -e1, e3),
                     np.einsum("ij,ij->i", e2, e3)], axis=1)
    ang = np.arctan2(dbl_area[:, None], dots)
    return bad, ang, dots, dbl_area


def diagnose(V, F, name="mesh", laplacian="auto") -> MeshDiagnosis:
    """Every finding on a triangle mesh (module docstring).

    Parameters
    ----------
    V : (n, 3) float64 array
        Finite vertex positions.
    F : (m, 3) int64 array
        Triangles with indices in ``0 .. n-1`` (checked by the caller).
    name : str
        Starts the messages.
    laplacian : {"auto", "cotan", "intrinsic"}
        The Laplacian the messages say the operators use; ``"auto"``: ``"cotan"`` where the
        mesh is clean, ``"intrinsic"`` otherwise (:attr:`MeshDiagnosis.laplacian` says which).

    Returns
    -------
    MeshDiagnosis

    Examples
    --------
    >>> import numpy as np
    >>> V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0], [5, 5, 5]])
    >>> F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    >>> d = diagnose(V, F, "tet")
    >>> d.clean, d.genus, d.n_components, [f.kind for f in d.findings]
    (False, 0, 1, ['unreferenced-vertex'])
    """
    n, m = V.shape[0], F.shape[0]
    full = {}
    Vs = np.ldexp(V, -frexp_exponent(V))
    bad_face, ang, dots, dbl_area = _degenerate(Vs, F)
    deg = np.flatnonzero(bad_face)
    full["degenerate-face"] = deg

    # a face with a repeated index is degenerate and has no edges of its own: it is left out
    # of the edges, fans, components and boundary (a face [i, i, j] would add (i, j) twice)
    distinct = (F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 0] != F[:, 2])
    Fe = F if distinct.all() else F[distinct]
    # edges: half-edge 3f + c is (Fe[f, c], Fe[f, c+1]), opposite corner c + 2
    a = Fe[:, [0, 1, 2]].ravel()
    b = Fe[:, [1, 2, 0]].ravel()
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    key = lo * n + hi
    uniq, inv, counts = np.unique(key, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    edges = np.stack([uniq // n, uniq % n], axis=1) if n else np.zeros((0, 2), np.int64)
    nm_edge = np.flatnonzero(counts > 2)
    full["non-manifold-edge"] = edges[nm_edge]
    full["_nm_edge_index"] = nm_edge
    full["_edge_inverse"] = inv

    # duplicated faces: the same three vertices as an earlier face (either orientation)
    S = np.sort(F, axis=1)
    if n < 2_000_000:
        fkey = (S[:, 0] * n + S[:, 1]) * n + S[:, 2]
        _, first = np.unique(fkey, return_index=True)
    else:  # n³ would overflow int64
        _, first = np.unique(S, axis=0, return_index=True)
    dup = np.ones(m, bool)
    dup[first] = False
    full["duplicate-face"] = np.flatnonzero(dup)

    referenced = np.bincount(F.ravel(), minlength=n) > 0
    unref = np.flatnonzero(~referenced)
    full["unreferenced-vertex"] = unref

    fans = _fans(Fe, n)
    full["non-manifold-vertex"] = np.flatnonzero(fans > 1)
    full["_fans"] = fans

    # negative cotangent weights w_e = ½ Σ cot(opposite angle) over the non-degenerate faces
    ok = ~bad_face
    with np.errstate(divide="ignore", invalid="ignore"):
        cot = dots / dbl_area[:, None]               # corners 0, 1, 2
    opp = np.where(ok[:, None], cot[:, [2, 0, 1]], 0.0)[distinct].ravel()  # half-edges 0, 1, 2
    w = 0.5 * np.bincount(inv, weights=opp, minlength=uniq.size)
    full["negative-cotan-weight"] = edges[np.flatnonzero(w < -NEGATIVE_WEIGHT)]

    # components of the faces, boundary loops, genus
    G = sp.coo_matrix((np.ones(a.size, np.int8), (a, b)), shape=(n, n))
    k_all, _ = connected_components(G, directed=False)
    n_comp = int(k_all) - unref.size
    bnd = edges[counts == 1]
    if bnd.size:
        Gb = sp.coo_matrix((np.ones(bnd.shape[0], np.int8), (bnd[:, 0], bnd[:, 1])), shape=(n, n))
        kb, _ = connected_components(Gb, directed=False)
        on = np.zeros(n, bool)
        on[bnd.ravel()] = True
        loops = int(kb) - int(n - on.sum())
    else:
        loops = 0
    manifold = not (nm_edge.size or full["non-manifold-vertex"].size or full["duplicate-face"].size)
    genus = None
    if manifold:
        chi = int(referenced.sum()) - int(uniq.size) + int(distinct.sum())
        twice = 2 * n_comp - loops - chi
        if twice >= 0 and twice % 2 == 0:
            genus = twice // 2
    smallest = float(np.degrees(ang[ok].min())) if ok.any() else float("nan")

    clean = manifold and not deg.size and not unref.size
    if laplacian == "auto":
        laplacian = "cotan" if clean else "intrinsic"
    findings = []
    for kind in KINDS:
        ids = full[kind]
        if len(ids):
            findings.append(_finding(kind, ids, laplacian))
    return MeshDiagnosis(name=name, findings=tuple(findings), n_vertices=n, n_faces=m,
                         n_components=n_comp, boundary_loops=loops, genus=genus,
                         smallest_angle=smallest, manifold=manifold, clean=clean,
                         laplacian=laplacian, _full=full)


def _fans(F, n):
    """(n,) how many fans the faces around every vertex form: the connected components of
    the corners (face, vertex) linked across the edges at that vertex. A vertex in more than
    one fan is non-manifold (two cones meeting at a point, a "bowtie")."""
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
    G = sp.coo_matrix((np.ones(int(same.sum()), np.int8), (node[:-1][same], node[1:][same])),
                      shape=(3 * m, 3 * m))
    _, fan = connected_components(G, directed=False)
    pairs = np.unique(fan.astype(np.int64) * n + corner_v)  # distinct (fan, vertex) pairs
    return np.bincount(pairs % n, minlength=n)


def strict_error(diag: MeshDiagnosis, V, F, name):
    """Today's refusal (message and order) for the first of: degenerate faces,
    non-manifold edges, unreferenced vertices, non-manifold vertices; ``None`` when there is
    none. Duplicated faces were never refused as such: in a larger mesh they make
    non-manifold edges, which are (a lone pair of faces is a closed surface and passes)."""
    from ..errors import MeshError

    full = diag._full
    bad = full["degenerate-face"]
    if bad.size:
        f = int(bad[0])
        return MeshError(f"{name}: degenerate (zero-area) faces: {_list(bad)}; face {f} is {F[f].tolist()}")
    nm = full["_nm_edge_index"]
    if nm.size:
        e = full["non-manifold-edge"][0]
        faces = np.flatnonzero((full["_edge_inverse"].reshape(-1, 3) == nm[0]).any(axis=1))
        return MeshError(
            f"{name}: non-manifold edges (shared by more than two faces): "
            f"{len(nm)} edge(s); edge ({e[0]}, {e[1]}) is shared by faces {_list(faces)}")
    unref = full["unreferenced-vertex"]
    if unref.size:
        return MeshError(f"{name}: unreferenced vertices (in no face): {_list(unref)}")
    bad = full["non-manifold-vertex"]
    if bad.size:
        v = int(bad[0])
        fans = full["_fans"]
        faces = np.flatnonzero((F == v).any(axis=1))
        return MeshError(
            f"{name}: non-manifold vertices (their faces form separate fans that share "
            f"no edge): {_list(bad)}; vertex {v} has {int(fans[v])} fans "
            f"(faces {_list(faces)}); split it into one vertex per fan")
    return None
