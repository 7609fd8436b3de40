"""``arap-gle run [SCENE] [--out DIR] [--method NAME] [--frames N] [--format obj|ply|off|mesh] [--screenshot] [--keep-going]``.

Frames are written as ``frame_NNNN.<format>`` (default: the format of the scene's mesh
file, PLY for a generated mesh; ``mesh``, MEDIT with the tets, for a tet mesh), with the input's texture coordinates and materials for
OBJ and PLY (:func:`arap_gle.mesh.write_mesh`).

Exit status 0 when every frame converged (or ran without a tolerance); 1 when a frame failed
(diverging or non-finite: not written, and the frames after it not solved unless
``--keep-going``) or ran out of iterations before its tolerance (written); 2 for the
user's input, options or paths (:mod:`arap_gle.cli`)."""
from __future__ import annotations

import argparse
from pathlib import Path

from ..scene.data import default_scene_path
from ..scene.loader import load_scene
from ..outpaths import default_output_dir
from ..scene.runner import run_scene

__all__ = ["add_arguments", "main"]


def add_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the arguments of ``arap-gle run`` to ``parser`` (a subcommand's parser)."""
    parser.add_argument("scene", nargs="?", default=None,
                        help="scene file (TOML); default: the knight scene shipped with the package")
    parser.add_argument("--out", default=None,
                        help="output directory (default: <scene dir>/<scene stem>_out/; "
                             "./knight_out/ for the default scene)")
    parser.add_argument("--method", default=None,
                        help="use this method instead of the scene's (keeps the parameters it accepts)")
    parser.add_argument("--frames", type=int, default=None,
                        help="number of frames instead of the scene's [frames] count")
    parser.add_argument("--format", default=None, choices=("obj", "ply", "off", "mesh"),
                        help="file format of the frames (default: the mesh file's format; PLY "
                             "for a generated mesh); mesh (MEDIT, the tets) for a tet mesh only, "
                             "obj/ply/off write a tet mesh's boundary surface")
    parser.add_argument("--screenshot", action="store_true",
                        help="also write frame_NNNN.png (polyscope, headless EGL)")
    parser.add_argument("--keep-going", action="store_true",
                        help="after a failed frame (diverging, non-finite: not written), solve and "
                             "write the frames after it")
    return parser


def main(args) -> int:
    """Run the scene; the exit status follows :mod:`arap_gle.cli` (errors propagate)."""
    import sys

    if args.frames is not None and args.frames < 1:
        raise ValueError(f"--frames must be at least 1, got {args.frames}")
    scene = load_scene(args.scene if args.scene is not None else default_scene_path())
    out = Path(args.out) if args.out else default_output_dir(scene)
    run = run_scene(scene, method=args.method, frames=args.frames, out=out,
                    screenshot=bool(args.screenshot), keep_going=bool(args.keep_going),
                    format=args.format)
    frames = run.report["frames"]
    n = run.report["frame_count"]
    written = sum(1 for f in frames if "file" in f)
    print(f"wrote {written} of {n} frame(s) and report.json to {run.out}")
    for k in run.failed:
        f = frames[k]
        print(f"arap-gle: error: frame {k + 1}/{n} (t = {f['t']:.4g}) failed ({f['stop']}: "
              f"{f['reason']}); it was not written", file=sys.stderr)
    if run.failed and len(frames) < n:
        # a dynamics scene stops at a failed time step with or without --keep-going
        dynamic = run.scene.dynamics is not None or "dynamics" in (run.report["method"]["parameters"] or {})
        why = ("a dynamics scene's later time steps would integrate from the failed step"
               if run.report.get("stopped_at_failed_step") or args.keep_going or dynamic else
               "--keep-going solves them from the failed frame's best iterate")
        print(f"arap-gle: error: frames {len(frames) + 1}..{n} were not solved ({why})",
              file=sys.stderr)
    if run.not_converged:
        print(f"arap-gle: error: {len(run.not_converged)} of {n} frame(s) did not converge within "
              f"the iteration budget (written; report.json has each frame's stop)", file=sys.stderr)
    return run.exit_status
