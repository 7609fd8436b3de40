"""The imgui panel of ``arap-gle view``: widgets only; every change goes through the
:class:`~arap_gle.viewer.app.App` methods that tests call too.

Sections: method (dropdown of every registered method; the kernel's settings, γ, the
``step`` of methods that have one, iterations and tol, applied with "apply"), handles
(group dropdown for the gizmo, reset), editing handles and the ROI with the mouse (what a
click does, brush radius, grow group / grow ROI by rings, delete group, frame view), time
(slider, play/pause), solve budget, compare
with a second method (beside / distance), colours, traces of the current solve (energy and
handle residual per iteration), status, and save / screenshot / discard.
"""
from __future__ import annotations

import copy

import numpy as np

from ..kernels.spec import KERNEL_KEYS
from ..methods import registry

__all__ = ["PanelState", "draw_panel", "status_text", "STEP_CHOICES", "PENALTIES", "COLOR_MODES"]

#: what colours the mesh (one colour quantity shows at a time in polyscope)
COLOR_MODES = ("plain", "ROI", "influence", "distance to compare",
               "segmentation")  # issue 22: arap_gle/viewer/segmentation.py
#: what a click on the surface does (the window's click modes)
CLICK_MODES = ("influence", "new group", "add to group", "remove from group", "paint ROI", "erase ROI")

#: the values of a method's ``step`` parameter (shown when the method has one)
STEP_CHOICES = ("auto", "correction", "subspace")
#: penalties offered per kernel type (others, e.g. ["power", k], are kept as they are)
PENALTIES = {"spectral": ("bilaplacian", "gradient"), "exact": ("gradient", "bilaplacian"),
             "wavelets": ("alpha", "beta")}
_ACCELERATE = ("none", "anderson")
#: pixels
PANEL_WIDTH = 360


class PanelState:
    """What the panel edits before "apply" (the pending ``[method]`` table) and its text
    fields."""

    def __init__(self, app):
        self.app = app
        self.save_path = "edited_scene.toml"
        self.shot_path = "view.png"
        self.refresh()

    def refresh(self):
        """Pending parameters := the session's (after a method change)."""
        self.pending = copy.deepcopy(self.app.session.params)
        self._of = copy.deepcopy(self.app.session.params)


def _combo(label, value, choices):
    choices = list(choices)
    i = choices.index(value) if value in choices else 0
    changed, j = _psim().Combo(label, i, choices)
    return changed, choices[j]


def _psim():
    import polyscope.imgui as psim
    return psim


def _kernel_widgets(psim, p):
    ker = p["kernel"] if isinstance(p.get("kernel"), dict) else {"type": "exact"}
    kind = ker.get("type", "exact")
    changed, new = _combo("kernel type", kind, KERNEL_KEYS)
    if changed and new != kind:
        ker = dict(KERNEL_KEYS[new])
        kind = new
    if kind == "spectral":
        ch, r = psim.InputInt("r (eigenpairs)", int(ker.get("r", 100)))
        if ch:
            ker["r"] = max(1, r)
    pen = ker.get("penalty")
    if kind == "wavelets":
        pk, pv = (pen[0], float(pen[1])) if isinstance(pen, (list, tuple)) and len(pen) == 2 else ("alpha", 4.0)
        ch, pk2 = _combo("wavelet penalty", pk, PENALTIES["wavelets"])
        label = "alpha (mu = 1/j^alpha)" if pk2 == "alpha" else "beta (mu = 1/beta^j)"
        ch2, pv2 = psim.InputFloat(label, pv)
        if ch or ch2:
            ker["penalty"] = [pk2, float(pv2)]
        ch, lv = psim.InputInt("levels (0: all)", int(ker.get("levels", 0)))
        if ch:
            ker["levels"] = max(0, lv)
    elif isinstance(pen, str) or pen is None:
        ch, new = _combo("penalty", pen or PENALTIES[kind][0], PENALTIES[kind])
        if ch:
            ker["penalty"] = new
    else:
        psim.TextUnformatted(f"penalty {pen!r}")
    p["kernel"] = ker


def _method_section(psim, app, st):
    s = app.session
    name = s.params["name"]
    changed, new = _combo("method", name, app.methods)
    if changed and new != name:
        app.select_method(new)
        return
    if st._of != s.params:  # the method changed (not just a new run): edit its parameters
        st.refresh()
    p = st.pending
    defaults = registry.METHODS[name].defaults
    if "kernel" in defaults:
        _kernel_widgets(psim, p)
    if "gamma" in defaults:
        ch, g = psim.InputFloat("gamma (0: hard)", float(p.get("gamma", 0.0)), format="%.3g")
        if ch:
            p["gamma"] = max(0.0, g)
    if "step" in defaults:
        ch, v = _combo("step", p.get("step", defaults["step"]), STEP_CHOICES)
        if ch:
            p["step"] = v
    if "accelerate" in defaults:
        ch, v = _combo("accelerate", p.get("accelerate") or "none", _ACCELERATE)
        if ch:
            p["accelerate"] = v
    if "iterations" in defaults:
        ch, v = psim.InputInt("iterations", int(p.get("iterations", 100)))
        if ch:
            p["iterations"] = max(0, v)
    if "tol" in defaults:
        ch, v = psim.InputFloat("tol", float(p.get("tol", 0.0)), format="%.2g")
        if ch:
            p["tol"] = max(0.0, v)
    if p != s.params and psim.Button("apply"):
        app.apply_method(copy.deepcopy(p))


def _handles_section(psim, app):
    s = app.session
    names = [g.name for g in s.groups]
    ch, new = _combo("gizmo on group", app.selected, names)
    if ch:
        app.select_group(new)
    if app.selected in s.overrides:
        psim.SameLine()
        if psim.Button("reset group"):
            app.reset_group(app.selected)
    ch, t = psim.SliderFloat("time t", float(s.t), 0.0, 1.0)
    if ch:
        app.set_time(t)
    psim.SameLine()
    if psim.Button("pause" if app.playing else "play"):
        app.play(not app.playing)
    ch, ms = psim.SliderFloat("budget (ms/frame)", 1e3 * app.budget, 1.0, 200.0, format="%.0f")
    if ch:
        app.set_budget(ms / 1e3)


def _edit_section(psim, app):
    """Handles and ROI with the mouse: what a click does, the brush, grow / delete."""
    ch, mode = _combo("click does", app.click_mode, CLICK_MODES)
    if ch:
        app.set_click_mode(mode)
    diag = float(app.session.mesh.bbox_diagonal)
    ch, r = psim.SliderFloat("brush radius", float(app.brush_radius), 0.0, 0.25 * diag,
                             format="%.4g")
    if ch:
        app.set_brush_radius(r)
    ch, k = psim.InputInt("rings", int(app.rings))
    if ch:
        app.rings = max(1, k)
    if psim.Button("grow group"):
        app.grow_group()
    psim.SameLine()
    if psim.Button("grow ROI"):
        app.grow_roi()
    if psim.Button("delete group"):
        app.remove_group()
    psim.SameLine()
    if psim.Button("frame view"):
        app.frame_view()
    g = app.session.group(app.selected)
    roi = app.session.roi
    psim.TextUnformatted(f"group '{g.name}': {g.ids.size} vertices; ROI: "
                         f"{'whole mesh' if roi is None else f'{roi.size} vertices'}")


def _compare_section(psim, app):
    current = app.compare.params["name"] if app.compare is not None else "none"
    ch, new = _combo("compare with", current, ["none"] + app.methods)
    mode = app.compare_mode
    if psim.RadioButton("beside", mode == "beside"):
        mode = "beside"
    psim.SameLine()
    if psim.RadioButton("as distance", mode == "distance"):
        mode = "distance"
    if ch or mode != app.compare_mode:
        app.set_compare(None if new == "none" else new, mode)
    ch, new = _combo("colours", app.color_mode, COLOR_MODES)
    if ch:
        app.set_color_mode(new)
    from .segmentation import segmentation_widgets  # issue 22: the segmentation colour mode
    segmentation_widgets(psim, app)


def _findings_section(psim, app):
    d = app.session.mesh.diagnosis
    if not d.findings:
        psim.TextUnformatted(f"mesh: no findings ({d.laplacian} Laplacian)")
        return
    ch, on = psim.Checkbox(f"show findings ({', '.join(f'{f.count} {f.kind}' for f in d.findings)})",
                           app.findings_on)
    if ch:
        app.show_findings(on)


def _traces(psim, res):
    if res is None or not res.energies:
        return
    e = np.asarray(res.energies[-400:], dtype=np.float32)
    psim.PlotLines("energy", e, overlay_text=f"{res.energies[-1]:.6g}", graph_size=(0, 60))
    if res.residuals:
        r = np.asarray(res.residuals[-400:], dtype=np.float32)
        psim.PlotLines("handle residual", r, overlay_text=f"{res.residuals[-1]:.3g}", graph_size=(0, 60))


def take_screenshot(app, path) -> str:
    """The "screenshot" button: write the view to ``path`` (a format polyscope writes, in a
    folder that takes files: :func:`arap_gle.outpaths.check_image_file`, checked first) and
    say what happened; "wrote" only when the file is there."""
    from pathlib import Path

    from ..errors import OutputError
    from ..outpaths import check_image_file

    try:
        path = check_image_file(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.is_file():
            path.unlink()  # so that an old file cannot pass for this one
        app.screenshot(path)
    except (OutputError, OSError, RuntimeError) as exc:
        return f"screenshot not written: {exc}"
    path = Path(path)
    if not path.is_file() or path.stat().st_size == 0:
        return f"screenshot not written: polyscope wrote nothing at {path}"
    return f"wrote {path}"


def status_text(session) -> str:
    """The status line: iterations, converged, reason, time per iteration."""
    res, st = session.result, session.stats
    if res is None:
        return "not started"
    return (f"{res.iterations} iterations, {'converged' if res.converged else 'not converged'}"
            f" ({res.reason}); {st['ms_per_iteration']:.2f} ms/iteration")


def draw_panel(app):
    """Draw the panel inside polyscope's user-callback window (every frame)."""
    psim = _psim()
    st = app.panel
    s = app.session
    # our own narrow window at the right edge (polyscope's default callback window is 500 px
    # wide and would cover the mesh where the user clicks)
    w, _ = app.ps.get_window_size()
    psim.SetNextWindowPos((w - PANEL_WIDTH - 10, 10), psim.ImGuiCond_Always)
    psim.SetNextWindowSize((PANEL_WIDTH, 0), psim.ImGuiCond_FirstUseEver)
    psim.Begin("arap-gle view", True)
    psim.PushItemWidth(PANEL_WIDTH * 0.5)
    psim.PushTextWrapPos(PANEL_WIDTH - 10)
    try:
        _draw(psim, app, st, s)
    finally:
        psim.PopTextWrapPos()
        psim.PopItemWidth()
        psim.End()


def _draw(psim, app, st, s):
    from pathlib import Path

    psim.TextUnformatted(f"{Path(s.scene.path).name} ({s.mesh.n} vertices)")
    _findings_section(psim, app)
    psim.Separator()
    _method_section(psim, app, st)
    psim.Separator()
    _handles_section(psim, app)
    _edit_section(psim, app)
    psim.Separator()
    _compare_section(psim, app)
    psim.Separator()
    _traces(psim, s.result)
    psim.TextWrapped(status_text(s))
    if app.compare is not None:
        psim.TextWrapped(f"compare ({app.compare.params['name']}): {status_text(app.compare)}")
    if app.picked is not None:
        psim.TextUnformatted(f"influence of vertex {app.picked}")
    if app.message:
        psim.TextWrapped(app.message)
    psim.Separator()
    _, st.save_path = psim.InputText("scene file", st.save_path)
    psim.SameLine()
    if psim.Button("save scene"):
        p = app.save_scene(st.save_path)
        if p is not None:
            app.message = f"saved {p}"
    _, st.shot_path = psim.InputText("image file", st.shot_path)
    psim.SameLine()
    if psim.Button("screenshot"):
        app.message = take_screenshot(app, st.shot_path)
    if psim.Button("discard changes"):
        app.discard()
