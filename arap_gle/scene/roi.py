"""The region of interest of a scene: the ``[roi]`` table and the handle groups that never
move (scenes/README.md, "Regions of interest").

A handle group that never moves (no transform, no keys, or only identity keys) fixes its
vertices through the ROI instead of entering the GLE system as handles: the ROI is the
complement of all unmoving groups, intersected with the region an explicit ``[roi]`` table
gives, and only the moving groups are handles. With the exact kernels the result is the
same as with the unmoving groups as hard handles (hard constraints = Dirichlet values);
the system, ``K[H, H]`` and the factorisation then follow the ROI. A scene with no unmoving
group and no ``[roi]`` has no ROI (nothing changes), and so does a scene in which no group
moves (its groups stay handles: there is nothing to edit)::

    [roi]                                   # optional; at most one of:
    select = { where = "z > 0.5" }          # any selection kind (ids, dmat, where, nearest, box)
    # grow = 3                              # k rings of edges around the moving handles
    # distance = 0.4                        # edge-path (Dijkstra) distance from the moving handles
    fixed_groups = "boundary"               # or "handles": unmoving groups stay GLE handles

On an ROI a scene's exact bi-Laplacian kernel (``penalty = "bilaplacian"``) is the whole
mesh's bi-Laplacian energy of displacements that vanish outside (``"bilaplacian_mesh"``,
:class:`~arap_gle.kernels.exact.ExactKernel`), so that fixing a group through the ROI
changes no result; ``"bilaplacian_dirichlet"`` asks for the ROI's Dirichlet bi-Laplacian
(``K₁ M_RR K₁``, the ROI eigenbasis's μ = λ² at full rank) explicitly.
"""
from __future__ import annotations

import numpy as np

from ..errors import HandleError, RoiError
from ..mesh.roi import ROI
from .context import Where, known
from .selection import select

__all__ = ["ROI_KEYS", "FIXED_GROUPS", "scene_roi", "parse_roi_table", "region_mask", "build_roi",
           "method_on_roi"]

ROI_KEYS = ("select", "grow", "distance", "fixed_groups")
_REGION_KEYS = ("select", "grow", "distance")
#: what unmoving handle groups are: the ROI's boundary (default) or GLE handles (as before ROIs)
FIXED_GROUPS = ("boundary", "handles")


def method_on_roi(params: dict, roi) -> dict:
    """The ``[method]`` parameters to use on ``roi``: an exact ``"bilaplacian"`` kernel
    becomes ``"bilaplacian_mesh"`` (module docstring), the method's default kernel too (the
    ``gle`` method's, when the table names none); anything else is unchanged."""
    kernel = params.get("kernel")
    if roi is not None and kernel is None:
        from ..methods import registry
        spec = registry.METHODS.get(params.get("name"))
        kernel = None if spec is None else spec.defaults.get("kernel")
    if roi is None or not isinstance(kernel, dict) or kernel.get("type", "exact") != "exact" \
            or kernel.get("penalty") != "bilaplacian":
        return params
    return {**params, "kernel": {**kernel, "penalty": "bilaplacian_mesh"}}


def parse_roi_table(doc, ctx: Where):
    """``(spec, fixed_groups)`` of a scene's ``[roi]`` table: ``spec`` a dict with at most
    one of ``select`` / ``grow`` / ``distance`` (empty: no region), ``fixed_groups`` one of
    :data:`FIXED_GROUPS`. Only the keys are checked here; :func:`build_roi` checks values."""
    if "roi" not in doc:
        return {}, "boundary"
    rctx = ctx.sub("[roi]")
    tab = dict(rctx.table(doc["roi"], "[roi]"))
    rctx.check_keys(tab, ROI_KEYS, "[roi]")
    mode = tab.pop("fixed_groups", "boundary")
    if mode not in FIXED_GROUPS:
        raise rctx.error(f"fixed_groups must be one of {known(FIXED_GROUPS)}, got {mode!r}")
    given = [k for k in _REGION_KEYS if k in tab]
    if len(given) > 1:
        raise rctx.error(f"give at most one of {known(_REGION_KEYS)}, not {' and '.join(given)}")
    return tab, mode


def region_mask(spec: dict, ctx: Where, mesh, seeds, base, inputs):
    """``(mask, description)`` of a region ``spec`` (:func:`parse_roi_table`; also
    ``vertices = [ids]``), or ``(None, None)`` for an empty spec. ``grow`` and ``distance``
    are around ``seeds`` (the moving handles)."""
    if not spec:
        return None, None
    kind, value = next(iter(spec.items()))
    kctx = ctx.sub(kind, sep=": ") if ctx.where else ctx.sub(f"[roi]: {kind}")
    n = mesh.n
    mask = np.zeros(n, bool)
    if kind == "select":
        ids, desc = select(value, ctx, mesh, base, inputs)
        desc = f"select {desc}"
    elif kind == "vertices":
        try:
            ids = ROI(mesh, value).vertices
        except (RoiError, ValueError) as exc:  # vertex ids: a HandleError, as for handles
            raise HandleError(f"{kctx.path}: {kctx.where}: {exc}") from None
        desc = f"vertices ({ids.size})"
    elif kind == "grow":
        k = ctx.integer(value, "grow", 0, 100000)
        ids = ROI.grow(mesh, seeds, k).vertices
        desc = f"grow = {k} rings around the moving handles"
    elif kind == "distance":
        d = ctx.number(value, "distance")
        if d < 0:
            raise ctx.error(f"distance must be >= 0, got {d}")
        ids = ROI.within(mesh, seeds, d).vertices
        desc = f"distance = {d:g} (along edges) from the moving handles"
    else:  # pragma: no cover - parse_roi_table / the session check the kind
        raise ctx.error(f"unknown region kind {kind!r} (known: {known(_REGION_KEYS + ('vertices',))})")
    mask[ids] = True
    return mask, desc


def build_roi(mesh, groups, moving, spec: dict, mode: str, ctx: Where, base, inputs):
    """``(roi, description)``: the ROI of handle groups (``moving[i]`` whether group ``i``
    moves), a region ``spec`` and ``mode`` (module docstring); ``(None, None)`` when nothing
    is fixed. Raises the scene's errors naming the group or key."""
    movers = [g for g, m in zip(groups, moving) if m]
    fixed = [g for g, m in zip(groups, moving) if not m] if mode == "boundary" else []
    if spec and not movers:
        raise ctx.sub("[roi]").error("no handle group moves, so there is nothing to edit inside the "
                                     "ROI (give a group a transform or keys)")
    if not spec and (not fixed or not movers):
        return None, None
    inside = np.ones(mesh.n, bool)
    parts = []
    for g in fixed:
        inside[g.ids] = False
    if fixed:
        parts.append(f"complement of the unmoving groups ({', '.join(g.name for g in fixed)})")
    seeds = np.concatenate([g.ids for g in movers]) if movers else np.zeros(0, np.int64)
    where = ctx
    mask, desc = region_mask(spec, ctx.sub("[roi]") if spec else ctx, mesh, seeds, base, inputs)
    if mask is not None:
        inside &= mask
        parts.append(desc)
        where = ctx.sub("[roi]").sub(next(iter(spec)), sep=": ")
    if not inside.any():
        raise where.error("empty region of interest: no vertex is both in the ROI and outside "
                          "every unmoving handle group")
    for g in (movers if mode == "boundary" else groups):
        out = np.flatnonzero(~inside[g.ids])
        if out.size:
            v = int(g.ids[out[0]])
            raise where.error(f"{g.label}: vertex {v} ({out.size} of the group's {g.ids.size} "
                              f"vertices) lies outside the region of interest; grow the ROI so "
                              f"that it holds every handle")
    if inside.all():
        return None, None
    try:
        roi = ROI(mesh, np.flatnonzero(inside))
    except RoiError as exc:  # pragma: no cover - guarded above
        raise where.error(str(exc)) from None
    return roi, "; ".join(parts)


def scene_roi(doc, ctx: Where, mesh, groups, base, inputs):
    """``(roi, description, fixed_groups, spec)`` of a scene (module docstring); ``roi`` and
    ``description`` are ``None`` for none; ``fixed_groups`` is what the unmoving groups are
    (:data:`FIXED_GROUPS`), ``spec`` the ``[roi]`` region (for sessions that recompute it)."""
    spec, mode = parse_roi_table(doc, ctx)
    roi, desc = build_roi(mesh, groups, [g.moving for g in groups], spec, mode, ctx, base, inputs)
    return roi, desc, mode, spec
