"""The ``arap-gle`` command line: ``run``, ``bench``, ``study``, ``figure``, ``view``, ``report``, ``sweep``.

Every command returns its exit status: 0 done, 2 the input is at fault (bad scene, mesh,
handles, parameters), 1 any other failure (an output folder that cannot be written, a
solver that did not converge, memory refused), 130 interrupted. Errors print one line
``arap-gle: error: ...`` on stderr, never a traceback.
"""
from __future__ import annotations

import argparse
import sys

from . import bench, figure, report, run, study, sweep, view
from . import segment

__all__ = ["main", "COMMANDS"]

#: subcommand → (module with add_arguments(parser) and main(args) -> int, help)
COMMANDS = {
    "run": (run, "run a scene (default: the knight of libigl's tutorial 405)"),
    "bench": (bench, "benchmarks, side by side with the peers in one process"),
    "study": (study, "measurements the paper leaves open, and method comparisons"),
    "figure": (figure, "render the paper's figures (headless polyscope)"),
    "view": (view, "interactive editor (polyscope), or a replayed action script (--script)"),
    "report": (report, "an HTML (and markdown) comparison report of methods on scenes, or of a sweep"),
    "sweep": (sweep, "a grid of scenes x methods x parameters on Dask (docs/sweeps.md)"),
    "segment": (segment, "kernel segmentation (paper section 8): labels .dmat, coloured PLY, picture"),
}


def _parser():
    p = argparse.ArgumentParser(prog="arap-gle", description=(
        "ARAP mesh editing whose global step is Generalized Linear Editing (GLE)."))
    p.add_argument("--quiet", action="store_true", help="no progress bars or progress lines")
    sub = p.add_subparsers(dest="command")
    for name, (mod, help_) in COMMANDS.items():
        mod.add_arguments(sub.add_parser(name, help=help_, description=help_))
    return p


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv:
        argv = ["run"]
    p = _parser()
    args = p.parse_args(argv)
    if args.command is None:
        p.print_help()
        return 2
    if getattr(args, "quiet", False):
        from ..progress import set_quiet
        set_quiet(True)
    try:
        return COMMANDS[args.command][0].main(args)
    except KeyboardInterrupt:
        print("arap-gle: interrupted", file=sys.stderr)
        return 130
    except (ValueError, ArithmeticError) as exc:
        print(f"arap-gle: error: {exc}", file=sys.stderr)
        return 2
    except (OSError, RuntimeError, MemoryError) as exc:
        print(f"arap-gle: error: {_describe(exc)}", file=sys.stderr)
        return 1


def _describe(exc) -> str:
    """``path: reason`` for an OSError with a file name (``[Errno 20] Not a directory:
    'x/y'`` reads as ``x/y: Not a directory``), the message otherwise."""
    if isinstance(exc, OSError) and exc.strerror and exc.filename:
        return f"{exc.filename}: {exc.strerror}"
    return str(exc) or type(exc).__name__


if __name__ == "__main__":
    raise SystemExit(main())
