"""``arap-gle bench WHAT [--sizes ...] [--repeats N] [--no-armadillo] [--out FILE]``."""
from __future__ import annotations

import importlib
from pathlib import Path

from ..outpaths import check_output_file

__all__ = ["add_arguments", "main", "BENCHMARKS"]

#: name → (module under arap_gle.bench, function)
BENCHMARKS = {
    "arap": ("arap", "bench_arap"),
    "tets": ("arap", "bench_tets"),
    "editor": ("editor", "bench_editor"),
    "gle": ("gle", "bench_gle"),
    "rotation": ("gle", "bench_rotation"),  # issue 22: rotation-gle against a GLE solve
    "eigen": ("eigen", "bench_eigen"),
    "wavelets": ("wavelets", "bench_wavelets"),
    "wavelets-sparse": ("wavelets", "bench_wavelets_sparse"),
    "viewer": ("viewer", "bench_viewer"),
    "roi": ("roi", "bench_roi"),
    "sweep": ("sweep", "bench_sweep"),
    "mesh": ("mesh", "bench_mesh"),
}


def add_arguments(p):
    p.add_argument("what", choices=list(BENCHMARKS))
    p.add_argument("--sizes", default=None,
                   help="comma-separated icosphere subdivisions (eigen, wavelets: vertex counts)")
    p.add_argument("--repeats", type=int, default=None,
                   help="runs per timing (default: each benchmark's own)")
    p.add_argument("--no-armadillo", action="store_true", help="skip ../shared/meshes/armadillo.obj")
    p.add_argument("--out", default=None, help="also write the markdown to this file")
    return p


def main(args) -> int:
    modname, fn = BENCHMARKS[args.what]
    mod = importlib.import_module(f"arap_gle.bench.{modname}")
    try:
        sizes = tuple(int(s) for s in args.sizes.split(",")) if args.sizes else None
    except ValueError:
        raise ValueError(f"--sizes must be comma-separated whole numbers, got {args.sizes!r}") from None
    kwargs = {"sizes": sizes, "armadillo": not args.no_armadillo}
    if args.repeats is not None:
        if args.repeats < 1:
            raise ValueError(f"--repeats must be at least 1, got {args.repeats}")
        kwargs["repeats"] = args.repeats
    if args.out:
        check_output_file(args.out)  # fail before the benchmark, not after
    text = getattr(mod, fn)(**kwargs).markdown()
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")
    return 0
