"""What a run writes: PLY frames and ``report.json`` into a folder, never over the user's
files. A folder may be written into only if it holds no files of ours' names or if its
``report.json`` says arap-gle wrote it; inputs of the scene are never overwritten."""
from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np

from ..errors import SceneError
from ..outpaths import check_output_dir

__all__ = ["GENERATOR", "jsonable", "check_output", "check_not_input", "written_by_us",
           "remove_stale", "FRAME_RE", "default_output_dir"]

FRAME_RE = re.compile(r"^frame_(\d{4,})\.(ply|png)$")
#: marks report.json as ours: only a folder holding it has files arap-gle may overwrite
GENERATOR = "arap-gle"


def jsonable(v):
    if isinstance(v, dict):
        return {str(k): jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return jsonable(v.tolist())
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


def default_output_dir(scene) -> Path:
    """``<scene dir>/<scene stem>_out/``; for a scene shipped inside the package (the default
    scene), ``./<stem>_out/`` in the current folder instead."""
    from .data import is_packaged

    p = Path(scene.path)
    base = Path.cwd() if is_packaged(p) else p.parent
    return base / f"{p.stem}_out"


def check_output(scene, out, n_frames: int, screenshot: bool) -> Path:
    """Refuse outputs that would overwrite the scene's inputs or files arap-gle did not
    write; return ``out`` as a Path."""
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
    if res.is_dir() and not written_by_us(res):
        ours = [p for p in sorted(res.iterdir()) if p.name == "report.json" or FRAME_RE.match(p.name)]
        if ours:
            raise SceneError(
                f"{scene.path}: refusing to overwrite {ours[0]}: {res} holds files that arap-gle "
                f"did not write (its report.json is missing or not arap-gle's); choose another --out")
    check_output_dir(out)  # an OSError now (e.g. a parent that is a file) rather than after the run
    return out


def check_not_input(scene, path, what="file") -> Path:
    """Refuse to write ``path`` when it is one of the scene's input files (the scene file,
    its mesh, its ``.dmat`` selections); return it as a Path."""
    path = Path(path)
    if path.resolve() in {Path(p).resolve() for p in scene.input_paths}:
        raise SceneError(f"{scene.path}: refusing to write the {what} {path.resolve()}: it would "
                         "overwrite an input file of the scene; choose another path")
    return path


def written_by_us(folder: Path) -> bool:
    """Whether ``folder/report.json`` is the report of an earlier ``arap-gle run``."""
    try:
        rep = json.loads((folder / "report.json").read_text())
    except (OSError, ValueError):
        return False
    if not isinstance(rep, dict):
        return False
    # reports from before the marker existed carry these three keys
    return rep.get("generator") == GENERATOR or {"scene", "frame_count", "frames"} <= rep.keys()


def remove_stale(out: Path, n_frames: int, screenshot: bool, inputs):
    """Remove the ``frame_NNNN.ply/png`` of an earlier run that this run does not rewrite
    (a longer run's extra frames, screenshots when this run takes none); never an input."""
    if not out.is_dir():
        return
    inputs = {Path(p).resolve() for p in inputs}
    for p in out.iterdir():
        m = FRAME_RE.match(p.name)
        if not m or not p.is_file() or p.resolve() in inputs:
            continue
        if int(m.group(1)) >= n_frames or (m.group(2) == "png" and not screenshot):
            p.unlink()
