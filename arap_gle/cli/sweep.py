"""``arap-gle sweep SWEEP.toml [--out DIR] [--workers N | --scheduler ADDRESS] [--resume]``
(docs/sweeps.md)."""
from __future__ import annotations

import sys
from pathlib import Path

__all__ = ["add_arguments", "main"]


def add_arguments(p):
    p.add_argument("sweep", help="the sweep file (TOML, see docs/sweeps.md)")
    p.add_argument("--out", default=None,
                   help="the sweep folder (default: <sweep file's folder>/<sweep stem>_out)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None,
                       help="a local Dask cluster of N single-threaded worker processes "
                            "(default: the number of cores)")
    where.add_argument("--scheduler", default=None,
                       help="the address of an existing Dask scheduler (tcp://host:8786)")
    p.add_argument("--resume", action="store_true",
                   help="keep the runs an interrupted sweep finished and run the others")
    p.add_argument("--overwrite", action="store_true",
                   help="start over in a folder that holds an earlier sweep")
    p.add_argument("--no-plots", action="store_true", help="do not write plots/<param>.png")
    return p


def main(args) -> int:
    from ..progress import is_quiet
    from ..study.sweep_dask import check_workers, run_sweep
    from ..study.sweep_spec import load_sweep

    if args.workers is not None:
        check_workers(args.workers)  # before anything is read or created
    spec = load_sweep(args.sweep)
    out = Path(args.out) if args.out else spec.path.parent / f"{spec.path.stem}_out"
    for w in spec.warnings:
        print(f"arap-gle: warning: {w}", file=sys.stderr)
    quiet = is_quiet()
    try:
        res = run_sweep(spec, out, workers=args.workers, scheduler=args.scheduler, resume=args.resume,
                        overwrite=args.overwrite, progress=not quiet, plots=not args.no_plots)
    except KeyboardInterrupt:
        # one line: the workers ignore the terminal's SIGINT and are shut down by the client
        print(f"arap-gle: interrupted: the finished runs are kept in {out}/runs; "
              f"arap-gle sweep {args.sweep} --out {out} --resume continues", file=sys.stderr, flush=True)
        return 130
    for w in res.warnings[len(spec.warnings):]:
        print(f"arap-gle: warning: {w}", file=sys.stderr)
    where = f" on {res.workers} worker(s) in {res.seconds:.1f} s" if res.ran else ""
    failed = f", {res.failed} failed (see the error column)" if res.failed else ""
    print(f"{res.runs} runs ({res.resumed} resumed, {res.ran} run now{where}){failed}; "
          f"{len(res.table)} rows in {res.out / 'results.parquet'} and results.csv"
          + (f"; plots in {res.out / 'plots'}" if not args.no_plots else ""))
    return 0
