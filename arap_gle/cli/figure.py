"""``arap-gle figure fig1|fig2|fig3|all|measure [--out DIR]``: the paper's figures."""
from __future__ import annotations

import sys

__all__ = ["add_arguments", "main"]


def add_arguments(p):
    p.add_argument("which", choices=["fig1", "fig2", "fig3", "all", "measure"])
    p.add_argument("--out", default="docs", help="output folder of the PNG files (default: docs)")
    return p


def main(args) -> int:
    from ..outpaths import check_output_dir
    from ..study import figures

    if args.which == "measure":
        figures.wavelet_measurements()
        return 0
    check_output_dir(args.out)  # fail before rendering, not after
    makers = {"fig1": figures.figure1, "fig2": figures.figure2, "fig3": figures.figure3}
    for name in (list(makers) if args.which == "all" else [args.which]):
        print(f"wrote {makers[name](args.out)}", file=sys.stderr)
    return 0
