"""The edited mesh as polyscope draws it: one surface mesh, or, when an ROI is small on a
large mesh, two (the ROI split).

``update_vertex_positions`` costs about 2 ms at 41k vertices and 10 ms at 164k on this
project's machines (polyscope 2.6.1; ``buffer.update_data`` is no substitute: the normals
go stale). With an ROI the vertices outside it never move, so the split registers the
faces without an ROI vertex once as a static mesh and the faces touching the ROI as a
small dynamic mesh, and a frame updates only the latter (0.2 ms for a 5k ROI; the same
picture with flat shading). Quantities are drawn on both parts; picks on either map back
to the mesh's vertex ids. Positions go to polyscope as float64 C-contiguous arrays: float32
or Fortran-ordered ones were no faster at 41k (measured, polyscope 2.6.1). Registering is
what costs (a whole mesh and its quantities): :meth:`MeshView.set_roi` runs only when the
session's ROI object changes, which a gizmo move of a group that moves already does not do.
"""
from __future__ import annotations

import numpy as np

__all__ = ["MeshView", "SPLIT_MIN_VERTICES", "SPLIT_MAX_FRACTION"]

#: split only meshes at least this large ...
SPLIT_MIN_VERTICES = 20_000
#: ... whose ROI faces touch at most this fraction of the vertices
SPLIT_MAX_FRACTION = 0.25


class MeshView:
    """Polyscope structures of one mesh named ``name`` (``name (fixed part)`` for the static
    part of a split).

    Parameters
    ----------
    ps : the polyscope module (initialised)
    name : str
    V : (n, 3) rest positions, F : (m, 3) faces
    color : RGB of the surface
    """

    def __init__(self, ps, name, V, F, color):
        self.ps, self.name, self.color = ps, name, tuple(color)
        self.V = np.asarray(V, dtype=np.float64)
        self.F = np.asarray(F, dtype=np.int64)
        self.n = self.V.shape[0]
        self.split = False
        self.dyn_v = None
        self.quantities = {}
        self._register(None)

    @property
    def static_name(self):
        return f"{self.name} (fixed part)"

    def _mesh(self, name, V, F):
        sm = self.ps.register_surface_mesh(name, V, F, color=self.color, smooth_shade=False,
                                           edge_width=0.0)
        sm.set_selection_mode("vertices_only")
        return sm

    def _register(self, roi):
        ps = self.ps
        for nm in (self.name, self.static_name):
            if ps.has_surface_mesh(nm):
                ps.remove_surface_mesh(nm)
        U = getattr(self, "U", self.V)
        self.split, self.static, self.dyn_v = False, None, None
        if roi is not None and self.n >= SPLIT_MIN_VERTICES:
            inside = np.zeros(self.n, dtype=bool)
            inside[roi] = True
            dyn_f = inside[self.F].any(axis=1)
            dyn_v = np.unique(self.F[dyn_f])
            if dyn_v.size <= SPLIT_MAX_FRACTION * self.n:
                remap = np.full(self.n, -1, dtype=np.int64)
                remap[dyn_v] = np.arange(dyn_v.size)
                self.static = self._mesh(self.static_name, U, self.F[~dyn_f])
                self.sm = self._mesh(self.name, U[dyn_v], remap[self.F[dyn_f]])
                self.split, self.dyn_v = True, dyn_v
                # what a pick on each part means (arap_gle.viewer.picking)
                self.parts = {self.name: (dyn_v, remap[self.F[dyn_f]]),
                              self.static_name: (None, self.F[~dyn_f])}
        if not self.split:
            self.sm = self._mesh(self.name, U, self.F)
            self.parts = {self.name: (None, self.F)}
        self.U = U
        for qname, (kind, values, kw) in list(self.quantities.items()):
            self._add(qname, kind, values, kw)

    def set_roi(self, roi):
        """Register the full mesh, or the split when ``roi`` (vertex ids or ``None``) pays for it."""
        self._register(roi)

    def update(self, U):
        """Draw positions ``U`` (n, 3); with the split only the ROI part is sent."""
        U = np.asarray(U, dtype=np.float64)
        self.U = U
        if self.split:
            self.sm.update_vertex_positions(U[self.dyn_v])
        else:
            self.sm.update_vertex_positions(U)

    def vertex_of(self, pick, clouds=None):
        """The mesh vertex of a polyscope ``PickResult`` (a vertex, the nearest corner of a
        face, or a point of ``clouds``: name → mesh ids), or ``None``
        (:func:`arap_gle.viewer.picking.vertex_of_pick`)."""
        from .picking import vertex_of_pick

        return vertex_of_pick(pick, self.parts, clouds)

    # ---------------------------------------------------------------- quantities
    def _add(self, qname, kind, values, kw):
        parts = [(self.sm, self.dyn_v if self.split else slice(None))]
        if self.split:
            parts.append((self.static, slice(None)))
        for sm, rows in parts:
            if kind == "scalar":
                sm.add_scalar_quantity(qname, values[rows], defined_on="vertices", **kw)
            else:
                sm.add_color_quantity(qname, values[rows], defined_on="vertices", **kw)

    def set_scalar(self, qname, values, **kw):
        """A per-vertex scalar quantity (``enabled``, ``cmap``, ``vminmax`` ... as polyscope's)."""
        values = np.asarray(values, dtype=np.float64)
        self.quantities[qname] = ("scalar", values, kw)
        self._add(qname, "scalar", values, kw)

    def set_colors(self, qname, rgb, **kw):
        """A per-vertex colour quantity ((n, 3) in [0, 1])."""
        rgb = np.asarray(rgb, dtype=np.float64)
        self.quantities[qname] = ("color", rgb, kw)
        self._add(qname, "color", rgb, kw)

    def remove(self, qname):
        if self.quantities.pop(qname, None) is not None:
            self.sm.remove_quantity(qname)
            if self.split:
                self.static.remove_quantity(qname)

    def enable_only(self, qname):
        """Show quantity ``qname`` (``None``: the plain surface); polyscope shows one colour
        quantity per mesh, so the others are switched off."""
        for q, (kind, values, kw) in self.quantities.items():
            if kw.get("enabled", False) != (q == qname):
                kw = {**kw, "enabled": q == qname}
                self.quantities[q] = (kind, values, kw)
                self._add(q, kind, values, kw)

    def set_transform(self, T):
        """Place the drawn mesh by a 4×4 model matrix (the "compare beside" copy)."""
        self.sm.set_transform(T)
        if self.split:
            self.static.set_transform(T)

    def drawn(self, ids):
        """The positions polyscope holds (float32 host copy) for vertices ``ids``; tests
        compare them with the session's."""
        ids = np.asarray(ids, dtype=np.int64)
        out = np.empty((ids.size, 3))
        if self.split:
            local = np.full(self.n, -1, dtype=np.int64)
            local[self.dyn_v] = np.arange(self.dyn_v.size)
        dbuf = self.sm.get_buffer("vertexPositions")
        sbuf = self.static.get_buffer("vertexPositions") if self.split else None
        for k, v in enumerate(ids.tolist()):
            if self.split and local[v] < 0:
                out[k] = sbuf.get_value(v).as_tuple()
            else:
                out[k] = dbuf.get_value(int(local[v]) if self.split else v).as_tuple()
        return out

    def remove_all(self):
        for nm in (self.name, self.static_name):
            if self.ps.has_surface_mesh(nm):
                self.ps.remove_surface_mesh(nm)
