"""Headless screenshots of deformed frames with polyscope (EGL, no window).

Polyscope is initialised once per process (``openGL3_egl``). Every frame of a run is seen
from one fixed camera: the scene's ``[view]`` table, or a view computed once from the
bounding box of the rest mesh and every frame. Handle vertices are drawn as a point cloud per group, each group
in its own colour.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..mesh.tetmesh import surface_faces

__all__ = ["RenderError", "render_frames", "default_camera", "init_headless", "save_screenshot", "GROUP_COLORS",
           "UP_DIRS"]

#: Colours of handle groups, in order (repeats after the last).
GROUP_COLORS = [
    (0.90, 0.16, 0.16), (0.13, 0.63, 0.17), (0.98, 0.60, 0.05), (0.55, 0.25, 0.80),
    (0.05, 0.70, 0.75), (0.85, 0.30, 0.65), (0.55, 0.45, 0.10), (0.20, 0.20, 0.20),
]
_MESH_COLOR = (0.62, 0.72, 0.90)
UP_DIRS = {"x": "x_up", "y": "y_up", "z": "z_up", "-x": "neg_x_up", "-y": "neg_y_up",
       "-z": "neg_z_up"}
_DEFAULT_SIZE = (1024, 768)

_initialized = False


class RenderError(RuntimeError):
    """Polyscope could not start (no EGL) or could not write a screenshot."""


def default_camera(V) -> dict:
    """A camera that sees the whole rest mesh: looking at the bounding-box centre from
    the front (+z), a little above (+y) and to the right (+x), at 1.6 diagonals."""
    V = np.asarray(V, dtype=np.float64)
    lo, hi = V.min(axis=0), V.max(axis=0)
    c = 0.5 * (lo + hi)
    d = float(np.linalg.norm(hi - lo)) or 1.0
    direction = np.array([0.35, 0.3, 1.0])
    eye = c + 1.6 * d * direction / np.linalg.norm(direction)
    return {"eye": eye.tolist(), "target": c.tolist(), "up": "y",
            "width": _DEFAULT_SIZE[0], "height": _DEFAULT_SIZE[1]}


def init_headless(width, height):
    global _initialized
    import polyscope as ps

    # polyscope may be up already (the viewer in this process): one polyscope per process
    if not _initialized and not ps.is_initialized():
        try:
            ps.set_allow_headless_backends(True)
            ps.set_use_prefs_file(False)
            ps.set_verbosity(0)
            ps.set_window_size(int(width), int(height))
            ps.init("openGL3_egl")
        except Exception as exc:  # polyscope raises RuntimeError / its own types
            raise RenderError(f"cannot start polyscope headless (openGL3_egl): {exc}") from exc
        _initialized = True
    ps.set_window_size(int(width), int(height))
    ps.set_ground_plane_mode("none")
    ps.remove_all_structures()
    return ps


def _groups(groups):
    """Accept HandleGroup objects (``.name``, ``.ids``) or ``(name, ids)`` pairs."""
    out = []
    for g in groups or []:
        if hasattr(g, "ids"):
            out.append((str(getattr(g, "name", f"group{len(out)}")), np.asarray(g.ids)))
        else:
            name, ids = g
            out.append((str(name), np.asarray(ids)))
    return out


def render_frames(mesh, frames_U, out_dir, groups=(), camera=None, names=None) -> list:
    """Write one PNG per frame, ``out_dir/frame_0000.png`` ... (or the given ``names``).

    Parameters
    ----------
    mesh : Mesh          the rest mesh (faces, and the default camera's bounding box)
    frames_U : list of (n, 3) arrays
    out_dir : path       created if missing
    groups : list        handle groups (``.name``, ``.ids``) or ``(name, ids)`` pairs
    camera : dict        optional ``eye``, ``target``, ``up`` ("x", "y", "z", "-y", ...),
                         ``width``, ``height``; missing entries come from
                         :func:`default_camera`

    Returns
    -------
    list of Path, the files written.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    # one camera for every frame that sees the rest mesh and every frame (a group moved far
    # stays in the picture)
    cam = default_camera(np.vstack([mesh.V] + [np.asarray(U, dtype=np.float64) for U in frames_U]))
    if camera:
        cam.update({k: v for k, v in camera.items() if v is not None})
    width, height = int(cam["width"]), int(cam["height"])
    ps = init_headless(width, height)
    ps.set_up_dir(UP_DIRS[cam.get("up", "y")])
    F = np.asarray(surface_faces(mesh))  # a tet mesh: its boundary surface
    V0 = np.asarray(frames_U[0], dtype=np.float64) if len(frames_U) else mesh.V
    sm = ps.register_surface_mesh("mesh", V0, F, color=_MESH_COLOR, smooth_shade=False,
                                  edge_width=0.0)
    radius = 0.006 * float(mesh.bbox_diagonal)
    clouds = []
    for k, (name, ids) in enumerate(_groups(groups)):
        pc = ps.register_point_cloud(f"handle {k}: {name}", V0[ids])
        pc.set_color(GROUP_COLORS[k % len(GROUP_COLORS)])
        pc.set_radius(radius, relative=False)
        clouds.append((pc, ids))
    ps.look_at(tuple(float(c) for c in cam["eye"]), tuple(float(c) for c in cam["target"]))
    written = []
    for i, U in enumerate(frames_U):
        U = np.asarray(U, dtype=np.float64)
        sm.update_vertex_positions(U)
        for pc, ids in clouds:
            pc.update_point_positions(U[ids])
        written.append(save_screenshot(ps, out_dir / (names[i] if names else f"frame_{i:04d}.png")))
    ps.remove_all_structures()
    return written


def save_screenshot(ps, path) -> Path:
    """Write polyscope's current view to ``path`` (PNG, opaque); :class:`RenderError` when
    it cannot be written."""
    try:
        ps.screenshot(str(path), transparent_bg=False)
    except Exception as exc:  # polyscope raises its own types
        raise RenderError(f"could not write screenshot {path}: {exc}") from exc
    return Path(path)
