"""``arap-gle report SCENE... [--methods NAME...] --out DIR`` and
``arap-gle report --sweep DIR [--out DIR/report]`` (docs/report.md); ``--segment K`` adds the
scenes' kernel segmentations (docs/segmentation.md)."""
from __future__ import annotations

__all__ = ["add_arguments", "main"]


def add_arguments(p):
    p.add_argument("scene", nargs="*", help="scene files (TOML)")
    p.add_argument("--methods", nargs="+", default=None, metavar="NAME",
                   help="methods by registry name, with parameters as NAME:key=value,key=value "
                        "(e.g. arap-gle:gamma=1e-4,kernel.type=spectral,kernel.r=100); "
                        "default: the methods of study compare")
    p.add_argument("--segment", type=int, default=None, metavar="K",
                   help="add each scene's kernel segmentation into K parts (the kernels of the "
                        "scene's method and of the report's methods; docs/segmentation.md)")
    p.add_argument("--sweep", default=None, metavar="DIR", help="report on a finished sweep folder instead")
    p.add_argument("--out", default=None,
                   help="output folder (index.html, report.md, data.json, images); required for "
                        "scenes, default DIR/report for --sweep")
    return p


def main(args) -> int:
    from ..progress import is_quiet
    from ..study.report import parse_method, report_scenes, report_sweep

    progress = not is_quiet()
    if args.sweep is not None:
        if args.scene or args.methods or args.segment is not None:
            raise ValueError("report --sweep DIR takes no scenes, --methods or --segment (the sweep has them)")
        files = report_sweep(args.sweep, args.out, progress=progress)
    else:
        if not args.scene:
            raise ValueError("report: give scene files (or --sweep DIR)")
        if args.out is None:
            raise ValueError("report: --out DIR is required (the folder of index.html and its images)")
        methods = [parse_method(m) for m in args.methods] if args.methods else None
        files = report_scenes(args.scene, args.out, methods=methods, progress=progress, segment=args.segment)
    index = next(p for p in files if p.name == "index.html")
    print(f"wrote {index} (and report.md, data.json, {sum(p.suffix == '.png' for p in files)} images)")
    return 0
