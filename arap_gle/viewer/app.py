"""``arap-gle view``: the polyscope editor around a :class:`~arap_gle.viewer.session.Session`.

Each frame (polyscope's user callback) reads the transformation gizmo of the selected
group and hands a change to the session, spends a time budget on the solve
(:meth:`Session.step`), draws the new positions and the panel (:mod:`arap_gle.viewer.panel`).
The panel's widgets call this module's plain methods (:meth:`App.select_method`,
:meth:`App.move_group`, :meth:`App.show_influence`, ...), and so do the tests, so a test
drives the very code a user does.

Polyscope is imported here only (``arap-gle view`` and the tests need it). One polyscope
per process: headless runs share :func:`arap_gle.render.frames.init_headless` with the
screenshots of ``arap-gle run``.
"""
from __future__ import annotations

import os
import time

import numpy as np

from ..methods import registry
from ..mesh.tetmesh import surface_faces
from .meshview import MeshView
from .panel import CLICK_MODES, COLOR_MODES, PanelState, draw_panel
from ..render.frames import GROUP_COLORS, UP_DIRS, default_camera, init_headless
from .session import Session

__all__ = ["App", "has_display", "open_polyscope", "NO_DISPLAY_HELP", "HEADLESS_HOWTO", "DEFAULT_BUDGET",
           "CLICK_MODES"]

#: what a click on the mesh does (:meth:`App.click_vertex`): show the vertex's kernel
#: influence, start a new handle group, add to / remove from the selected group, paint the
#: region of interest on or off; each edit is a Session action

#: seconds of solving per frame
DEFAULT_BUDGET = 0.020
_MESH_COLOR = (0.62, 0.72, 0.90)
_COMPARE_COLOR = (0.90, 0.75, 0.55)
_OUTSIDE_COLOR = (0.45, 0.45, 0.48)

HEADLESS_HOWTO = (
    "Run it headless with an action script instead: "
    "arap-gle view SCENE --script ACTIONS.toml [--screenshot OUT.png] [--out DIR] "
    "(format: docs/viewer.md); or render frames with arap-gle run SCENE --screenshot")
NO_DISPLAY_HELP = ("arap-gle view: no display (DISPLAY and WAYLAND_DISPLAY are unset), and the "
                   "interactive viewer needs a window. " + HEADLESS_HOWTO)


def has_display() -> bool:
    """Whether a window can be opened at all (an X11 or Wayland display is named)."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def open_polyscope(headless: bool, width=1280, height=720):
    """Initialise polyscope once per process and return the module.

    Headless: ``openGL3_egl`` through :func:`~arap_gle.render.frames.init_headless`, frames
    never skipped (``ignore_limits``: otherwise ``frame_tick`` may skip the callback).
    Interactive: ``openGL3_glfw`` explicitly (with headless backends allowed, polyscope's
    automatic choice would fall back to EGL and ``show()`` would never return).
    """
    import polyscope as ps

    if headless:
        init_headless(width, height)
        ps.set_frame_tick_limit_fps_mode("ignore_limits")
    elif not ps.is_initialized():
        ps.set_use_prefs_file(False)
        ps.set_verbosity(0)
        ps.set_window_size(int(width), int(height))
        ps.init("openGL3_glfw")
        ps.set_ground_plane_mode("none")
    return ps


def _translation(c):
    T = np.eye(4)
    T[:3, 3] = c
    return T


def _carry(params: dict, name: str) -> dict:
    """``params`` for method ``name``: the parameters it accepts are kept (like ``run
    --method``)."""
    keys = registry.METHODS[name].keys
    return {"name": name, **{k: v for k, v in params.items() if k != "name" and k in keys}}


class App:
    """The viewer on a session (module docstring).

    Parameters
    ----------
    session : Session
    budget : float
        Seconds of solving per frame (split between the two methods while comparing).
    live : bool
        Solve and read the gizmo every frame (False: draw the session as it is, for the
        final screenshot of a script).
    show_findings : bool
        Draw the mesh's findings (``mesh.diagnosis``: non-manifold vertices and edges,
        degenerate and duplicated faces, unreferenced vertices, negative cotangent weights;
        :mod:`arap_gle.viewer.findings`) from the start; :meth:`show_findings` toggles them.
    """

    def __init__(self, session: Session, budget=DEFAULT_BUDGET, live=True, show_findings=False):
        self.session = session
        self.findings_on = bool(show_findings)
        self.findings_view = None
        self.budget = float(budget)
        self.live = bool(live)
        self.methods = list(registry.METHODS)
        self.selected = session.groups[0].name
        self.compare = None
        self.compare_mode = "beside"
        self.color_mode = "plain"
        self.picked = None
        self.click_mode = "influence"
        self.brush_radius = 0.0  # along the surface; 0: the clicked vertex only
        self.rings = 1
        self.playing = False
        self.play_seconds = 0.5
        self.message = ""
        self.frames = 0
        self.ps = None
        self._used = {}  # method name → the parameters it last had here
        self.panel = PanelState(self)

    # ------------------------------------------------------------ set-up
    def register(self):
        """Register the mesh, the handle groups, the gizmo and the callback (polyscope must
        be initialised: :func:`open_polyscope`)."""
        import polyscope as ps

        self.ps = ps
        s = self.session
        self.view = MeshView(ps, "mesh", s.mesh.V, surface_faces(s.mesh), _MESH_COLOR)
        self.view.set_roi(s.roi)
        self._roi_drawn = s.roi
        self._clouds = []
        self._cloud_names = None
        self.compare_view = None
        self.gizmo = ps.add_transformation_gizmo("arap-gle: selected group")
        self._place_gizmo()
        self._set_camera(s.camera)
        self._drawn_U = None
        self._update_roi_colors()
        self.findings_view = None
        if self.findings_on:
            self.show_findings(True)
        self.draw()
        ps.set_open_imgui_window_for_user_callback(False)  # the panel opens its own window
        ps.set_user_callback(self.callback)
        return self

    def unregister(self):
        """Remove everything this app added to polyscope (tests; polyscope stays up)."""
        ps = self.ps
        ps.clear_user_callback()
        ps.set_open_imgui_window_for_user_callback(True)
        ps.remove_transformation_gizmo(self.gizmo.get_name())
        self.view.remove_all()
        if self.findings_view is not None:
            self.findings_view.remove_all()
            self.findings_view = None
        if self.compare_view is not None:
            self.compare_view.remove_all()
        for pc, _ in self._clouds:
            ps.remove_point_cloud(pc.get_name())
        if ps.has_point_cloud("picked vertex"):
            ps.remove_point_cloud("picked vertex")

    def _set_camera(self, camera):
        # the current positions, not the rest pose: a group moved far stays in the picture
        cam = default_camera(self.session.U)
        if getattr(self.session.mesh, "dim", 3) == 2:  # a planar mesh: the 2-D view
            cam = top_down_camera(self.session.U)
            self.ps.set_navigation_style("planar")
        if camera:
            cam.update({k: v for k, v in camera.items() if v is not None})
        self.ps.set_up_dir(UP_DIRS[cam.get("up", "y")])
        self.ps.look_at(tuple(float(c) for c in cam["eye"]), tuple(float(c) for c in cam["target"]))

    def _register_clouds(self):
        ps, s = self.ps, self.session
        names = tuple(g.name for g in s.groups)
        # a group edit gives the group a new ids array: draw its points again
        key = tuple((g.name, id(g.ids), g.ids.size) for g in s.groups)
        if key == self._cloud_names:
            return
        for pc, _ in self._clouds:
            ps.remove_point_cloud(pc.get_name())
        radius = 0.006 * float(s.mesh.bbox_diagonal)
        self._clouds = []
        for k, g in enumerate(s.groups):
            # polyscope refuses '#' in names (the session's default names are "#k")
            pc = ps.register_point_cloud(f"handle {k}: {g.name.replace('#', 'no. ')}", s.U[g.ids])
            pc.set_color(GROUP_COLORS[k % len(GROUP_COLORS)])
            pc.set_radius(radius, relative=False)
            self._clouds.append((pc, g.ids))
        self._cloud_names = key
        if self.selected not in names:
            self.selected = names[0]
        self._place_gizmo()

    # ------------------------------------------------------------ gizmo
    def _group(self, name):
        return self.session.group(name)

    def _gizmo_pose(self):
        """Where the gizmo of the selected group belongs: the group's transform applied to a
        frame at its center, so that ``transform = pose · translate(−center)``."""
        g = self._group(self.selected)
        return self.session.group_transform(g.name) @ _translation(g.center)

    def _place_gizmo(self):
        if getattr(self, "gizmo", None) is None:
            return
        self.gizmo.set_transform(self._gizmo_pose())
        self._gizmo_T = np.array(self.gizmo.get_transform(), dtype=np.float64)

    def _read_gizmo(self):
        T = np.array(self.gizmo.get_transform(), dtype=np.float64)
        if not np.array_equal(T, self._gizmo_T):  # the user (or a test) moved it
            self._gizmo_T = T
            g = self._group(self.selected)
            self.move_group(g.name, T @ _translation(-g.center))
        elif not np.allclose(self._gizmo_pose(), T, atol=1e-6 * self.session.mesh.bbox_diagonal):
            self._place_gizmo()  # the time or a reset moved the group

    # ------------------------------------------------------------ actions
    def _try(self, fn, *args, keep_message=False):
        """Run a session action from a widget; a bad value shows in the status line (which
        the next successful action clears, unless ``keep_message``: the per-frame solve)."""
        try:
            out = fn(*args)
            if not keep_message:
                self.message = ""
            return out
        except ValueError as exc:
            self.message = str(exc)
            return None

    def select_method(self, name: str):
        """The method dropdown: switch to ``name`` with the parameters it had last in this
        window, or else keeping the current parameters that it accepts.
        Raises ``ValueError`` for an unknown name; other errors show in the status line."""
        if name not in registry.METHODS:
            raise ValueError(f"unknown method {name!r}; known: {', '.join(self.methods)}")
        s = self.session
        self._used[s.params["name"]] = dict(s.params)
        # back to a method used before: its parameters then; else carry the current ones over
        self.apply_method(self._used.get(name) or _carry(s.params, name))

    def apply_method(self, params: dict):
        """The kernel settings' "apply": use the ``[method]`` table ``params``."""
        self._try(self.session.set_method, params)
        self.panel.refresh()

    def select_group(self, name: str):
        """The group dropdown: put the gizmo on group ``name``."""
        self.selected = self.session.group(name).name
        self._place_gizmo()

    def move_group(self, name: str, matrix):
        """A gizmo move: group ``name`` gets the 4×4 transform ``matrix``."""
        self._try(self.session.set_group_transform, name, matrix)

    def reset_group(self, name: str):
        self._try(self.session.reset_group, name)
        self._place_gizmo()

    def set_time(self, t: float):
        self._try(self.session.set_time, t)
        self._place_gizmo()

    def play(self, on: bool = True):
        """Play / pause: step through the scene's frames, each solved until done (or
        :attr:`play_seconds`)."""
        self.playing = bool(on)
        self._frame_started = time.perf_counter()
        if on:
            times = self.session.scene.frame_times()
            if self.session.t >= times[-1]:
                self.set_time(times[0])

    def _advance_play(self):
        s = self.session
        if not (s.done or time.perf_counter() - self._frame_started > self.play_seconds):
            return
        times = s.scene.frame_times()
        later = [t for t in times if t > s.t + 1e-12]
        if not later:
            self.playing = False
            return
        self.set_time(later[0])
        self._frame_started = time.perf_counter()

    def set_budget(self, seconds: float):
        self.budget = max(1e-4, float(seconds))

    def discard(self):
        """Discard changes: the scene as loaded, at rest (:meth:`Session.discard`)."""
        self.session.discard()
        self._keep_selection()
        self._place_gizmo()
        self._update_roi_colors()

    def set_roi(self, **spec):
        self._try(lambda: self.session.set_roi(**spec))
        self._update_roi_colors()

    def show_influence(self, vertex: int):
        """Show ``K[:, vertex]`` of the current method's kernel as a scalar quantity."""
        w = self.session.influence(vertex)
        self.picked = int(vertex)
        lo, hi = float(w.min()), float(w.max())
        self.view.set_scalar("kernel influence", w, cmap="viridis", vminmax=(lo, hi if hi > lo else lo + 1))
        self._influence_of = (id(self.session.kernel()), self.picked)
        pc = self.ps.register_point_cloud("picked vertex", self.session.U[[self.picked]])
        pc.set_color((1.0, 1.0, 1.0))
        pc.set_radius(0.012 * float(self.session.mesh.bbox_diagonal), relative=False)
        self.set_color_mode("influence")
        return w

    def show_findings(self, on: bool = True):
        """Draw (or hide) the mesh's findings at the current positions; a clean mesh has
        none to draw."""
        from .findings import FindingsView

        self.findings_on = bool(on)
        if self.findings_view is None and self.findings_on:
            s = self.session
            self.findings_view = FindingsView(self.ps, s.mesh.diagnosis, surface_faces(s.mesh), s.U,
                                              0.008 * float(s.mesh.bbox_diagonal))
        if self.findings_view is not None:
            if self.findings_on:
                self.findings_view.update(self.session.U)
            self.findings_view.set_enabled(self.findings_on)

    def pick_at(self, xy):
        """The click at screen position ``xy`` (pixels): the vertex under it (on the mesh,
        or a handle point: :func:`arap_gle.viewer.picking.vertex_of_pick`) gets what the
        click mode does (:meth:`click_vertex`)."""
        r = self.ps.pick(screen_coords=(float(xy[0]), float(xy[1])))
        clouds = {pc.get_name(): ids for pc, ids in self._clouds}
        v = self.view.vertex_of(r, clouds)
        if v is not None:
            self.click_vertex(v)
        return v

    # ------------------------------------------------------------ editing handles and the ROI
    def set_click_mode(self, mode: str):
        """What a click does (:data:`CLICK_MODES`)."""
        if mode not in CLICK_MODES:
            raise ValueError(f"click mode must be one of {CLICK_MODES}, got {mode!r}")
        self.click_mode = mode

    def set_brush_radius(self, radius: float):
        """The brush radius along the surface (0: a click takes the clicked vertex only)."""
        self.brush_radius = max(0.0, float(radius))

    def _stroke(self, v):
        """A click's vertices as Session arguments: the vertex, or the brush around it."""
        if self.brush_radius > 0:
            return {"brush": {"radius": self.brush_radius, "center": int(v)}}
        return {"ids": [int(v)]}

    def click_vertex(self, v: int):
        """Do what the click mode says at vertex ``v``: ``influence`` shows ``K[:, v]``;
        ``new group`` makes a group of the click (then the mode is ``add to group`` on it);
        ``add to group`` / ``remove from group`` edit the gizmo's group; ``paint ROI`` /
        ``erase ROI`` paint the region of interest. Errors show in the status line."""
        s, mode, stroke = self.session, self.click_mode, self._stroke(v)
        if mode == "influence":
            return self._try(self.show_influence, v)
        if mode == "new group":
            if "brush" in stroke:
                name = self._try(lambda: s.add_group(brush=stroke["brush"]))
            else:
                name = self._try(lambda: s.add_group(stroke["ids"]))
            if name is not None:
                self.selected = name
                self.click_mode = "add to group"
                self._place_gizmo()
            return name
        if mode in ("add to group", "remove from group"):
            fn = s.add_vertices if mode == "add to group" else s.remove_vertices
            out = self._try(lambda: fn(self.selected, **stroke))
            self._place_gizmo()
            return out
        out = self._try(lambda: s.paint_roi(erase=mode == "erase ROI", **stroke))
        self._update_roi_colors()
        return out

    def grow_group(self, name=None, rings=None):
        """The "grow group" button: the group (default the gizmo's) by ``rings`` rings."""
        out = self._try(self.session.grow_group, name or self.selected, rings or self.rings)
        self._place_gizmo()
        return out

    def grow_roi(self, rings=None):
        """The "grow ROI" button."""
        out = self._try(self.session.grow_roi, rings or self.rings)
        self._update_roi_colors()
        return out

    def remove_group(self, name=None):
        """The "delete group" button: the group (default the gizmo's) goes."""
        out = self._try(self.session.remove_group, name or self.selected)
        self._keep_selection()
        self._update_roi_colors()
        return out

    def _keep_selection(self):
        """After a group went (deleted, discarded): the gizmo goes to the first group."""
        names = [g.name for g in self.session.groups]
        if self.selected not in names:
            self.selected = names[0]
            self._place_gizmo()

    def frame_view(self):
        """The "frame view" button: the default camera on the current positions."""
        self._set_camera({k: v for k, v in (self.session.camera or {}).items() if k == "up"})

    def set_color_mode(self, mode: str):
        """What colours the mesh: ``plain``, ``ROI``, ``influence``, ``distance to compare``."""
        if mode not in COLOR_MODES:
            raise ValueError(f"colour mode must be one of {COLOR_MODES}, got {mode!r}")
        self.color_mode = mode
        q = {"plain": None, "ROI": "ROI", "influence": "kernel influence",
             "distance to compare": "distance to compare",
             "segmentation": "segmentation"}[mode]  # issue 22: viewer/segmentation.py
        self.view.enable_only(q if q in self.view.quantities else None)

    def set_compare(self, name, mode="beside"):
        """Compare with method ``name`` (``None``: stop): a second session following this one,
        shown beside the first mesh (``"beside"``) or as the distance |U − U'| on it
        (``"distance"``)."""
        if mode not in ("beside", "distance"):
            raise ValueError(f"compare mode must be 'beside' or 'distance', got {mode!r}")
        if self.compare_view is not None:
            self.compare_view.remove_all()
            self.compare_view = None
        if name is None:
            self.compare = None
            self.view.remove("distance to compare")
            if self.color_mode == "distance to compare":
                self.set_color_mode("plain")
            return
        if name not in registry.METHODS:
            raise ValueError(f"unknown method {name!r}; known: {', '.join(self.methods)}")
        s = self.session
        params = _carry(s.params, name)
        if self.compare is None or self.compare.params["name"] != name:
            self.compare = Session(s.scene, method=params, t=s.t)
        self.compare.follow(s)
        self.compare_mode = mode
        if mode == "beside":
            self.compare_view = MeshView(self.ps, f"compare: {name}", s.mesh.V, surface_faces(s.mesh), _COMPARE_COLOR)
            width = float(np.ptp(s.mesh.V[:, 0]))
            self.compare_view.set_transform(_translation([1.2 * width, 0.0, 0.0]))
            self.view.remove("distance to compare")
            if self.color_mode == "distance to compare":
                self.set_color_mode("influence" if self.picked is not None else "plain")
        self._drawn_compare = None

    # ------------------------------------------------------------ per frame
    def frame(self):
        """One frame's work without the panel: gizmo → session, solve within the budget, draw."""
        s = self.session
        if self.live:
            self._read_gizmo()
            if self.playing:
                self._advance_play()
            share = self.budget / (2 if self.compare is not None else 1)
            # defer_local (seconds, iterations, defer_local): the editor's new positions are
            # drawn one local step sooner (Session.step)
            if not s.done:
                self._try(s.step, share, None, True, keep_message=True)
            if self.compare is not None:
                self._try(self.compare.follow, s, keep_message=True)
                if not self.compare.done:
                    self._try(self.compare.step, share, None, True, keep_message=True)
        self.draw()
        self.frames += 1

    def draw(self):
        """Send what changed to polyscope: positions, handle points, compare, ROI."""
        s = self.session
        if s.roi is not self._roi_drawn:
            self.view.set_roi(s.roi)
            self._roi_drawn = s.roi
            self._update_roi_colors()
            self._drawn_U = None
        self._register_clouds()
        if s.U is not self._drawn_U:
            self.view.update(s.U)
            for pc, ids in self._clouds:
                pc.update_point_positions(s.U[ids])
            if self.findings_view is not None and self.findings_on:
                self.findings_view.update(s.U)
            self._drawn_U = s.U
        if self.picked is not None:
            try:
                shown = (id(s.kernel()), self.picked)
            except ValueError:  # a method with no kernel to show
                shown = getattr(self, "_influence_of", None)
            if shown != getattr(self, "_influence_of", None):
                self.show_influence(self.picked)  # the method (so the kernel) changed
        c = self.compare
        prev = getattr(self, "_drawn_compare", None)
        if c is not None and (prev is None or prev[0] is not c.U or prev[1] is not s.U):
            if self.compare_view is not None:
                self.compare_view.update(c.U)
            else:
                d = np.linalg.norm(s.U - c.U, axis=1)
                self.view.set_scalar("distance to compare", d, cmap="reds",
                                     vminmax=(0.0, max(float(d.max()), 1e-12)))
                if self.color_mode != "distance to compare":
                    self.set_color_mode("distance to compare")
            self._drawn_compare = (c.U, s.U)

    def _update_roi_colors(self):
        s = self.session
        if s.roi is None:
            self.view.remove("ROI")
            if self.color_mode == "ROI":
                self.set_color_mode("plain")
            return
        rgb = np.tile(np.array(_OUTSIDE_COLOR), (s.mesh.n, 1))
        rgb[s.roi] = _MESH_COLOR
        self.view.set_colors("ROI", rgb, enabled=False)
        self.set_color_mode("ROI")

    def _project(self, X):
        """Screen pixels (origin top left) of world points ``X`` (k, 3)."""
        ps = self.ps
        cp = ps.get_view_camera_parameters()
        E = np.asarray(cp.get_view_mat(), np.float64)
        f = 1.0 / np.tan(np.radians(cp.get_fov_vertical_deg()) / 2)
        a = cp.get_aspect()
        w, h = ps.get_window_size()
        Xh = np.c_[X, np.ones(len(X))] @ E.T
        z = np.maximum(-Xh[:, 2], 1e-9)
        return np.c_[(f / a * Xh[:, 0] / z + 1) / 2 * w, (1 - f * Xh[:, 1] / z) / 2 * h]

    def callback(self):
        """Polyscope's user callback: :meth:`frame`, the panel, labels, clicks."""
        import polyscope.imgui as psim

        self.frame()
        draw_panel(self)
        s = self.session
        dl = psim.GetForegroundDrawList()
        centers = np.array([s.U[g.ids].mean(axis=0) for g in s.groups])
        for k, (g, (x, y)) in enumerate(zip(s.groups, self._project(centers))):
            r, gg, b = GROUP_COLORS[k % len(GROUP_COLORS)]
            dl.AddText((float(x) + 8, float(y) - 8), psim.IM_COL32(int(255 * r), int(255 * gg), int(255 * b), 255),
                       g.name)
        io = psim.GetIO()
        if psim.IsMouseClicked(0) and not io.WantCaptureMouse:
            self._press = tuple(io.MousePos)
        if psim.IsMouseReleased(0) and getattr(self, "_press", None) is not None:
            x, y = io.MousePos
            if abs(x - self._press[0]) + abs(y - self._press[1]) < 4:  # a click, not a drag
                self.pick_at(self._press)
            self._press = None

    # ------------------------------------------------------------ outputs
    def camera_table(self) -> dict:
        """The current view as a scene's ``[view]`` table."""
        cp = self.ps.get_view_camera_parameters()
        eye = np.asarray(cp.get_position(), dtype=np.float64)
        d = float(np.linalg.norm(eye - self.session.mesh.V.mean(axis=0))) or 1.0
        target = eye + d * np.asarray(cp.get_look_dir(), dtype=np.float64)
        up = (self.session.camera or {}).get("up", "y")
        w, h = self.ps.get_window_size()
        return {"eye": eye.tolist(), "target": target.tolist(), "up": up, "width": int(w), "height": int(h)}

    def save_scene(self, path):
        """The "save scene" button: the session's scene with the current view."""
        self.session.camera = self.camera_table()
        return self._try(self.session.save_scene, path)

    def screenshot(self, path, include_ui=False):
        """The "screenshot" button: a PNG of the current view."""
        self.ps.screenshot(str(path), transparent_bg=False, include_UI=bool(include_ui))
        return path

    def show(self):
        """Run the interactive window until it is closed."""
        self.ps.show()


def top_down_camera(V) -> dict:
    """The camera of a planar mesh (issue 24): looking down the z axis at the bounding-box
    centre from 1.6 diagonals, y up (with polyscope's planar navigation: pan and zoom).

    >>> top_down_camera([[0, 0, 0], [2, 1, 0.0]])["eye"]
    [1.0, 0.5, 3.577708763999664]
    """
    cam = default_camera(V)
    V = np.asarray(V, dtype=np.float64)
    lo, hi = V.min(axis=0), V.max(axis=0)
    c = 0.5 * (lo + hi)
    d = float(np.linalg.norm(hi - lo)) or 1.0
    cam.update({"eye": [float(c[0]), float(c[1]), float(c[2] + 1.6 * d)], "target": c.tolist(), "up": "y"})
    return cam
