"""Running scenes: solve every frame, write PLY frames, a JSON report and screenshots.

:func:`run_scene` is the library entry point, :func:`cli_run` implements
``arap-gle run SCENE [--out DIR] [--method NAME] [--frames N] [--screenshot]``.
"""
from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import HandleError, MeshError, SceneError
from ..mesh.io import write_ply
from ..methods import registry
from ..validate import suggest
from .data import default_scene_path
from .loader import load_scene
from .model import Scene
from .output import GENERATOR, check_output, default_output_dir, jsonable, remove_stale

__all__ = ["SceneRun", "run_scene", "resolve_method", "default_scene_path", "default_output_dir"]


@dataclass
class SceneRun:
    """What :func:`run_scene` returns.

    Attributes
    ----------
    scene : Scene
    frames_U : list of (n, 3) arrays, the deformed positions of every frame
    results : list, the solver's result object of every frame
    report : dict, the content of ``report.json``
    out : Path or None, where the files went
    files : list of Path, every file written
    """

    scene: Scene
    frames_U: list
    results: list
    report: dict
    out: Path | None = None
    files: list = field(default_factory=list)


def resolve_method(scene: Scene, method: str | None = None):
    """The ``[method]`` parameters to use and the names dropped by an override.

    With ``method`` naming another method than the scene's, the scene's other
    parameters that the new method accepts are kept, the rest are dropped.

    Returns
    -------
    (params, dropped) : (dict with "name", sorted list of dropped parameter names)
    """
    params = dict(scene.method)
    if method is None or method == params.get("name"):
        return params, []
    methods = registry.METHODS
    if method not in methods:
        raise SceneError(f"{scene.path}: unknown method '{method}'{suggest(method, methods)} "
                         f"(known: {', '.join(methods)})")
    accepted = set(methods[method].keys)
    keep = {k: v for k, v in params.items() if k != "name" and k in accepted}
    dropped = sorted(k for k in params if k != "name" and k not in accepted)
    return {"name": method, **keep}, dropped


def _prefixed(exc: ValueError, prefix: str) -> ValueError:
    cls = type(exc) if isinstance(exc, (SceneError, MeshError, HandleError)) else SceneError
    msg = str(exc)
    new = cls(msg if msg.startswith(prefix) else f"{prefix}{msg}")
    return new


def run_scene(scene, method=None, frames=None, out=None, screenshot=False, progress=True) -> SceneRun:
    """Solve every frame of a scene, warm-starting each from the previous one.

    Parameters
    ----------
    scene : Scene, or a path to a scene file
    method : str, optional
        Use this method instead of the scene's; the scene's parameters that it accepts
        are kept, the others dropped (listed in the report's ``method.dropped``).
    frames : int, optional
        Number of frames instead of the scene's ``[frames] count`` (1: t = 1 only;
        N > 1: frame k at t = k / (N − 1)).
    out : path, optional
        Write ``frame_0000.ply`` ... and ``report.json`` there (created if needed). The
        directory of the scene file itself is refused, and so is any output that would
        overwrite one of the scene's input files.
    screenshot : bool
        Also write ``frame_0000.png`` ... with polyscope (needs ``out``).
    progress : bool
        One line per frame on stderr.

    Returns
    -------
    SceneRun

    Examples
    --------
    A scene that squeezes a sphere's equator with its caps fixed, run in two frames
    (t = 0 and 1) into a temporary folder:

    >>> import tempfile
    >>> from pathlib import Path
    >>> import numpy as np
    >>> from arap_gle.scene import run_scene
    >>> squeeze = '[mesh]\\ngenerate = "icosphere"\\nsubdivisions = 2\\n' \\
    ...     '[[handle]]\\nname = "caps"\\nselect = { where = "abs(z) > 0.8" }\\n' \\
    ...     '[[handle]]\\nname = "band"\\nselect = { where = "abs(z) < 0.1" }\\n' \\
    ...     'scale = [0.5, 0.5, 1.0]\\n[method]\\nname = "naive-laplacian"\\n'
    >>> with tempfile.TemporaryDirectory() as d:
    ...     _ = (Path(d) / "squeeze.toml").write_text(squeeze)
    ...     run = run_scene(Path(d) / "squeeze.toml", frames=2, out=Path(d) / "out", progress=False)
    ...     written = sorted(p.name for p in run.files)
    >>> written
    ['frame_0000.ply', 'frame_0001.ply', 'report.json']
    >>> [(f["t"], f["iterations"], f["handle_residual"]) for f in run.report["frames"]]
    [(0.0, 1, 0.0), (1.0, 1, 0.0)]
    >>> band = run.scene.groups[1].ids
    >>> bool(np.allclose(run.frames_U[-1][band, :2], 0.5 * run.scene.mesh.V[band, :2]))
    True
    """
    if not isinstance(scene, Scene):
        scene = load_scene(scene)
    n_frames = scene.frames if frames is None else frames
    if isinstance(n_frames, bool) or not isinstance(n_frames, (int, np.integer)) or n_frames < 1:
        raise SceneError(f"{scene.path}: the number of frames must be an integer >= 1, got {frames!r}")
    n_frames = int(n_frames)
    if screenshot and out is None:
        raise SceneError(f"{scene.path}: screenshots need an output directory (out)")
    if out is not None:
        out = check_output(scene, out, n_frames, screenshot)

    params, dropped = resolve_method(scene, method)
    name = params["name"]
    t0 = time.perf_counter()
    try:
        solver = registry.make_solver(scene.mesh, params)
    except ValueError as exc:
        raise _prefixed(exc, f"{scene.path}: [method] \"{name}\": ") from exc
    setup_seconds = time.perf_counter() - t0
    resolved = dict(getattr(solver, "params", params))
    resolved.setdefault("name", name)

    handles = scene.handles()
    times = scene.frame_times(n_frames)
    frames_U, results, frame_reports = [], [], []
    U_prev = None  # frame 0 starts from the rest pose (the solver's default)
    for k, t in enumerate(times):
        targets = scene.targets(t)
        t1 = time.perf_counter()
        try:
            res = solver.solve(handles, targets,
                               init=None if U_prev is None else U_prev.copy())
        except ValueError as exc:
            raise _prefixed(exc, f"{scene.path}: frame {k + 1}/{n_frames} (t = {t:.4g}, "
                                 f"method \"{name}\"): ") from exc
        secs = time.perf_counter() - t1
        U = np.array(res.U, dtype=np.float64, copy=True)
        energies = [float(e) for e in (getattr(res, "energies", None) or [])]
        fr = {
            "frame": k, "t": t,
            "iterations": int(getattr(res, "iterations", 0)),
            "energies": energies,
            "energy": energies[-1] if energies else None,
            "handle_residual": float(getattr(res, "handle_residual", float("nan"))),
            "converged": bool(getattr(res, "converged", False)),
            "reason": str(getattr(res, "reason", "")),
            "seconds": secs,
        }
        frames_U.append(U)
        results.append(res)
        frame_reports.append(fr)
        U_prev = U
        if progress:
            e = f"{fr['energy']:.6g}" if fr["energy"] is not None else "-"
            print(f"frame {k + 1}/{n_frames} t={t:.3f}: {fr['iterations']} iterations, "
                  f"energy {e}, residual {fr['handle_residual']:.3g}, {secs:.2f} s"
                  f"{'' if fr['converged'] or 'tol = 0' in fr['reason'] else ' (not converged: ' + fr['reason'] + ')'}",
                  file=sys.stderr, flush=True)

    mesh = scene.mesh
    report = {
        "generator": GENERATOR,
        "scene": str(scene.path),
        "scene_resolved": str(Path(scene.path).resolve()),
        "description": scene.description,
        "mesh": {"name": mesh.name, "vertices": int(mesh.n), "faces": int(mesh.m),
                 "bbox_diagonal": float(mesh.bbox_diagonal), "source": scene.mesh_source},
        "method": {"name": name, "parameters": resolved,
                   "scene_method": scene.method.get("name"),
                   "overridden": name != scene.method.get("name"),
                   "dropped": dropped},
        "handles": [{"name": g.name, "vertices": int(g.ids.size), "selection": g.selection,
                     "moving": g.moving, "center": g.center.tolist()} for g in scene.groups],
        "frame_count": n_frames,
        "warm_start": "frame 0 from the rest pose, frame k from frame k-1",
        "setup_seconds": setup_seconds,
        "frames": frame_reports,
    }
    run = SceneRun(scene=scene, frames_U=frames_U, results=results, report=report, out=out)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        remove_stale(out, n_frames, screenshot, scene.input_paths)
        for k, U in enumerate(frames_U):
            p = out / f"frame_{k:04d}.ply"
            write_ply(p, U, mesh.F)
            frame_reports[k]["file"] = p.name
            run.files.append(p)
        if screenshot:
            from ..viewer.render import render_frames

            pngs = render_frames(mesh, frames_U, out, scene.groups, camera=scene.camera)
            for k, p in enumerate(pngs):
                frame_reports[k]["screenshot"] = p.name
            run.files.extend(pngs)
        rp = out / "report.json"
        rp.write_text(json.dumps(jsonable(report), indent=1) + "\n")
        run.files.append(rp)
    report_json = jsonable(report)
    run.report = report_json
    return run
