"""Action scripts: a session's actions in a TOML file, replayed without a display
(``arap-gle view SCENE --script ACTIONS.toml``).

The file is a list of ``[[action]]`` tables; ``do`` names a :class:`Session` action and
the other keys are its arguments::

    [[action]]
    do = "set_method"
    params = { name = "arap-gle", kernel = { type = "spectral", r = 100, penalty = "gradient" } }
    [[action]]
    do = "set_group_transform"
    group = "#2"
    matrix = [[1, 0, 0, 0], [0, 1, 0, 0.2], [0, 0, 1, 0], [0, 0, 0, 1]]
    [[action]]
    do = "step"
    seconds = 2.0

:data:`ACTIONS` lists every action with its required and optional keys. The whole script
is checked before the first action runs (unknown ``do`` or key with the nearest known
one, missing arguments); the values are checked by the session when the action runs. Every
error names the script file and the action's number. Paths (``save_scene``) are relative
to the script file.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

from ..errors import HandleError, MeshError, SceneError
from ..mesh.io import write_ply
from ..mesh.tetmesh import surface_faces
from ..scene.context import Where, known, read_toml
from ..outpaths import GENERATOR, check_output, jsonable, mark_run_dir, remove_stale
from ..scene.selection import resolve_path
from ..scene.solve import frame_status, laplacian_of
from ..validate import suggest

__all__ = ["ACTIONS", "Action", "load_script", "replay", "session_report", "write_outputs"]

#: do → (required keys, optional keys)
ACTIONS = {
    "set_method": (("params",), ()),
    "set_time": (("t",), ()),
    "set_group_transform": (("group", "matrix"), ()),
    "reset_group": (("group",), ()),
    "add_group": ((), ("ids", "select", "name")),
    "remove_group": (("group",), ()),
    "set_roi": ((), ("vertices", "select", "grow", "distance")),
    "step": ((), ("seconds", "iterations")),
    "influence": (("vertex",), ()),
    "save_scene": (("path",), ()),
    "discard": ((), ()),
}


@dataclass
class Action:
    """One checked ``[[action]]``: its number (from 1), ``do`` and arguments."""

    number: int
    do: str
    args: dict

    @property
    def label(self) -> str:
        return f"[[action]] #{self.number} (do = \"{self.do}\")"


def load_script(path) -> list:
    """Read and check an action script; returns a list of :class:`Action`.

    Raises
    ------
    SceneError
        TOML syntax, a missing or misspelt ``do`` or key, a missing argument (the message
        names the file and the action's number).
    """
    path = Path(path)
    ctx = Where(path)
    doc = read_toml(path, "action script")
    ctx.check_keys(doc, ("description", "action"), "the action script (top level)")
    acts = doc.get("action")
    if acts is None:
        raise ctx.error("no [[action]] tables: a script is a list of [[action]] tables with do = \"...\"")
    if not isinstance(acts, list):
        raise ctx.error("action must be an array of tables: write [[action]], not [action]")
    out = []
    for k, tab in enumerate(acts, start=1):
        actx = ctx.sub(f"[[action]] #{k}")
        tab = actx.table(tab, "[[action]]")
        if "do" not in tab:
            raise actx.error(f"missing do = \"...\" (one of: {known(ACTIONS)})")
        do = actx.string(tab["do"], "do")
        if do not in ACTIONS:
            raise actx.error(f"unknown action do = \"{do}\"{suggest(do, ACTIONS)} (known: {known(ACTIONS)})")
        required, optional = ACTIONS[do]
        actx = ctx.sub(f"[[action]] #{k} (do = \"{do}\")")
        actx.check_keys(tab, ("do",) + required + optional, f"do = \"{do}\"")
        missing = [r for r in required if r not in tab]
        if missing:
            raise actx.error(f"missing {missing[0]} = ... (do = \"{do}\" needs {known(required)})")
        out.append(Action(k, do, {x: v for x, v in tab.items() if x != "do"}))
    return out


def _run_action(session, a: Action, base: Path):
    args = a.args
    do = a.do
    if do == "set_method":
        return session.set_method(args["params"])
    if do == "set_time":
        return session.set_time(args["t"])
    if do == "set_group_transform":
        return session.set_group_transform(args["group"], args["matrix"])
    if do in ("reset_group", "remove_group"):
        return getattr(session, do)(args["group"])
    if do == "add_group":
        return session.add_group(args.get("ids"), name=args.get("name"), select=args.get("select"))
    if do == "set_roi":
        return session.set_roi(**args)
    if do == "step":
        return session.step(seconds=args.get("seconds"), iterations=args.get("iterations"))
    if do == "influence":
        return session.influence(args["vertex"])
    if do == "save_scene":
        p = args["path"]
        if not isinstance(p, str):
            raise SceneError(f"path must be a string, got {p!r}")
        return session.save_scene(resolve_path(base, p))
    if do == "discard":
        return session.discard()
    raise AssertionError(do)  # pragma: no cover - load_script checked it


def replay(session, actions, script_path, on_action=None) -> list:
    """Run ``actions`` (from :func:`load_script`) on ``session`` in order.

    ``on_action(action, value)`` is called after each (the viewer uses it to remember the
    last ``influence``). Returns one record per action (number, do, seconds).

    Raises
    ------
    SceneError, HandleError, MeshError, ValueError
        The session's error, with ``<script>: [[action]] #k (do = "..."):`` in front; the
        actions before it have run.
    """
    base = Path(script_path).resolve().parent
    records = []
    for a in actions:
        t0 = time.perf_counter()
        try:
            value = _run_action(session, a, base)
        except ValueError as exc:
            cls = type(exc) if isinstance(exc, (SceneError, HandleError, MeshError)) else SceneError
            raise cls(f"{script_path}: {a.label}: {exc}") from exc
        records.append({"action": a.number, "do": a.do, "seconds": time.perf_counter() - t0})
        if on_action is not None:
            on_action(a, value)
    return records


def session_report(session, script_path=None, records=None) -> dict:
    """The ``report.json`` of a replayed session, laid out like ``arap-gle run``'s (one frame,
    at the session's time)."""
    scene, mesh, res = session.scene, session.mesh, session.result
    energies = [float(e) for e in (res.energies if res is not None else [])]
    frame = {
        "frame": 0, "t": session.t,
        "iterations": int(res.iterations) if res is not None else 0,
        "energies": energies, "energy": energies[-1] if energies else None,
        "handle_residual": float(res.handle_residual) if res is not None else None,
        "converged": bool(res.converged) if res is not None else False,
        "stop": str(getattr(res, "stop", "")) if res is not None else "",
        "status": frame_status(res) if res is not None else "ok",
        "failed": res is not None and frame_status(res) == "failed",
        "reason": str(res.reason) if res is not None else "not solved",
        "laplacian": laplacian_of(mesh),
        "seconds": session.stats["seconds"],
    }
    return {
        "generator": GENERATOR,
        "scene": str(scene.path),
        "scene_resolved": str(Path(scene.path).resolve()),
        "script": None if script_path is None else str(script_path),
        "description": scene.description,
        "mesh": {"name": mesh.name, "vertices": int(mesh.n), "faces": int(mesh.m),
                 "bbox_diagonal": float(mesh.bbox_diagonal), "laplacian": laplacian_of(mesh),
                 "source": scene.mesh_source},
        "method": {"name": session.params["name"], "parameters": session.params,
                   "scene_method": scene.method.get("name"),
                   "overridden": session.params["name"] != scene.method.get("name"), "dropped": []},
        "handles": [{"name": g.name, "vertices": int(g.ids.size), "selection": g.selection,
                     "moving": g.moving or g.name in session.overrides, "center": g.center.tolist(),
                     "override": session.overrides.get(g.name)} for g in session.groups],
        "roi": None if session.roi is None else {"vertices": int(session.roi.size)},
        "actions": records or [],
        "frame_count": 1,
        "warm_start": "the session's positions before each action",
        "frames": [frame],
    }


def write_outputs(session, out, script_path=None, records=None) -> list:
    """Write ``frame_0000.ply`` (the session's positions) and ``report.json`` into ``out``
    with the rules of ``arap-gle run`` (never over the scene's inputs or files arap-gle did
    not write; a result that failed, diverging or non-finite, is recorded in ``report.json``
    but its PLY is not written). Returns the files written."""
    scene = session.scene
    out = check_output(scene, out, 1, False)
    out.mkdir(parents=True, exist_ok=True)
    report = session_report(session, script_path, records)
    failed = report["frames"][0]["failed"]
    remove_stale(out, 1, False, scene.input_paths, written=[] if failed else [0])
    files = []
    if not failed:
        ply = out / "frame_0000.ply"
        write_ply(ply, session.U, surface_faces(session.mesh))  # a tet mesh: its boundary
        report["frames"][0]["file"] = ply.name
        files.append(ply)
    rp = out / "report.json"
    rp.write_text(json.dumps(jsonable(report), indent=1) + "\n")
    mark_run_dir(out)
    return files + [rp]
