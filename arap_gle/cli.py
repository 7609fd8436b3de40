"""The ``arap-gle`` command line: ``run``, ``bench``, ``study``, ``figure``."""
from __future__ import annotations

import argparse
import sys


def _parser():
    from .runner import add_run_arguments

    p = argparse.ArgumentParser(prog="arap-gle", description=(
        "ARAP mesh editing whose global step is Generalized Linear Editing (GLE)."))
    sub = p.add_subparsers(dest="command")
    add_run_arguments(sub.add_parser("run", help="run a scene (default: the knight)"))
    b = sub.add_parser("bench", help="benchmarks, side by side with the peers in one process")
    b.add_argument("what", choices=["arap", "eigen", "gle", "editor", "wavelets", "wavelets-sparse"])
    b.add_argument("--sizes", default=None, help="comma-separated icosphere subdivisions or sizes")
    b.add_argument("--repeats", type=int, default=5)
    b.add_argument("--no-armadillo", action="store_true", help="skip ../shared/meshes/armadillo.obj")
    s = sub.add_parser("study", help="measurements the paper leaves open")
    s.add_argument("what", choices=["truncation", "compare"])
    s.add_argument("scene", nargs="+", help="scene file(s); truncation takes one")
    s.add_argument("--r", default="10,20,40,80,160,320", help="comma-separated truncation ranks")
    s.add_argument("--penalty", default="bilaplacian", choices=["bilaplacian", "gradient"])
    s.add_argument("--out", default=None, help="output directory for the table and plot")
    f = sub.add_parser("figure", help="render the paper's figures (headless polyscope)")
    f.add_argument("which", choices=["fig1", "fig2", "fig3", "all", "measure"])
    f.add_argument("--out", default="docs")
    return p


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv:
        argv = ["run"]
    p = _parser()
    args = p.parse_args(argv)
    if args.command == "run":
        from .runner import cli_run
        return cli_run(args)
    try:
        if args.command == "bench":
            from .bench import cli_bench
            return cli_bench(args)
        if args.command == "study":
            from .study import cli_study
            return cli_study(args)
        if args.command == "figure":
            from .figures import cli_figure
            return cli_figure(args)
    except (ValueError, ArithmeticError) as exc:
        print(f"arap-gle: error: {exc}", file=sys.stderr)
        return 2
    except (OSError, RuntimeError) as exc:
        print(f"arap-gle: error: {exc}", file=sys.stderr)
        return 1
    p.print_help()
    return 2


if __name__ == "__main__":
    raise SystemExit(main())
