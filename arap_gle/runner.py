"""Running scenes: solve every frame, write PLY frames, a JSON report and screenshots.

:func:`run_scene` is the library entry point, :func:`cli_run` implements
``arap-gle run SCENE [--out DIR] [--method NAME] [--frames N] [--screenshot]``.
"""
from __future__ import annotations

import argparse
import difflib
import json
import math
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import HandleError, MeshError, SceneError
from .scene import Scene, load_scene

__all__ = ["SceneRun", "run_scene", "cli_run", "add_run_arguments", "default_scene_path",
           "default_output_dir", "resolve_method", "write_ply"]

_FRAME_RE = re.compile(r"^frame_(\d{4,})\.(ply|png)$")
#: marks report.json as ours: only a folder holding it has files arap-gle may overwrite
GENERATOR = "arap-gle"


def _methods():
    from . import methods

    return methods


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


def default_scene_path() -> Path:
    """``scenes/knight.toml`` of the repository the package lives in."""
    return Path(__file__).resolve().parent.parent / "scenes" / "knight.toml"


def default_output_dir(scene: Scene) -> Path:
    """``<scene dir>/<scene stem>_out/``."""
    p = Path(scene.path)
    return p.parent / f"{p.stem}_out"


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
    registry = _methods().METHODS
    if method not in registry:
        close = difflib.get_close_matches(method, list(registry), n=1, cutoff=0.5)
        hint = f"; did you mean '{close[0]}'?" if close else ""
        raise SceneError(f"{scene.path}: unknown method '{method}'{hint} (known: {', '.join(registry)})")
    accepted = set(registry[method].keys)
    keep = {k: v for k, v in params.items() if k != "name" and k in accepted}
    dropped = sorted(k for k in params if k != "name" and k not in accepted)
    return {"name": method, **keep}, dropped


def write_ply(path, U, F):
    """Binary little-endian PLY with double coordinates, vertices in the given order."""
    U = np.ascontiguousarray(U, dtype="<f8")
    F = np.asarray(F)
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment written by arap-gle\n"
        f"element vertex {U.shape[0]}\nproperty double x\nproperty double y\nproperty double z\n"
        f"element face {F.shape[0]}\nproperty list uchar int vertex_indices\nend_header\n")
    faces = np.empty(F.shape[0], dtype=[("n", "u1"), ("v", "<i4", (3,))])
    faces["n"] = 3
    faces["v"] = F
    with open(path, "wb") as fh:
        fh.write(header.encode("ascii"))
        fh.write(U.tobytes())
        fh.write(faces.tobytes())


def _jsonable(v):
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return _jsonable(v.tolist())
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        v = float(v)
        return v if math.isfinite(v) else None
    if v is None or isinstance(v, str):
        return v
    if isinstance(v, Path):
        return str(v)
    return repr(v)


def _check_output(scene: Scene, out, n_frames: int, screenshot: bool) -> Path:
    """Refuse outputs that would overwrite the scene's inputs; return the resolved dir."""
    out = Path(out)
    res = out.resolve()
    scene_dir = Path(scene.path).resolve().parent
    if res == scene_dir:
        raise SceneError(
            f"{scene.path}: refusing to write the output into the scene file's own directory "
            f"{res}: choose another --out (the default is {default_output_dir(scene)})")
    if res.exists() and not res.is_dir():
        raise SceneError(f"{scene.path}: the output {res} exists and is not a directory")
    inputs = {Path(p).resolve() for p in scene.input_paths}
    names = ["report.json"] + [f"frame_{k:04d}.ply" for k in range(n_frames)]
    if screenshot:
        names += [f"frame_{k:04d}.png" for k in range(n_frames)]
    for name in names:
        if (res / name).resolve() in inputs:
            raise SceneError(
                f"{scene.path}: refusing to write {res / name}: it would overwrite an input "
                f"file of the scene; choose another --out")
    if res in inputs:
        raise SceneError(f"{scene.path}: the output {res} is an input file of the scene")
    if res.is_dir() and not _written_by_us(res):
        ours = [p for p in sorted(res.iterdir()) if p.name == "report.json" or _FRAME_RE.match(p.name)]
        if ours:
            raise SceneError(
                f"{scene.path}: refusing to overwrite {ours[0]}: {res} holds files that arap-gle "
                f"did not write (its report.json is missing or not arap-gle's); choose another --out")
    return out


def _written_by_us(folder: Path) -> bool:
    """Whether ``folder/report.json`` is the report of an earlier ``arap-gle run``."""
    try:
        rep = json.loads((folder / "report.json").read_text())
    except (OSError, ValueError):
        return False
    if not isinstance(rep, dict):
        return False
    # reports from before the marker existed carry these three keys
    return rep.get("generator") == GENERATOR or {"scene", "frame_count", "frames"} <= rep.keys()


def _remove_stale(out: Path, n_frames: int, screenshot: bool, inputs):
    """Remove the ``frame_NNNN.ply/png`` of an earlier run that this run does not rewrite
    (a longer run's extra frames, screenshots when this run takes none); never an input."""
    if not out.is_dir():
        return
    inputs = {Path(p).resolve() for p in inputs}
    for p in out.iterdir():
        m = _FRAME_RE.match(p.name)
        if not m or not p.is_file() or p.resolve() in inputs:
            continue
        if int(m.group(1)) >= n_frames or (m.group(2) == "png" and not screenshot):
            p.unlink()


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
        out = _check_output(scene, out, n_frames, screenshot)

    params, dropped = resolve_method(scene, method)
    name = params["name"]
    t0 = time.perf_counter()
    try:
        solver = _methods().make_solver(scene.mesh, params)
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
        _remove_stale(out, n_frames, screenshot, scene.input_paths)
        for k, U in enumerate(frames_U):
            p = out / f"frame_{k:04d}.ply"
            write_ply(p, U, mesh.F)
            frame_reports[k]["file"] = p.name
            run.files.append(p)
        if screenshot:
            from .render import render_frames

            pngs = render_frames(mesh, frames_U, out, scene.groups, camera=scene.camera)
            for k, p in enumerate(pngs):
                frame_reports[k]["screenshot"] = p.name
            run.files.extend(pngs)
        rp = out / "report.json"
        rp.write_text(json.dumps(_jsonable(report), indent=1) + "\n")
        run.files.append(rp)
    report_json = _jsonable(report)
    run.report = report_json
    return run


# --------------------------------------------------------------------------- CLI
def add_run_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the arguments of ``arap-gle run`` to ``parser`` (a subcommand's parser)."""
    parser.add_argument("scene", nargs="?", default=None,
                        help="scene file (TOML); default: scenes/knight.toml of the repository")
    parser.add_argument("--out", default=None,
                        help="output directory (default: <scene dir>/<scene stem>_out/)")
    parser.add_argument("--method", default=None,
                        help="use this method instead of the scene's (keeps the parameters it accepts)")
    parser.add_argument("--frames", type=int, default=None,
                        help="number of frames instead of the scene's [frames] count")
    parser.add_argument("--screenshot", action="store_true",
                        help="also write frame_NNNN.png (polyscope, headless EGL)")
    parser.add_argument("--quiet", action="store_true", help="no per-frame progress lines")
    return parser


def cli_run(args) -> int:
    """``arap-gle run``: returns the exit code (0 ok, 2 bad input, 1 other failure).

    ``args`` is an argparse namespace with ``scene``, ``out``, ``method``, ``frames``,
    ``screenshot`` (and optionally ``quiet``); missing attributes take their defaults.
    """
    scene_path = getattr(args, "scene", None)
    try:
        if scene_path is None:
            scene_path = default_scene_path()
            if not scene_path.is_file():
                raise SceneError(f"no SCENE given and the default scene {scene_path} does not "
                                 "exist (is the package installed from its repository?)")
        scene = load_scene(scene_path)
        out = getattr(args, "out", None)
        out = Path(out) if out else default_output_dir(scene)
        run = run_scene(scene, method=getattr(args, "method", None),
                        frames=getattr(args, "frames", None), out=out,
                        screenshot=bool(getattr(args, "screenshot", False)),
                        progress=not getattr(args, "quiet", False))
    except (ValueError, ArithmeticError) as exc:
        print(f"arap-gle: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("arap-gle: interrupted", file=sys.stderr)
        return 130
    except (OSError, RuntimeError) as exc:
        print(f"arap-gle: error: {exc}", file=sys.stderr)
        return 1
    frames = run.report["frames"]
    bad = sum(1 for f in frames if not f["converged"] and "tol = 0" not in f.get("reason", ""))
    note = f"; {bad} of {len(frames)} frames did not converge" if bad else ""
    print(f"wrote {len(frames)} frame(s) and report.json to {run.out}{note}")
    return 0
