"""``arap-gle figure fig1|fig2|fig3|roi|scale|all|measure [--out DIR] [--subdivisions N]``:
the paper's figures, the butterfly effect of regions of interest, and the butterfly effect
at scale (``scale``: icosphere of N subdivisions, default 7 = 163,842 vertices, with the
cap-bump rows of the localised heat frame; not part of ``all``)."""
from __future__ import annotations

import sys

__all__ = ["add_arguments", "main"]


def add_arguments(p):
    p.add_argument("which", choices=["fig1", "fig2", "fig3", "roi", "scale", "all", "measure"])
    p.add_argument("--out", default="docs", help="output folder of the PNG files (default: docs)")
    p.add_argument("--subdivisions", type=_subdivisions, default=7,
                   help="icosphere subdivisions of 'scale' (1..8; default 7: 163,842 vertices)")
    return p


def _subdivisions(text):
    import argparse
    try:
        k = int(text)
    except ValueError:
        k = None
    if k is None or not 1 <= k <= 8:
        raise argparse.ArgumentTypeError(f"--subdivisions must be a whole number from 1 to 8, "
                                         f"got {text!r}")
    return k


def main(args) -> int:
    from ..outpaths import check_output_dir
    from ..study import figures

    if args.which == "measure":
        figures.wavelet_measurements()
        print()
        figures.roi_measurements()
        return 0
    check_output_dir(args.out)  # fail before rendering, not after
    if args.which == "scale":
        print(f"wrote {figures.figure_scale(args.out, subdivisions=args.subdivisions)}",
              file=sys.stderr)
        return 0
    makers = {"fig1": figures.figure1, "fig2": figures.figure2, "fig3": figures.figure3,
              "roi": figures.figure_roi}
    for name in (list(makers) if args.which == "all" else [args.which]):
        print(f"wrote {makers[name](args.out)}", file=sys.stderr)
    return 0
