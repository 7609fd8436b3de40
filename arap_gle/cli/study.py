"""``arap-gle study truncation SCENE [--r ...] [--penalty ...] [--out DIR]`` and
``arap-gle study compare SCENE...``."""
from __future__ import annotations

from pathlib import Path

__all__ = ["add_arguments", "main"]


def add_arguments(p):
    p.add_argument("what", choices=["truncation", "compare"])
    p.add_argument("scene", nargs="+", help="scene file(s); truncation takes one")
    p.add_argument("--r", default="10,20,40,80,160,320", help="comma-separated truncation ranks")
    p.add_argument("--penalty", default="bilaplacian", choices=["bilaplacian", "gradient"])
    p.add_argument("--out", default=None, help="output directory for the table and plot")
    return p


def main(args) -> int:
    from ..outpaths import check_output_dir
    from ..scene.loader import load_scene
    from ..validate import check_gamma

    if args.what == "compare":
        from ..study.compare import compare, compare_table
        print(compare_table(compare(args.scene)))
        return 0
    from ..study.truncation import truncation_study, truncation_table, write_truncation

    if len(args.scene) != 1:
        raise ValueError("study truncation takes one scene")
    scene = load_scene(args.scene[0])
    H, C = scene.handles(), scene.targets(1.0)
    try:
        ranks = [int(x) for x in str(args.r).split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"--r must be comma-separated whole numbers, got {args.r!r}") from None
    gamma = check_gamma(scene.method.get("gamma", 0.0))
    out = Path(args.out) if args.out else Path(scene.path).with_name(Path(scene.path).stem + "_truncation")
    check_output_dir(out)  # fail before the study, not after
    rows = truncation_study(scene.mesh, H, C, ranks, penalty=args.penalty, gamma=gamma)
    title = f"{Path(scene.path).name}: truncated vs exact {args.penalty} kernel (γ = {gamma:g})"
    csv_path, png = write_truncation(rows, out, title)
    print(f"{scene.mesh.name} (n = {scene.mesh.n}, l = {len(H)} handles), penalty {args.penalty}, gamma {gamma:g}")
    print(truncation_table(rows))
    print(f"wrote {csv_path} and {png}")
    return 0
