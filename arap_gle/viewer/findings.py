"""The findings of ``mesh.diagnosis`` drawn in polyscope (``arap-gle view --show-findings``,
or the panel's "show findings" box): vertices as point clouds, edges as curve networks,
faces as points at their centroids, one structure per kind of finding, named
``findings: <kind>``, following the edited positions.

:func:`finding_geometry` says what is drawn (plain arrays, so that it is tested without a
window); :class:`FindingsView` registers it.
"""
from __future__ import annotations

import numpy as np

__all__ = ["FindingsView", "finding_geometry", "FINDING_COLORS"]

#: colour of each kind of finding
FINDING_COLORS = {
    "non-manifold-vertex": (0.90, 0.10, 0.10),
    "non-manifold-edge": (0.95, 0.45, 0.05),
    "degenerate-face": (0.60, 0.10, 0.75),
    "duplicate-face": (0.10, 0.55, 0.85),
    "unreferenced-vertex": (0.25, 0.25, 0.25),
    "negative-cotan-weight": (0.85, 0.75, 0.10),
}


def finding_geometry(diagnosis, F):
    """What to draw for every finding of ``diagnosis`` (all its ids, not only the first 8).

    Parameters
    ----------
    diagnosis : MeshDiagnosis
    F : (m, 3) int array   the mesh's faces (degenerate and duplicated faces are drawn
        at their centroids)

    Returns
    -------
    list of (kind, shape, vertices, edges)
        ``shape`` is ``"points"`` or ``"curves"``; ``vertices`` (k,) vertex ids whose
        positions are the points (curves: the nodes); ``edges`` (e, 2) indices into
        ``vertices`` (curves) or None. Face findings are ``("points", faces)`` with
        ``vertices`` the (k, 3) corner ids, drawn at the corners' mean.

    Examples
    --------
    >>> import numpy as np
    >>> from arap_gle import Mesh
    >>> V = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0.0], [5, 5, 5]]
    >>> m = Mesh(V, [[0, 1, 2], [0, 3, 4]])           # a bowtie and a stray vertex
    >>> [(k, s, v.tolist()) for k, s, v, _ in finding_geometry(m.diagnosis, m.F)]
    [('non-manifold-vertex', 'points', [0]), ('unreferenced-vertex', 'points', [5])]
    """
    F = np.asarray(F, dtype=np.int64)
    out = []
    for f in diagnosis.findings:
        ids = np.asarray(diagnosis.ids(f.kind), dtype=np.int64)
        if f.element == "vertex":
            out.append((f.kind, "points", ids.reshape(-1), None))
        elif f.element == "edge":
            E = ids.reshape(-1, 2)
            nodes, local = np.unique(E, return_inverse=True)
            out.append((f.kind, "curves", nodes, local.reshape(-1, 2)))
        else:
            out.append((f.kind, "points", F[ids.reshape(-1)], None))
    return out


def _positions(U, vertices):
    return U[vertices].mean(axis=1) if vertices.ndim == 2 else U[vertices]


class FindingsView:
    """Polyscope structures of the findings (module docstring).

    Parameters
    ----------
    ps : the polyscope module (initialised)
    diagnosis : MeshDiagnosis
    F : (m, 3) faces
    U : (n, 3) positions to draw at
    radius : float   point radius and curve width, absolute
    """

    def __init__(self, ps, diagnosis, F, U, radius):
        self.ps = ps
        self.items = []
        for kind, shape, vertices, edges in finding_geometry(diagnosis, F):
            name = f"findings: {kind}"
            X = _positions(np.asarray(U, dtype=np.float64), vertices)
            if shape == "points":
                s = ps.register_point_cloud(name, X)
                s.set_radius(radius, relative=False)
            else:
                s = ps.register_curve_network(name, X, edges)
                s.set_radius(0.5 * radius, relative=False)
            s.set_color(FINDING_COLORS[kind])
            self.items.append((name, shape, vertices, s))
        self.enabled = True

    @property
    def names(self):
        return [name for name, *_ in self.items]

    def update(self, U):
        """Move every structure to positions ``U`` (n, 3)."""
        U = np.asarray(U, dtype=np.float64)
        for _, shape, vertices, s in self.items:
            X = _positions(U, vertices)
            if shape == "points":
                s.update_point_positions(X)
            else:
                s.update_node_positions(X)

    def set_enabled(self, on: bool):
        self.enabled = bool(on)
        for *_, s in self.items:
            s.set_enabled(self.enabled)

    def remove_all(self):
        for name, shape, _, _ in self.items:
            if shape == "points":
                if self.ps.has_point_cloud(name):
                    self.ps.remove_point_cloud(name)
            elif self.ps.has_curve_network(name):
                self.ps.remove_curve_network(name)
        self.items = []
