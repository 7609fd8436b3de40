"""An interactive editing session without any GUI: what ``arap-gle view`` edits, what its
action scripts replay, and what tests drive.

A :class:`Session` is made from a scene and holds the method parameters (and the one
solver they make), the time ``t``, per-group transform overrides, added or removed
handle groups, the region of interest, the current positions ``U`` and the last result.
Every action validates its input first and raises the scene loader's errors
(:class:`~arap_gle.errors.SceneError` for scene-like input, with the scene file and the
action in the message; :class:`~arap_gle.errors.HandleError` for vertex ids;
``ValueError`` from ``make_solver`` for method parameters); a failed action leaves the
session as it was.

Solving is incremental: an action that changes the handles or their targets starts a new
run of the same solver, warm-started from the current positions (for the editor a handle
set it has seen costs no factorisation), and :meth:`Session.step` advances the current run
within a time budget, so a viewer calls it once per frame and the solve goes on
converging while nobody touches anything. When only the targets move (a group's transform
or the time changes, the same handle vertices, the same solver and ROI) and the run can take
new targets (the editor's :meth:`~arap_gle.methods.editor.EditRun.retarget`), the current run
goes on with them instead of a new one (``stats["retargeted"]``): no new start, no new local
step of the positions. What the viewer's mouse does to the handles and the region of
interest is a set of actions too (:meth:`Session.add_group` with a ``brush``,
:meth:`Session.add_vertices`, :meth:`Session.remove_vertices`, :meth:`Session.grow_group`,
:meth:`Session.grow_roi`, :meth:`Session.paint_roi`; the brush:
:mod:`arap_gle.viewer.brush`), so scripts replay them and saved scenes hold their result.
A viewer's per-frame step asks for ``defer_local``: the editor's run (without Anderson
acceleration) then ends the frame's last iteration after its global step,
and its local step is made when the run goes on or its result is asked for.

Examples
--------
>>> import numpy as np
>>> from arap_gle.scene.data import shipped_scene
>>> s = Session(shipped_scene("knight"), method={"name": "arap", "iterations": 5})
>>> [g.name for g in s.groups]
['head', 'foot1', 'foot2']
>>> M = np.eye(4); M[1, 3] = 0.05
>>> s.set_group_transform("head", M)
>>> res = s.step()                      # to the method's iteration limit
>>> res.iterations, bool(res.handle_residual < 1e-12)
(5, True)
>>> s.set_group_transform("haed", M)
Traceback (most recent call last):
...
arap_gle.errors.SceneError: ...knight.toml: set_group_transform: unknown group 'haed' (did you mean 'head'?); groups: head, foot1, foot2
"""
from __future__ import annotations

import dataclasses
import json
import math
import time
from pathlib import Path

import numpy as np

from ..errors import HandleError, MeshError, SceneError
from ..handles import check_handle_ids
from ..scene.context import Where
from ..scene.loader import check_matrix, check_method_table, load_scene
from ..scene.model import HandleGroup, Scene
from ..scene.roi import build_roi
from ..scene.selection import select as select_vertices
from ..scene.solve import solver_for, with_dynamics
from ..validate import check_number, is_number, suggest

__all__ = ["Session", "equivalent_kernel", "EQUIVALENT_KERNELS"]

#: iterations asked of a run when only a time budget (or nothing) limits a step
_MANY = 1 << 40
#: solvers kept per session (switching back to recent parameters costs no rebuild)
_SOLVERS_KEPT = 3


#: the kinds of region :meth:`Session.set_roi` takes (one at a time)
ROI_KINDS = ("vertices", "select", "grow", "distance")


#: method without a kernel object → the exact kernel it is equivalent to (hard constraints)
EQUIVALENT_KERNELS = {"arap": "gradient", "libigl-arap": "gradient", "gradient": "gradient",
                      "naive-laplacian": "bilaplacian"}


def equivalent_kernel(mesh, name: str):
    """The kernel a method without a kernel object is equivalent to, as
    :meth:`Session.influence` shows it: classic ``arap``, ``libigl-arap`` and ``gradient``
    are GLE with the exact gradient kernel (hard constraints), ``naive-laplacian`` with the
    exact bi-Laplacian kernel (:data:`EQUIVALENT_KERNELS`). ``None`` for another method."""
    from ..kernels.exact import ExactKernel

    kind = EQUIVALENT_KERNELS.get(name)
    return None if kind is None else ExactKernel(mesh, kind)


def _key(params: dict) -> str:
    return json.dumps(params, sort_keys=True, default=repr)


def _as_given(resolved: dict, table: dict) -> dict:
    """The solver's resolved parameters (defaults filled) in the terms of the table the user
    gave: on an ROI an exact ``"bilaplacian"`` kernel runs as ``"bilaplacian_mesh"``
    (:func:`arap_gle.scene.roi.method_on_roi`), and the session keeps saying what was asked."""
    out = dict(resolved)
    given, ran = table.get("kernel"), resolved.get("kernel")
    if given is None:  # the method's default kernel, which method_on_roi fills on an ROI too
        from ..methods import registry
        spec = registry.METHODS.get(table.get("name"))
        given = None if spec is None else spec.defaults.get("kernel")
    if isinstance(given, dict) and isinstance(ran, dict) and given.get("penalty") != ran.get("penalty"):
        out["kernel"] = {**ran, "penalty": given.get("penalty")}
    return out


def _roi_key(roi):
    return None if roi is None else roi.key


def _affine(M, rest):
    # a finite matrix can still overflow; the targets' check (check_handles) names it
    with np.errstate(over="ignore", invalid="ignore"):
        return rest @ M[:3, :3].T + M[:3, 3]


class Session:
    """An editing session on a scene (module docstring).

    Parameters
    ----------
    scene : Scene, or a path to a scene file
    method : dict, optional
        A ``[method]`` table to use instead of the scene's.
    t : float in [0, 1]
        The time of the scene's handle motion (default 1: what ``run_scene`` solves for
        one frame).

    Attributes
    ----------
    scene : Scene            as loaded (never changed)
    mesh : Mesh
    params : dict            the method's parameters, validated, defaults filled
    solver : Solver          made once per parameters (:func:`make_solver`)
    t : float
    groups : list of HandleGroup   the current handle groups (copies of the scene's, plus
                             added ones)
    overrides : dict         group name → 4×4 transform replacing its motion
    roi : (k,) int64 array or None   the free vertices (None: the whole mesh), from the
                             groups that do not move (unless the scene keeps them handles,
                             ``[roi] fixed_groups = "handles"``) and the region
                             (:meth:`set_roi`, or the scene's ``[roi]``), as ``run_scene``
                             makes it
    U : (n, 3) array         current positions
    result : EditResult or None      the current run's result so far
    revision : int           grows with every change of handles, targets or method
    camera : dict or None    the ``[view]`` table written by :meth:`save_scene`
    """

    def __init__(self, scene, method=None, t=1.0):
        if not isinstance(scene, Scene):
            scene = load_scene(scene)
        self.scene = scene
        self.mesh = scene.mesh
        self.camera = dict(scene.camera) if scene.camera else None
        self.groups = [dataclasses.replace(g, ids=g.ids.copy(), keys=list(g.keys)) for g in scene.groups]
        self.overrides = {}
        self.fixed_groups = scene.fixed_groups
        self._roi_spec = dict(scene.roi_spec)
        self._roi_obj = self._roi_for(self.groups, self.overrides, self._roi_spec, self._ctx("Session"))
        self.roi = None if self._roi_obj is None else self._roi_obj.vertices
        self.t = self._check_t(t, self._ctx("Session"))
        self.U = self.mesh.V.copy()
        self._result, self._result_due = None, False
        self.revision = 0
        self._solvers = {}
        self._iter_seconds = None
        self.stats = {"iterations": 0, "seconds": 0.0, "ms_per_iteration": float("nan"),
                      "step_seconds": 0.0, "begin_seconds": 0.0, "retargeted": False}
        table = scene.method if method is None else method
        params = self._check_params(table, self._ctx("[method]" if method is None else "Session(method)"))
        self.solver = self._solver_for(params, self._roi_obj)
        self.params = _as_given(self.solver.params, params)
        self._run = None
        self._restart()

    # ------------------------------------------------------------ helpers
    def _ctx(self, action) -> Where:
        return Where(self.scene.path, action)

    def _handle_error(self, ctx, exc):
        return HandleError(f"{ctx.path}: {ctx.where}: {exc}")

    @staticmethod
    def _check_t(t, ctx):
        if not is_number(t) or not math.isfinite(float(t)) or not 0.0 <= float(t) <= 1.0:
            raise ctx.error(f"time t must be a number in [0, 1], got {t!r}")
        return float(t)

    def _group_index(self, name, ctx) -> int:
        names = [g.name for g in self.groups]
        if not isinstance(name, str):
            raise ctx.error(f"a group is named by a string, got {name!r}; groups: {', '.join(names)}")
        if name not in names:
            raise ctx.error(f"unknown group {name!r}{suggest(name, names)}; groups: {', '.join(names)}")
        return names.index(name)

    def _check_params(self, table, ctx) -> dict:
        return check_method_table(table, ctx)

    def _solver_for(self, params, roi=None):
        """A solver for ``params`` on ``roi`` (an ROI or ``None``): kept ones are reused."""
        key = _key({"params": params, "roi": _roi_key(roi)})
        if key in self._solvers:
            self._solvers[key] = self._solvers.pop(key)  # most recent last
            return self._solvers[key]
        try:
            # as run_scene's, on the ROI, with the scene's time steps
            solver = solver_for(self.mesh, with_dynamics(params, self.scene.dynamics, f"{self.scene.path}: "),
                                roi)
        except ValueError as exc:
            if isinstance(exc, (SceneError, HandleError, MeshError)):
                raise
            raise SceneError(f"{self.scene.path}: [method] \"{params.get('name')}\": {exc}") from exc
        self._solvers[key] = solver
        while len(self._solvers) > _SOLVERS_KEPT:
            self._solvers.pop(next(iter(self._solvers)))
        return solver

    # ------------------------------------------------------------ current handles
    def group(self, name) -> HandleGroup:
        """The current group ``name`` (SceneError with a suggestion if there is none)."""
        return self.groups[self._group_index(name, self._ctx("group"))]

    def group_transform(self, name) -> np.ndarray:
        """The 4×4 target transform of group ``name`` now: its override, else its motion at
        :attr:`t`."""
        g = self.groups[self._group_index(name, self._ctx("group_transform"))]
        return self._transform_of(g, self.overrides, self.t)

    @staticmethod
    def _transform_of(g, overrides, t):
        M = overrides.get(g.name)
        return np.array(M, dtype=np.float64) if M is not None else g.transform(t)

    def handles(self) -> np.ndarray:
        """The solver's handle vertex ids: the groups' in order (with an ROI whose boundary
        are the unmoving groups, the moving groups only)."""
        return self._constraints(self.groups, self.overrides, self.t, self._roi_obj)[0]

    def targets(self) -> np.ndarray:
        """(l, 3) targets of :meth:`handles`."""
        return self._constraints(self.groups, self.overrides, self.t, self._roi_obj)[1]

    @staticmethod
    def _moving(groups, overrides):
        """Whether each group moves: its scene motion, or an override."""
        return [g.moving or g.name in overrides for g in groups]

    def _constraints(self, groups, overrides, t, roi):
        V = self.mesh.V
        if roi is not None and self.fixed_groups == "boundary":
            groups = [g for g, m in zip(groups, self._moving(groups, overrides)) if m]
        H = [g.ids for g in groups]
        C = [_affine(self._transform_of(g, overrides, t), V[g.ids]) for g in groups]
        return np.concatenate(H).astype(np.int64), np.vstack(C)

    def _roi_for(self, groups, overrides, spec, ctx):
        """The ROI of these groups and region ``spec`` (:func:`arap_gle.scene.roi.build_roi`)."""
        roi, _ = build_roi(self.mesh, groups, self._moving(groups, overrides), spec, self.fixed_groups,
                           ctx, Path(self.scene.path).resolve().parent, [])
        return roi

    # ------------------------------------------------------------ transactions
    def _apply(self, ctx, **changes):
        """Begin a run for the state with ``changes`` (groups, overrides, t, roi, solver,
        U) and commit it only if beginning works; otherwise raise and change nothing. When
        only the targets change and the current run can take them (:meth:`_retargets`), it
        goes on with them instead."""
        state = {"groups": self.groups, "overrides": self.overrides, "t": self.t,
                 "solver": self.solver, "U": self.U, "roi_spec": self._roi_spec, "params": self.params}
        state.update(changes)
        roi = self._roi_obj
        # the ROI depends on the groups, the region and which groups move (the names with an
        # override, beside the scene's motion), not on the transforms' values
        same_movers = ("groups" not in changes and "roi_spec" not in changes
                       and set(state["overrides"]) == set(self.overrides))
        if any(k in changes for k in ("groups", "overrides", "roi_spec")) and not same_movers:
            roi = self._roi_for(state["groups"], state["overrides"], state["roi_spec"], ctx)
            if _roi_key(roi) == _roi_key(self._roi_obj):
                roi = self._roi_obj  # the same region: keep its object (and what is drawn of it)
        if "solver" not in changes and _roi_key(roi) != _roi_key(self._roi_obj):
            state["solver"] = self._solver_for(state["params"], roi)  # the ROI's bases
        if roi is not None and _roi_key(roi) != _roi_key(self._roi_obj):
            U = np.array(state["U"], dtype=np.float64, copy=True)
            U[roi.fixed] = self.mesh.V[roi.fixed]  # outside the ROI: the rest pose
            state["U"] = U
        H, C = self._constraints(state["groups"], state["overrides"], state["t"], roi)
        t0 = time.perf_counter()
        retarget = self._retargets(changes, state, roi, H, C)
        try:
            if retarget:
                run = self._run
                run.retarget(C, handles=H)  # validates first: raises with the run unchanged
            else:
                run = state["solver"].begin(H, C, init=state["U"])
        except (SceneError, HandleError, MeshError) as exc:
            raise type(exc)(f"{ctx.path}: {ctx.where}: {exc}") from exc
        except ValueError as exc:
            raise SceneError(f"{ctx.path}: {ctx.where}: {exc}") from exc
        begin = time.perf_counter() - t0
        self.groups, self.overrides, self.t = state["groups"], state["overrides"], state["t"]
        self._roi_obj, self._roi_spec = roi, state["roi_spec"]
        self.roi = None if roi is None else roi.vertices
        if state["solver"] is not self.solver:
            self._iter_seconds = None
        self.solver, self.U = state["solver"], state["U"]
        self.params = _as_given(self.solver.params, state["params"])
        self._run, self._result, self._result_due = run, None, False
        self.revision += 1
        self.stats = {"iterations": 0, "seconds": 0.0, "ms_per_iteration": float("nan"),
                      "step_seconds": 0.0, "begin_seconds": begin, "retargeted": retarget}

    def _retargets(self, changes, state, roi, H, C=None) -> bool:
        """Whether the change to ``state`` moves only the targets of the current run's
        handles (same solver, ROI and positions) and the run can take new targets
        (a ``retarget`` method; the editor's run, :meth:`EditRun.same_handles
        <arap_gle.methods.editor.EditRun.same_handles>`); other runs (direct methods, classic
        ARAP) begin anew. A run begun but never stepped begins anew too: a new run starts
        from the positions with the handles at their new targets, as a solve does."""
        run = self._run
        if run is None or "solver" in changes or "U" in changes or state["solver"] is not self.solver:
            return False
        if not (getattr(run, "iterations", 0) or getattr(run, "retargets", 0)):
            return False
        if roi is not self._roi_obj or not hasattr(run, "retarget"):
            return False
        same = getattr(run, "same_handles", None)
        # the targets too: a run whose fixed groups are its boundary retargets only while
        # they stay at rest
        return bool(same is not None and same(H, targets=C))

    def _restart(self):
        self._apply(self._ctx("Session"))

    # ------------------------------------------------------------ actions
    def set_method(self, params: dict):
        """Use the method of the ``[method]`` table ``params`` (a dict with ``name``).

        The solver is made once per parameters (and kept for switching back); the new run
        starts from the current positions.

        Raises
        ------
        SceneError
            Unknown method or parameter name (with a suggestion), or a bad value (the
            ``ValueError`` of ``make_solver``, as a SceneError naming the method).
        """
        ctx = self._ctx("set_method")
        table = self._check_params(params, ctx)
        solver = self._solver_for(table, self._roi_obj)
        self._apply(ctx, solver=solver, params=table)

    def set_time(self, t: float):
        """Move the scene's handle motion to time ``t`` ∈ [0, 1] (overridden groups keep their
        override)."""
        ctx = self._ctx("set_time")
        self._apply(ctx, t=self._check_t(t, ctx))

    def set_group_transform(self, name: str, matrix):
        """Replace group ``name``'s target transform by ``matrix`` (4×4 or 3×4, last row
        ``[0, 0, 0, 1]``; list of rows or array) until :meth:`reset_group`."""
        ctx = self._ctx("set_group_transform")
        i = self._group_index(name, ctx)
        m = np.asarray(matrix).tolist() if isinstance(matrix, np.ndarray) else matrix
        M = check_matrix(m, ctx.sub("matrix"))
        self._apply(ctx, overrides={**self.overrides, self.groups[i].name: M})

    def reset_group(self, name: str):
        """Give group ``name`` its scene motion back (drop its override)."""
        ctx = self._ctx("reset_group")
        self._group_index(name, ctx)
        self._apply(ctx, overrides={k: v for k, v in self.overrides.items() if k != name})

    def add_group(self, vertex_ids=None, name=None, select=None, brush=None):
        """Add a handle group that stays at rest until it is given a transform.

        Parameters
        ----------
        vertex_ids : sequence of int, optional
        select : dict, optional
            Instead of ``vertex_ids``: a ``select`` table of the scene format.
        brush : dict, optional
            Instead of ``vertex_ids``: a brush table, ``{"radius": r, "center": v}`` or
            ``{"radius": r, "point": [x, y, z]}`` (:meth:`brush`).
        name : str, optional
            Default ``"#k"`` with the first free ``k`` from the group count + 1.

        Returns
        -------
        str, the group's name.

        Raises
        ------
        HandleError
            Vertex ids out of range, repeated, or already in a group.
        SceneError
            Both or neither of ``vertex_ids`` / ``select``, a bad ``select`` table, a name
            that is not a string or is taken.
        """
        ctx = self._ctx("add_group")
        if sum(x is not None for x in (vertex_ids, select, brush)) != 1:
            raise ctx.error("give the vertices as vertex ids, a select table or a brush (one of them)")
        if brush is not None:
            ids = self._brush_ids(brush, ctx)
            desc = f"ids ({ids.size})"
        elif select is not None:
            ids, desc = select_vertices(select, ctx, self.mesh, Path(self.scene.path).resolve().parent, [])
        else:
            try:
                ids = check_handle_ids(list(vertex_ids) if not isinstance(vertex_ids, np.ndarray)
                                       else vertex_ids, self.mesh.n)
            except (HandleError, TypeError) as exc:
                raise self._handle_error(ctx, exc) from None
            desc = f"ids ({ids.size})"
        owner = {int(v): g.name for g in self.groups for v in g.ids}
        taken = [int(v) for v in ids if int(v) in owner]
        if taken:
            raise HandleError(f"{ctx.path}: {ctx.where}: vertex {taken[0]} is already in group "
                              f"'{owner[taken[0]]}' ({len(taken)} shared vertices)")
        names = [g.name for g in self.groups]
        if name is None:
            k = len(self.groups) + 1
            while f"#{k}" in names:
                k += 1
            name = f"#{k}"
        elif not isinstance(name, str) or not name:
            raise ctx.error(f"name must be a non-empty string, got {name!r}")
        elif name in names:
            raise ctx.error(f"the name '{name}' is already used by a group")
        index = max((g.index for g in self.groups), default=0) + 1
        g = HandleGroup(name=name, index=index, ids=ids, center=self.mesh.V[ids].mean(axis=0),
                        keys=[], selection=desc)
        self._apply(ctx, groups=self.groups + [g])
        return name

    def remove_group(self, name: str):
        """Remove group ``name`` (its vertices become free). The last group cannot go."""
        ctx = self._ctx("remove_group")
        i = self._group_index(name, ctx)
        if len(self.groups) == 1:
            raise ctx.error(f"cannot remove '{name}': a scene needs at least one handle group")
        groups = self.groups[:i] + self.groups[i + 1:]
        self._apply(ctx, groups=groups, overrides={k: v for k, v in self.overrides.items() if k != name})

    def set_roi(self, vertices=None, grow=None, distance=None, select=None):
        """Restrict the edit to a region of interest; vertices outside keep their rest
        positions. At most one of ``vertices`` (ids), ``select`` (a ``select`` table),
        ``grow`` (rings of edges around the moving handles), ``distance`` (along edges,
        from the moving handles): the scene's ``[roi]`` kinds; none: no region (the groups
        that do not move still fix their vertices, as in a scene). The ROI is made as
        ``run_scene`` makes it (:func:`arap_gle.scene.roi.build_roi`), so the solver gets
        the ROI's own bases; the current positions outside it go back to rest.

        Raises
        ------
        SceneError
            Two kinds at once, a bad value or selection, an empty ROI, a handle outside it.
        """
        ctx = self._ctx("set_roi")
        spec = {k: v for k, v in (("vertices", vertices), ("grow", grow), ("distance", distance),
                                  ("select", select)) if v is not None}
        if len(spec) > 1:
            raise ctx.error(f"give one ROI kind, not {' and '.join(spec)} (kinds: {', '.join(ROI_KINDS)})")
        if isinstance(spec.get("vertices"), np.ndarray):
            spec["vertices"] = spec["vertices"].tolist()
        self._apply(ctx, roi_spec=spec)

    # ------------------------------------------------------------ editing handles and the ROI
    # (issue 23 step 4: what the mouse does in the window; each is a --script verb too)
    def brush(self, radius, center=None, point=None) -> np.ndarray:
        """The vertices within ``radius`` of vertex ``center`` or of the rest-surface point
        closest to ``point``, along the rest mesh's edges (:mod:`arap_gle.viewer.brush`).
        Changes nothing.

        Raises
        ------
        SceneError
            A radius that is not > 0, neither or both of center / point, an empty brush.
        HandleError
            ``center`` out of range.
        """
        spec = {"radius": radius}
        spec.update({k: v for k, v in (("center", center), ("point", point)) if v is not None})
        return self._brush_ids(spec, self._ctx("brush"))

    def _brush_ids(self, spec, ctx) -> np.ndarray:
        from .brush import brush_vertices, check_brush

        try:
            r, c, p = check_brush(spec, self.mesh.n)
            return brush_vertices(self.mesh, r, center=c, point=p)
        except HandleError as exc:
            raise self._handle_error(ctx, exc) from None
        except ValueError as exc:
            raise ctx.error(str(exc)) from None

    def _vertices_of(self, ctx, ids=None, brush=None) -> np.ndarray:
        """Sorted unique ids of ``ids`` (vertex ids, checked) or of a ``brush`` table (one of
        them)."""
        if (ids is None) == (brush is None):
            raise ctx.error("give the vertices either as ids or as a brush table (one of them)")
        if brush is not None:
            return self._brush_ids(brush, ctx)
        try:
            H = check_handle_ids(list(ids) if not isinstance(ids, np.ndarray) else ids, self.mesh.n)
        except (HandleError, TypeError) as exc:
            raise self._handle_error(ctx, exc) from None
        return np.sort(H)

    def _owners(self, skip=None) -> np.ndarray:
        """(n,) index of the group holding each vertex (-1: none), leaving out group ``skip``."""
        own = np.full(self.mesh.n, -1, dtype=np.int64)
        for k, g in enumerate(self.groups):
            if k != skip:
                own[g.ids] = k
        return own

    def _with_ids(self, i, ids, ctx):
        """Apply the groups with group ``i``'s vertices replaced by ``ids`` (sorted). A group
        that does not move gets the new vertices' centroid as its centre (where its gizmo
        sits); a moving one keeps its centre, about which its motion rotates and scales."""
        g = self.groups[i]
        moving = g.moving or g.name in self.overrides
        center = g.center if moving else self.mesh.V[ids].mean(axis=0)
        new = dataclasses.replace(g, ids=np.asarray(ids, dtype=np.int64), center=center,
                                  selection=f"ids ({len(ids)})")
        self._apply(ctx, groups=self.groups[:i] + [new] + self.groups[i + 1:])

    def add_vertices(self, group, ids=None, brush=None) -> int:
        """Add vertices to group ``group``: ``ids`` (clicked vertices) or a ``brush`` table
        (``{"radius": r, "center": v}`` or ``{"radius": r, "point": [x, y, z]}``). Vertices
        already in the group are kept once. Returns how many were added.

        Raises
        ------
        HandleError
            A vertex id out of range or repeated; a vertex already in another group.
        SceneError
            An unknown group, an empty or bad brush, nothing new to add.
        """
        ctx = self._ctx("add_vertices")
        i = self._group_index(group, ctx)
        new = self._vertices_of(ctx, ids, brush)
        own = self._owners(skip=i)[new]
        if (own >= 0).any():
            k = int(np.flatnonzero(own >= 0)[0])
            raise HandleError(f"{ctx.path}: {ctx.where}: vertex {int(new[k])} is already in group "
                              f"'{self.groups[own[k]].name}' ({int((own >= 0).sum())} such vertices); "
                              f"a vertex belongs to one group")
        ids_now = self.groups[i].ids
        merged = np.union1d(ids_now, new)
        if merged.size == ids_now.size:
            raise ctx.error(f"nothing to add: every vertex given is already in group '{group}'")
        self._with_ids(i, merged, ctx)
        return int(merged.size - ids_now.size)

    def remove_vertices(self, group, ids=None, brush=None) -> int:
        """Remove vertices from group ``group`` (``ids`` or a ``brush``, as
        :meth:`add_vertices`); they become free. Returns how many were removed.

        Raises
        ------
        HandleError
            An id out of range or not in the group.
        SceneError
            An unknown group, an empty brush or one holding no vertex of the group, a removal
            that would empty the group (remove the group instead).
        """
        ctx = self._ctx("remove_vertices")
        i = self._group_index(group, ctx)
        g = self.groups[i]
        gone = self._vertices_of(ctx, ids, brush)
        inside = np.isin(gone, g.ids)
        if ids is not None and not inside.all():
            v = int(gone[~inside][0])
            raise HandleError(f"{ctx.path}: {ctx.where}: vertex {v} is not in group '{g.name}'")
        if not inside.any():
            raise ctx.error(f"the brush holds no vertex of group '{g.name}'")
        keep = np.setdiff1d(g.ids, gone)
        if keep.size == 0:
            raise ctx.error(f"removing every vertex of group '{g.name}' would leave it empty; "
                            f"use remove_group")
        self._with_ids(i, keep, ctx)
        return int(g.ids.size - keep.size)

    def grow_group(self, group, rings=1) -> int:
        """Grow group ``group`` by ``rings`` rings of edges (:meth:`ROI.grow
        <arap_gle.mesh.roi.ROI.grow>`); vertices of other groups are not taken (the growth
        stops at them). Returns how many vertices were added.

        Raises
        ------
        SceneError
            An unknown group, ``rings`` not a whole number >= 1, nothing to add.
        """
        from ..mesh.roi import ROI

        ctx = self._ctx("grow_group")
        i = self._group_index(group, ctx)
        k = check_number(rings, "rings", lo=1, integer=True, error=ctx.error)
        g = self.groups[i]
        grown = ROI.grow(self.mesh, g.ids, k).vertices
        grown = grown[self._owners(skip=i)[grown] < 0]
        if grown.size == g.ids.size:
            raise ctx.error(f"group '{g.name}' cannot grow: no free vertex within {k} ring(s)")
        self._with_ids(i, grown, ctx)
        return int(grown.size - g.ids.size)

    def _roi_now(self) -> np.ndarray:
        """The ROI's vertices as a mask: the current ROI; with none, every vertex if a
        region is set (it covers the mesh), else none."""
        mask = np.zeros(self.mesh.n, dtype=bool)
        if self.roi is not None:
            mask[self.roi] = True
        elif self._roi_spec:
            mask[:] = True
        return mask

    def grow_roi(self, rings=1):
        """Grow the region of interest by ``rings`` rings of edges; the region becomes that
        vertex list (``set_roi(vertices=...)``), saved as such.

        Raises
        ------
        SceneError
            No ROI to grow, or one that cannot grow (bounded by the unmoving groups
            everywhere); ``rings`` not a whole number >= 1.
        """
        from ..mesh.roi import ROI

        ctx = self._ctx("grow_roi")
        k = check_number(rings, "rings", lo=1, integer=True, error=ctx.error)
        if self.roi is None:
            raise ctx.error("there is no region of interest to grow (paint one, or set_roi)")
        grown = ROI.grow(self.mesh, self.roi, k).vertices
        spec = {"vertices": grown.tolist()}
        new = self._roi_for(self.groups, self.overrides, spec, ctx)
        if new is not None and new.vertices.size == self.roi.size:
            raise ctx.error("the region of interest cannot grow: it reaches the unmoving groups "
                            "(its boundary) everywhere")
        self._apply(ctx, roi_spec={} if new is None else spec)

    def paint_roi(self, ids=None, brush=None, erase=False):
        """Paint the region of interest: add (``erase`` False) or remove (``erase`` True) the
        vertices ``ids`` or a ``brush``'s. The first stroke on a session with no region starts
        from the moving handles' vertices (so that the ROI holds them); the region becomes
        that vertex list (``set_roi(vertices=...)``), and the groups that do not move are
        still cut out of it (its boundary).

        Raises
        ------
        HandleError
            An id out of range or repeated.
        SceneError
            An empty brush, ``erase`` not true/false, nothing moving (an ROI needs a moving
            group), an erased handle vertex (the ROI must hold every moving handle) or an
            empty ROI.
        """
        ctx = self._ctx("paint_roi")
        if not isinstance(erase, (bool, np.bool_)):
            raise ctx.error(f"erase must be true or false, got {erase!r}")
        verts = self._vertices_of(ctx, ids, brush)
        mask = self._roi_now()
        if not self._roi_spec and not erase:  # no region painted or set yet: start a new one
            mask[:] = False
            for g, m in zip(self.groups, self._moving(self.groups, self.overrides)):
                if m:
                    mask[g.ids] = True
        elif not self._roi_spec and self.roi is None:
            mask[:] = True  # no ROI: every vertex is free, erase from all of them
        mask[verts] = not erase
        if mask.all():
            spec = {}
        else:
            spec = {"vertices": np.flatnonzero(mask).tolist()}
        if not mask.any():
            raise ctx.error("erasing these vertices leaves an empty region of interest")
        self._apply(ctx, roi_spec=spec)

    def discard(self):
        """Back to the scene as loaded: its groups, no overrides, its ROI, the rest pose (the
        method and the time stay)."""
        groups = [dataclasses.replace(g, ids=g.ids.copy(), keys=list(g.keys)) for g in self.scene.groups]
        self._apply(self._ctx("discard"), groups=groups, overrides={}, roi_spec=dict(self.scene.roi_spec),
                    U=self.mesh.V.copy())

    def follow(self, other: "Session") -> bool:
        """Take ``other``'s handles, overrides, time and ROI (same scene), keeping this
        session's method: a second method compared with the first. Does nothing when
        ``other`` has not changed since the last call; returns whether it changed."""
        if getattr(self, "_followed", None) == (id(other), other.revision):
            return False
        self._apply(self._ctx("follow"), groups=list(other.groups), overrides=dict(other.overrides),
                    t=other.t, roi_spec=dict(other._roi_spec))
        self._followed = (id(other), other.revision)
        return True

    # ------------------------------------------------------------ solving
    @property
    def done(self) -> bool:
        """Whether the current run has finished (converged, stopped, or at its limit)."""
        return self._run.done

    @property
    def result(self):
        """The current run's result so far (an EditResult), ``None`` before its first step.
        After a step with ``defer_local`` it is made when first asked for (which makes the
        deferred local step)."""
        if self._result_due:
            self._result_due = False
            self._result = self._run.result()
        return self._result

    def step(self, seconds=None, iterations=None, defer_local=False):
        """Advance the current solve, warm-started where it is.

        Parameters
        ----------
        seconds : float > 0, optional
            Time budget: at least one iteration, then only as many as the measured time per
            iteration predicts to fit (a frame of an interactive viewer).
        iterations : int >= 0, optional
            At most this many iterations.

        defer_local : bool
            For a viewer's frame: a run that can (the editor's without Anderson acceleration,
            ``run.defers_local``) ends the last iteration after its global step, so that
            :attr:`U` holds the new positions one local step sooner; the deferred local step
            is made when the run goes on (the next step or new targets) or :attr:`result` is
            read. Other runs step as usual.

        With neither ``seconds`` nor ``iterations``, the run goes on to its end (the method's
        iteration limit or convergence), as ``run_scene`` does.

        Returns
        -------
        EditResult, the current run's result so far (positions also in :attr:`U`); ``None``
        when the step deferred a local step (the result is then made when :attr:`result` is
        read).
        """
        ctx = self._ctx("step")
        if seconds is not None:
            seconds = check_number(seconds, "seconds", lo=0.0, lo_open=True, error=ctx.error)
        if iterations is not None:
            iterations = check_number(iterations, "iterations", lo=0, integer=True, error=ctx.error)
        if not isinstance(defer_local, (bool, np.bool_)):
            raise ctx.error(f"defer_local must be true or false, got {defer_local!r}")
        run = self._run
        defer = bool(defer_local) and bool(getattr(run, "defers_local", False))
        t0 = time.perf_counter()
        if not run.done and iterations != 0:
            n = _MANY if iterations is None else iterations
            if seconds is not None and self._iter_seconds:
                n = min(n, max(1, int(seconds / self._iter_seconds)))
            if defer:
                ran = run.step(iterations=n, seconds=seconds, defer_local=True)
            else:
                ran = run.step(iterations=n, seconds=seconds)
            dt = time.perf_counter() - t0
            if ran:
                per = dt / ran
                self._iter_seconds = per if self._iter_seconds is None else 0.5 * (self._iter_seconds + per)
                st = self.stats
                st["iterations"] += ran
                st["seconds"] += dt
                st["ms_per_iteration"] = 1e3 * st["seconds"] / st["iterations"]
            self.U = run.U
            self._result, self._result_due = None, defer
            if defer:
                self.stats["step_seconds"] = time.perf_counter() - t0
                return None
        if self._result is None or self._result_due:
            self._result, self._result_due = run.result(), False
            self.U = self._result.U
        self.stats["step_seconds"] = time.perf_counter() - t0
        return self._result

    # ------------------------------------------------------------ inspection
    def kernel(self):
        """The kernel of the current method: its own (``solver.state["kernel"]``), or the one
        it is equivalent to (:func:`equivalent_kernel`), made once per session."""
        ker = self.solver.state.get("kernel")
        if ker is not None:
            return ker
        name = self.params["name"]
        kind = EQUIVALENT_KERNELS.get(name)
        if kind is None:
            raise SceneError(f"{self.scene.path}: method \"{name}\" has no kernel to show")
        cache = self.__dict__.setdefault("_equivalent", {})  # one per kind, kept columns shared
        if kind not in cache:
            cache[kind] = equivalent_kernel(self.mesh, name)
        return cache[kind]

    def influence(self, vertex) -> np.ndarray:
        """The kernel column ``K[:, vertex]`` (an n-vector) of the current method's kernel
        (:meth:`kernel`; for ``arap``, ``libigl-arap``, ``gradient``: the exact gradient
        kernel; for ``naive-laplacian``: the exact bi-Laplacian kernel). The last few columns
        are kept per kernel.

        Raises
        ------
        HandleError
            ``vertex`` not a whole number in ``0..n-1``.
        """
        ctx = self._ctx("influence")
        n = self.mesh.n
        v = check_number(vertex, "vertex", integer=True, error=lambda m: HandleError(f"{ctx.path}: {ctx.where}: {m}"))
        if not 0 <= v < n:
            raise HandleError(f"{ctx.path}: {ctx.where}: vertex {v} out of range (the mesh has {n} "
                              f"vertices, ids 0..{n - 1})")
        from .influence import handle_dependent, influence_column  # a local frame's: there
        ker = self.kernel()
        cache = self.__dict__.setdefault("_influence", {})
        key = (id(ker), v) + ((self.revision,) if handle_dependent(ker) else ())
        if key not in cache:
            ed = self.solver.state.get("editor")
            # the subspace step's frame, or the GLE columns' (gle, the correction step)
            gle = ed is None or getattr(ed, "step", None) != "subspace"
            cache[key] = (ker, influence_column(ker, v, self.handles(), gle=gle))
            while len(cache) > 8:
                cache.pop(next(iter(cache)))
        return cache[key][1]

    # segmentation colour mode (issue 22): arap_gle/viewer/segmentation.py
    def segmentation(self, k, seed=0) -> np.ndarray:
        """(n,) labels of the kernel segmentation of :meth:`kernel` into ``k`` parts
        (:func:`arap_gle.viewer.segmentation.session_segmentation`)."""
        from .segmentation import session_segmentation
        return session_segmentation(self, k, seed)

    def save_scene(self, path) -> Path:
        """Write a TOML scene reproducing this state (:mod:`arap_gle.viewer.save`): every
        group by its exact ids, overrides as the final keyframe at :attr:`t` (which then
        holds until ``t = 1``, so ``run_scene(saved, frames=1)`` solves for the targets seen
        here), the method, frames and view. Never overwrites an input file of the scene."""
        from .save import write_scene

        return write_scene(self, path)

    def __repr__(self):
        return (f"Session({str(self.scene.path)!r}, method={self.params['name']!r}, t={self.t:g}, "
                f"groups={[g.name for g in self.groups]}, overrides={sorted(self.overrides)}, "
                f"roi={None if self.roi is None else int(self.roi.size)})")
