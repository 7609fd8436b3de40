"""``arap-gle view [SCENE] [--method NAME] [--script ACTIONS.toml] [--screenshot OUT.png]
[--out DIR] [--budget MS] [--show-findings]``: the interactive editor, or a replayed action script."""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from ..scene.data import default_scene_path
from ..scene.loader import load_scene

__all__ = ["add_arguments", "main"]


def add_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    parser.add_argument("scene", nargs="?", default=None,
                        help="scene file (TOML); default: the knight scene shipped with the package")
    parser.add_argument("--method", default=None,
                        help="start with this method instead of the scene's (keeps the parameters it accepts)")
    parser.add_argument("--script", default=None,
                        help="replay this action script without a window (docs/viewer.md)")
    parser.add_argument("--screenshot", default=None,
                        help="with --script: write the final view to this image, .png or .jpg "
                             "(headless EGL)")
    parser.add_argument("--out", default=None,
                        help="with --script: write frame_0000 (in the mesh file's format, PLY for a generated mesh) "
                             "and report.json into this folder")
    parser.add_argument("--show-findings", action="store_true",
                        help="draw the mesh's findings (arap-gle inspect): non-manifold vertices and "
                        "edges, degenerate faces, unreferenced vertices, ...")
    parser.add_argument("--budget", type=float, default=20.0,
                        help="milliseconds of solving per frame (default 20)")
    return parser


def _scene_and_method(args):
    from ..scene.runner import resolve_method

    scene = load_scene(args.scene if args.scene is not None else default_scene_path())
    params, _ = resolve_method(scene, args.method)
    return scene, params


def main(args) -> int:
    """Exit status as :mod:`arap_gle.cli`: 1 without a display (and no script)."""
    from ..viewer.app import (DEFAULT_BUDGET, HEADLESS_HOWTO, NO_DISPLAY_HELP, App, has_display,
                              open_polyscope)
    from ..viewer.session import Session

    if args.budget is None or not args.budget > 0:
        raise ValueError(f"--budget must be a positive number of milliseconds, got {args.budget}")
    budget = args.budget / 1e3 if args.budget else DEFAULT_BUDGET
    if args.script is None:
        if args.screenshot or args.out:
            raise ValueError("--screenshot and --out go with --script (a replayed session); "
                             "in the window, use the panel's buttons")
        if not has_display():
            raise RuntimeError(NO_DISPLAY_HELP)
        scene, params = _scene_and_method(args)
        try:
            open_polyscope(headless=False)
        except RuntimeError as exc:
            # polyscope's own atexit hook would add a second error; leave without it
            where = os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
            print(f"arap-gle: error: cannot open a window on display {where!r} ({exc}). "
                  f"{HEADLESS_HOWTO}", file=sys.stderr)
            sys.stderr.flush()
            sys.stdout.flush()
            os._exit(1)
        session = Session(scene, method=params)  # after the window: a failed one costs no solver
        App(session, budget=budget, show_findings=args.show_findings).register().show()
        return 0

    from ..outpaths import check_image_file, check_output
    from ..render.frames import RenderError
    from ..scene.solve import frame_status
    from ..viewer.script import load_script, replay, write_outputs

    if args.screenshot:
        check_image_file(args.screenshot)  # the format and the folder, before any work
    actions = load_script(args.script)  # checked before the (maybe slow) scene and solver
    scene, params = _scene_and_method(args)
    if args.out:
        from ..scene.runner import frame_format

        check_output(scene, Path(args.out), 1, False, ext=frame_format(scene))
    if args.screenshot:
        from ..outpaths import check_not_input

        check_not_input(scene, args.screenshot, "screenshot")
    session = Session(scene, method=params)
    ps = None
    if args.screenshot:  # no EGL: an error now, not after the script
        cam = dict(session.camera or {})
        ps = open_polyscope(True, cam.get("width", 1024), cam.get("height", 768))
    shown = {}

    def remember(action, value):
        if action.do == "influence":
            shown["vertex"] = int(action.args["vertex"])
        if action.do == "segment":  # issue 22: the screenshot shows the last segmentation
            shown["segment"] = (action.args["k"], action.args.get("seed", 0))

    records = replay(session, actions, args.script, on_action=remember)
    res = session.result
    status = "ok" if res is None else frame_status(res)
    if res is None:
        note = "no step in the script: positions are the warm start"
    else:
        state = {"ok": "converged" if res.converged else ("still running" if not res.stop else "done"),
                 "not-converged": "not converged", "failed": "FAILED"}[status]
        note = f"{res.iterations} iterations, {state} (stop {res.stop or '-'}: {res.reason})"
    if args.out:
        files = write_outputs(session, Path(args.out), args.script, records)
        print(f"wrote {', '.join(str(f) for f in files)}")
    if args.screenshot and status != "failed":
        app = App(session, budget=budget, live=False,
                  show_findings=getattr(args, "show_findings", False)).register()
        if "vertex" in shown:
            app.show_influence(shown["vertex"])
        if "segment" in shown:  # issue 22
            from ..viewer.segmentation import show_segmentation
            show_segmentation(app, *shown["segment"])
        ps.frame_tick()
        path = Path(args.screenshot)
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.is_file():
            path.unlink()  # so that an old file cannot pass for this one
        app.screenshot(path)
        app.unregister()
        if not path.is_file() or path.stat().st_size == 0:
            raise RenderError(f"polyscope wrote no screenshot at {path}")
        print(f"wrote {path}")
    print(f"replayed {len(records)} action(s) of {args.script}: {note}")
    if status == "failed":
        print(f"arap-gle: error: the solve failed ({res.stop}: {res.reason}); its positions were not "
              f"written{' (report.json records it)' if args.out else ''}", file=sys.stderr)
        return 1
    if status == "not-converged":
        print(f"arap-gle: error: the solve did not converge within the method's iteration budget "
              f"({res.reason})", file=sys.stderr)
        return 1
    return 0
