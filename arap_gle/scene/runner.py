"""Running scenes: solve every frame, write the frames (OBJ, PLY, OFF; MEDIT for tets), a JSON report and screenshots.

:func:`run_scene` is the library entry point; :mod:`arap_gle.cli.run` implements
``arap-gle run SCENE [--out DIR] [--method NAME] [--frames N] [--format obj|ply|off|mesh] [--screenshot] [--keep-going]``.
"""
from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import SceneError
from ..mesh.io import write_mesh
from ..methods import registry
from ..outpaths import GENERATOR, check_output, default_output_dir, jsonable, mark_run_dir, remove_stale
from ..progress import is_quiet
from ..validate import suggest
from .data import default_scene_path
from .loader import load_scene
from .model import Scene
from .solve import frame_status, laplacian_of, prefixed, scene_solver, solve_frames

__all__ = ["SceneRun", "run_scene", "resolve_method", "default_scene_path", "default_output_dir"]


@dataclass
class SceneRun:
    """What :func:`run_scene` returns.

    Attributes
    ----------
    scene : Scene
    frames_U : list of (n, 3) arrays, the positions of every frame solved (a failed frame's
               is its solver's best iterate, never written)
    results : list, the solver's result object of every frame solved
    report : dict, the content of ``report.json``
    out : Path or None, where the files went
    files : list of Path, every file written
    failed : list of int, the frames whose result failed (diverging, non-finite)
    not_converged : list of int, the frames that ran out of iterations before the tolerance
    """

    scene: Scene
    frames_U: list
    results: list
    report: dict
    out: Path | None = None
    files: list = field(default_factory=list)
    failed: list = field(default_factory=list)
    not_converged: list = field(default_factory=list)

    @property
    def exit_status(self) -> int:
        """What ``arap-gle run`` exits with: 1 when a frame failed or did not converge, else 0."""
        return 1 if (self.failed or self.not_converged) else 0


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


#: the extensions ``--format`` / ``format=`` take (``.mesh``: a tet mesh's frames, MEDIT)
FRAME_FORMATS = (".obj", ".ply", ".off", ".mesh")


def frame_format(scene, format=None) -> str:
    """The extension of the frames a run of ``scene`` writes: ``format`` (``"obj"``,
    ``"ply"``, ``"off"``, ``"mesh"`` for a tet mesh; a leading dot allowed), else the format
    of the scene's mesh file (MEDIT ``.mesh`` for a tet mesh: ``.mesh``, ``.node``/``.ele``), PLY for a
    generated mesh or an STL (which holds no shared vertices).

    Raises
    ------
    SceneError
        ``format`` is none of obj, ply, off, mesh; or mesh for a triangle mesh.
    """
    from ..mesh.tetmesh import is_tet_mesh

    if format is None:
        src = Path(scene.mesh_source.get("path", "")).suffix.lower()
        if src in (".mesh", ".node", ".ele"):
            return ".mesh"  # a tet mesh's frames: MEDIT, its tets (write_mesh)
        return src if src in (".obj", ".off", ".ply") else ".ply"
    ext = "." + str(format).lower().lstrip(".")
    if ext == ".mesh" and not is_tet_mesh(scene.mesh):
        raise SceneError(f"{scene.path}: cannot write frames as 'mesh': MEDIT .mesh frames hold tets, "
                         f"and {scene.mesh.name} is a triangle mesh; use obj, ply or off")
    if ext not in FRAME_FORMATS:
        raise SceneError(f"{scene.path}: cannot write frames as {format!r}: the frame formats "
                         "are obj, ply, off (and mesh for a tet mesh)")
    return ext


def run_scene(scene, method=None, frames=None, out=None, screenshot=False, progress=None,
              keep_going=False, format=None) -> SceneRun:
    """Solve every frame of a scene, warm-starting each from the previous one
    (:func:`arap_gle.scene.solve.solve_frames`, with the scene's solver
    :func:`~arap_gle.scene.solve.scene_solver`).

    A frame whose result failed (``stop`` diverging or non-finite) is not written and ends
    the run, unless ``keep_going`` (then the next frame starts from the failed frame's best
    iterate and the others are written); a frame that ran out of iterations is written and
    recorded as not converged. A failed time step of a dynamics scene ends the run even
    with ``keep_going``: the later steps would integrate from the failed shape's velocity
    (``report.json``'s ``stopped_at_failed_step``). ``report.json`` records both (``failed_frames``,
    ``not_converged_frames``; every frame's ``stop``).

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
        Write ``frame_0000.<format>`` ... and ``report.json`` there (created if needed). The
        directory of the scene file itself is refused, and so is any output that would
        overwrite one of the scene's input files.
    screenshot : bool
        Also write ``frame_0000.png`` ... with polyscope (needs ``out``).
    progress : bool, optional
        One line per frame on stderr (default: unless ``--quiet``,
        :func:`arap_gle.progress.is_quiet`).
    keep_going : bool
        Solve and write the frames after a failed one (static scenes; a dynamics scene
        stops at a failed time step).
    format : {"obj", "ply", "off", "mesh"}, optional
        The frames' file format (:func:`frame_format`; default: the mesh file's, PLY for
        a generated mesh). Frames are written by :func:`arap_gle.mesh.write_mesh`, so an
        OBJ or PLY frame keeps the input's texture coordinates and materials, with
        normals recomputed for the frame's positions.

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
    ext = frame_format(scene, format)
    if out is not None:
        out = check_output(scene, out, n_frames, screenshot, ext=ext)
    if progress is None:
        progress = not is_quiet()
    if screenshot:
        from ..render.frames import init_headless

        init_headless(64, 48)  # no EGL: a RenderError now, not after the solve

    params, dropped = resolve_method(scene, method)
    name = params["name"]
    t0 = time.perf_counter()
    solver = scene_solver(scene, params)
    setup_seconds = time.perf_counter() - t0
    resolved = dict(getattr(solver, "params", params))
    resolved.setdefault("name", name)

    mesh = scene.mesh
    laplacian = laplacian_of(mesh)
    handles = scene.solver_handles()
    times = scene.frame_times(n_frames)
    frame_reports = []

    def on_frame(k, res, secs):
        t = times[k]
        energies = [float(e) for e in (getattr(res, "energies", None) or [])]
        status = frame_status(res)
        fr = {
            "frame": k, "t": t,
            "iterations": int(getattr(res, "iterations", 0)),
            "energies": energies,
            "energy": energies[-1] if energies else None,
            "handle_residual": float(getattr(res, "handle_residual", float("nan"))),
            "converged": bool(getattr(res, "converged", False)),
            "stop": str(getattr(res, "stop", "")),
            "status": status,
            "failed": status == "failed",
            "reason": str(getattr(res, "reason", "")),
            "laplacian": laplacian,
            "seconds": secs,
        }
        frame_reports.append(fr)
        if progress:
            e = f"{fr['energy']:.6g}" if fr["energy"] is not None else "-"
            note = {"ok": "", "not-converged": f" (not converged: {fr['reason']})",
                    "failed": f" (FAILED, {fr['stop']}: {fr['reason']}; not written)"}[status]
            print(f"frame {k + 1}/{n_frames} t={t:.3f}: {fr['iterations']} iterations, "
                  f"energy {e}, residual {fr['handle_residual']:.3g}, {secs:.2f} s{note}",
                  file=sys.stderr, flush=True)

    targets = []
    for k, t in enumerate(times):
        try:
            targets.append(scene.solver_targets(t))
        except ValueError as exc:
            raise prefixed(exc, f"{scene.path}: frame {k + 1}/{n_frames} (t = {t:.4g}): ") from exc
    # a time step that failed leaves the simulation no state to go on from
    dynamic = scene.dynamics is not None or "dynamics" in params
    try:
        solved = solve_frames(solver, handles, targets, on_frame,
                              stop_on_failure=not keep_going or dynamic)
    except ValueError as exc:
        k = len(frame_reports)
        raise prefixed(exc, f"{scene.path}: frame {k + 1}/{n_frames} (t = {times[k]:.4g}, "
                            f"method \"{name}\"): ") from exc
    k_done = len(solved)
    results = [res for res, _ in solved]
    frames_U = [np.array(res.U, dtype=np.float64, copy=True) for res in results]
    failed = [k for k, fr in enumerate(frame_reports) if fr["failed"]]
    not_converged = [k for k, fr in enumerate(frame_reports) if fr["status"] == "not-converged"]

    report = {
        "generator": GENERATOR,
        "scene": str(scene.path),
        "scene_resolved": str(Path(scene.path).resolve()),
        "description": scene.description,
        "mesh": {"name": mesh.name, "vertices": int(mesh.n), "faces": int(mesh.m),
                 "bbox_diagonal": float(mesh.bbox_diagonal), "laplacian": laplacian,
                 "source": scene.mesh_source},
        "method": {"name": name, "parameters": resolved,
                   "scene_method": scene.method.get("name"),
                   "overridden": name != scene.method.get("name"),
                   "dropped": dropped},
        "handles": [{"name": g.name, "vertices": int(g.ids.size), "selection": g.selection,
                     "moving": g.moving, "center": g.center.tolist()} for g in scene.groups],
        **({"roi": {**scene.roi.summary(), "source": scene.roi_source}} if scene.roi is not None else {}),
        "frame_count": n_frames,
        "frames_solved": k_done,
        "failed_frames": failed,
        "not_converged_frames": not_converged,
        "keep_going": bool(keep_going),
        "stopped_at_failed_step": bool(keep_going and dynamic and failed and k_done < n_frames),
        "warm_start": "frame 0 from the rest pose, frame k from frame k-1",
        "setup_seconds": setup_seconds,
        "frames": frame_reports,
    }
    run = SceneRun(scene=scene, frames_U=frames_U, results=results, report=report, out=out,
                   failed=failed, not_converged=not_converged)
    if out is not None:
        written = [k for k in range(k_done) if k not in failed]
        out.mkdir(parents=True, exist_ok=True)
        remove_stale(out, n_frames, screenshot, scene.input_paths, written=written, ext=ext)
        for k in written:
            p = out / f"frame_{k:04d}{ext}"
            write_mesh(p, mesh, frames_U[k])
            frame_reports[k]["file"] = p.name
            run.files.append(p)
        if screenshot and written:
            from ..render.frames import render_frames

            pngs = render_frames(mesh, [frames_U[k] for k in written], out, scene.groups,
                                 camera=scene.camera, names=[f"frame_{k:04d}.png" for k in written])
            for k, p in zip(written, pngs):
                frame_reports[k]["screenshot"] = p.name
            run.files.extend(pngs)
        rp = out / "report.json"
        rp.write_text(json.dumps(jsonable(report), indent=1) + "\n")
        mark_run_dir(out)
        run.files.append(rp)
    run.report = jsonable(report)
    return run
