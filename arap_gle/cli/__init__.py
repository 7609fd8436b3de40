"""The ``arap-gle`` command line: ``run``, ``bench``, ``study``, ``figure``, ``view``, ``report``,
``sweep``, ``inspect``.

Every command returns its exit status, by one rule: 0 done; 2 the user's input, options or
paths are at fault (a bad scene, mesh, handles, parameters, an option out of range, an output
path that cannot be written or an unsupported image format: all found before the work
starts); 1 the environment or a solve failed (no display or EGL, memory refused, a write
that failed midway, a frame that diverged or did not converge); 130 interrupted. Errors print
one line ``arap-gle: error: ...`` on stderr, never a traceback.
Warnings logged through ``logging.getLogger("arap_gle")`` (a mesh that is not clean, from
:func:`~arap_gle.mesh.io.load_mesh`) print one line ``arap-gle: warning: ...`` on stderr,
each message once per command, with or without ``--quiet``.
"""
from __future__ import annotations

import argparse
import logging
import sys
import warnings

from . import bench, figure, inspect, report, run, segment, study, sweep, view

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
    "inspect": (inspect, "what a mesh file is and what is wrong with it; exit 0 when it can be edited"),
    "segment": (segment, "kernel segmentation (paper section 8): labels .dmat, coloured PLY, picture"),
}


def _parser():
    p = argparse.ArgumentParser(prog="arap-gle", description=(
        "ARAP mesh editing whose global step is Generalized Linear Editing (GLE)."))
    p.add_argument("--quiet", action="store_true", help="no progress bars or progress lines")
    sub = p.add_subparsers(dest="command")
    for name, (mod, help_) in COMMANDS.items():
        sp = sub.add_parser(name, help=help_, description=help_)
        # also after the command; SUPPRESS: absent here, it leaves the global flag as it is
        sp.add_argument("--quiet", action="store_true", default=argparse.SUPPRESS,
                        help="no progress bars or progress lines (as arap-gle --quiet)")
        mod.add_arguments(sp)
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
    from ..progress import set_quiet
    set_quiet(bool(getattr(args, "quiet", False)))  # this command's, not an earlier main()'s
    with _warnings_on_stderr():
        return _run(args)


def _run(args) -> int:
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _warning_line  # restored on leaving the block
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


def _warning_line(message, category, filename, lineno, file=None, line=None):
    """A Python warning as one line ``arap-gle: warning: ...`` (no source path or code)."""
    print(f"arap-gle: warning: {message}", file=sys.stderr if file is None else file)


class _WarningLines(logging.Handler):
    """``arap-gle: warning: <message>`` on stderr, each distinct message once."""

    def __init__(self):
        super().__init__(logging.WARNING)
        self.seen = set()

    def emit(self, record):
        try:
            msg = record.getMessage()
            if msg not in self.seen:
                self.seen.add(msg)
                print(f"arap-gle: warning: {msg}", file=sys.stderr)
        except Exception:  # pragma: no cover - logging's own contract
            self.handleError(record)


class _warnings_on_stderr:
    """The ``arap_gle`` logger's warnings as :class:`_WarningLines` for one command (not
    passed on to the root logger, so that they print once); undone afterwards, so that
    ``main`` can be called again in one process."""

    def __enter__(self):
        self.logger = logging.getLogger("arap_gle")
        self.handler = _WarningLines()
        self.propagate = self.logger.propagate
        self.logger.addHandler(self.handler)
        self.logger.propagate = False
        return self.handler

    def __exit__(self, *exc):
        self.logger.removeHandler(self.handler)
        self.logger.propagate = self.propagate
        return False


def _describe(exc) -> str:
    """``path: reason`` for an OSError with a file name (``[Errno 20] Not a directory:
    'x/y'`` reads as ``x/y: Not a directory``), the message otherwise."""
    if isinstance(exc, OSError) and exc.strerror and exc.filename:
        return f"{exc.filename}: {exc.strerror}"
    return str(exc) or type(exc).__name__


if __name__ == "__main__":
    raise SystemExit(main())
