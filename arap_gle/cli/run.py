"""``arap-gle run [SCENE] [--out DIR] [--method NAME] [--frames N] [--screenshot] [--quiet]``."""
from __future__ import annotations

import argparse
from pathlib import Path

from ..scene.data import default_scene_path
from ..scene.loader import load_scene
from ..scene.output import default_output_dir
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
    parser.add_argument("--screenshot", action="store_true",
                        help="also write frame_NNNN.png (polyscope, headless EGL)")
    parser.add_argument("--quiet", action="store_true", help="no per-frame progress lines")
    return parser


def main(args) -> int:
    """Run the scene; the exit status follows :mod:`arap_gle.cli` (errors propagate)."""
    scene = load_scene(args.scene if args.scene is not None else default_scene_path())
    out = Path(args.out) if args.out else default_output_dir(scene)
    run = run_scene(scene, method=args.method, frames=args.frames, out=out,
                    screenshot=bool(args.screenshot), progress=not args.quiet)
    frames = run.report["frames"]
    bad = sum(1 for f in frames if not f["converged"] and "tol = 0" not in f.get("reason", ""))
    note = f"; {bad} of {len(frames)} frames did not converge" if bad else ""
    print(f"wrote {len(frames)} frame(s) and report.json to {run.out}{note}")
    return 0
