"""Headless screenshots of deformed meshes coloured by a per-vertex value on one shared
colour scale (the image grids of ``arap-gle report``), with polyscope as in
:mod:`arap_gle.render.frames`; and the matching colour bar, drawn by matplotlib with the
same colour map.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..mesh.tetmesh import surface_faces

from .frames import UP_DIRS, default_camera, init_headless, save_screenshot

__all__ = ["render_scalar", "colorbar_png", "tile_size", "CMAP"]

#: colour map of every scalar image (polyscope and matplotlib both know it by this name)
CMAP = "viridis"
_HANDLE = (0.9, 0.2, 0.2)


def tile_size(camera, width=480) -> tuple:
    """``(width, height)`` of a grid tile: ``width`` wide with the camera's aspect ratio
    (the scene's ``[view]`` width and height, else 4:3)."""
    cam = camera or {}
    w, h = cam.get("width") or 1024, cam.get("height") or 768
    return int(width), max(1, int(round(width * float(h) / float(w))))


def render_scalar(mesh, frames_U, values, out_dir, names, vmax, camera=None, groups=(), width=480):
    """Write ``out_dir/names[i]``: the mesh at ``frames_U[i]`` coloured by ``values[i]``.

    Parameters
    ----------
    mesh : Mesh                 rest mesh (faces; the default camera)
    frames_U : list of (n, 3)   deformed positions
    values : list of (n,)       per-vertex values, drawn from 0 (dark) to ``vmax`` (bright);
                                larger values are drawn as ``vmax``
    out_dir : path              created if missing
    names : list of str         file names
    vmax : float                top of the colour scale, the same for every image
    camera : dict, optional     ``eye``, ``target``, ``up`` (see :func:`render.render_frames`);
                                its width and height give the aspect ratio only
    groups : handle groups      (``(name, ids)`` pairs or objects with ``ids``), drawn as red dots
    width : int                 pixels

    Returns
    -------
    list of Path
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    cam = default_camera(mesh.V)
    if camera:
        cam.update({k: v for k, v in camera.items() if v is not None})
    w, h = tile_size(cam, width)
    ps = init_headless(w, h)
    ps.set_up_dir(UP_DIRS[cam.get("up", "y")])
    F = np.asarray(surface_faces(mesh))  # a tet mesh: its boundary surface
    sm = ps.register_surface_mesh("mesh", np.asarray(frames_U[0], dtype=np.float64), F,
                                  smooth_shade=True, edge_width=0.0)
    ids = [np.asarray(g.ids if hasattr(g, "ids") else g[1]) for g in (groups or [])]
    ids = np.concatenate(ids) if ids else np.zeros(0, dtype=np.int64)
    pc = None
    ps.look_at(tuple(float(c) for c in cam["eye"]), tuple(float(c) for c in cam["target"]))
    top = float(vmax) if vmax and np.isfinite(vmax) and vmax > 0 else 1.0
    written = []
    for U, val, name in zip(frames_U, values, names):
        U = np.asarray(U, dtype=np.float64)
        if not np.isfinite(U).all():  # a diverged run: draw the rest mesh rather than fail
            U = np.asarray(mesh.V, dtype=np.float64)
        sm.update_vertex_positions(U)
        v = np.nan_to_num(np.asarray(val, dtype=np.float64), nan=top, posinf=top)
        sm.add_scalar_quantity("value", np.minimum(v, top), enabled=True, cmap=CMAP, vminmax=(0.0, top))
        if ids.size:
            if pc is None:
                pc = ps.register_point_cloud("handles", U[ids])
                pc.set_color(_HANDLE)
                pc.set_radius(0.004 * float(mesh.bbox_diagonal), relative=False)
            else:
                pc.update_point_positions(U[ids])
        written.append(save_screenshot(ps, out_dir / name))
    ps.remove_all_structures()
    return written


def colorbar_png(path, vmax, label, width_in=6.0) -> Path:
    """A horizontal colour bar from 0 to ``vmax`` in :data:`CMAP` (an arrow at the top end:
    larger values are drawn in the top colour)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.colorbar import ColorbarBase
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, 0.9), constrained_layout=True)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    top = float(vmax) if vmax and np.isfinite(vmax) and vmax > 0 else 1.0
    ColorbarBase(ax, cmap=CMAP, norm=Normalize(0.0, top), orientation="horizontal", extend="max")
    ax.set_xlabel(label, fontsize=9)
    ax.tick_params(labelsize=8)
    fig.savefig(path, dpi=100)
    return Path(path)
