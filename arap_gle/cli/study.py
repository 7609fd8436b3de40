"""``arap-gle study truncation SCENE [--r ...] [--penalty ...] [--out DIR]``,
``arap-gle study compare SCENE...`` and
``arap-gle study rotation [SCENE ...] [--r 20,100,300] [--iterations N] [--out DIR]`` and
``arap-gle study segmentation [SCENE ...] [--k N] [--iterations N] [--out DIR]``."""
from __future__ import annotations

from pathlib import Path

__all__ = ["add_arguments", "main"]


def add_arguments(p):
    p.add_argument("what", choices=["truncation", "compare", "rotation", "segmentation"])
    p.add_argument("scene", nargs="*", help="scene file(s); truncation takes one; rotation: scene files "
                   "or names of scenes/*.toml (default: knight bar_twist bar_bend bumpy paper_fig1 armadillo_arm)")
    p.add_argument("--r", default=None, help="comma-separated truncation ranks (truncation: default "
                   "10,20,40,80,160,320; rotation: 20,100,300)")
    p.add_argument("--iterations", type=int, default=300, help="rotation: iterations per run (default 300)")
    p.add_argument("--penalty", default="bilaplacian", choices=["bilaplacian", "gradient"])
    p.add_argument("--k", type=int, default=6, help="segmentation: parts per segmentation (default 6)")
    p.add_argument("--out", default=None, help="output directory for the table and plot (truncation, "
                   "rotation; compare: compare.md, compare.json, compare.png)")
    return p


def main(args) -> int:
    from ..outpaths import check_output_dir
    from ..scene.loader import load_scene
    from ..validate import check_gamma

    if args.what not in ("rotation", "segmentation") and not args.scene:
        raise ValueError(f"study {args.what} needs at least one scene")
    if args.what == "rotation":
        return _rotation(args)
    if args.what == "segmentation":
        return _segmentation(args)
    if args.what == "compare":
        from ..outpaths import claim_output_dir
        from ..progress import is_quiet
        from ..study.compare import compare, compare_table, write_compare

        out = None
        if args.out:
            for p in args.scene:  # a missing scene is the error, not a folder made for nothing
                if not Path(p).is_file():
                    load_scene(p)
            out = claim_output_dir(Path(args.out), "study-compare", inputs=args.scene)
        rows = compare(args.scene, progress=not is_quiet())
        print(compare_table(rows))
        if out is not None:
            files = write_compare(rows, out)
            print(f"wrote {', '.join(str(f) for f in files)}")
        return 0
    from ..study.truncation import truncation_study, truncation_table, write_truncation

    if len(args.scene) != 1:
        raise ValueError("study truncation takes one scene")
    scene = load_scene(args.scene[0])
    H, C = scene.handles(), scene.targets(1.0)
    if scene.roi is not None:
        import sys

        # the study compares whole-mesh kernels: said, not silently dropped
        print(f"arap-gle: warning: {scene.path}: study truncation compares whole-mesh kernels, with every "
              f"handle group as handles; the scene's region of interest ({scene.roi_source}) is not "
              f"used", file=sys.stderr)
    ranks = _ranks(args.r, "10,20,40,80,160,320")
    gamma = check_gamma(scene.method.get("gamma", 0.0))
    out = Path(args.out) if args.out else Path(scene.path).with_name(Path(scene.path).stem + "_truncation")
    check_output_dir(out)  # fail before the study, not after
    from ..progress import is_quiet

    rows = truncation_study(scene.mesh, H, C, ranks, penalty=args.penalty, gamma=gamma,
                            progress=not is_quiet())
    title = f"{Path(scene.path).name}: truncated vs exact {args.penalty} kernel (γ = {gamma:g})"
    csv_path, png = write_truncation(rows, out, title)
    print(f"{scene.mesh.name} (n = {scene.mesh.n}, l = {len(H)} handles), penalty {args.penalty}, gamma {gamma:g}")
    print(truncation_table(rows))
    print(f"wrote {csv_path} and {png}")
    return 0


def _ranks(text, default):
    text = default if text is None else text
    try:
        return [int(x) for x in str(text).split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"--r must be comma-separated whole numbers, got {text!r}") from None


def _rotation(args) -> int:
    from ..study.rotation import ROTATION_SCENES, rotation_study, rotation_table, scene_path
    from ..outpaths import claim_output_dir

    ranks = _ranks(args.r, "20,100,300")
    if not ranks or min(ranks) < 1:
        raise ValueError(f"--r must be whole numbers >= 1, got {args.r!r}")
    if args.iterations < 1:
        raise ValueError(f"--iterations must be at least 1, got {args.iterations}")
    scenes = [str(scene_path(s)) for s in (args.scene or ROTATION_SCENES)]  # fail before the study
    out = Path(args.out) if args.out else Path("rotation_study")
    claim_output_dir(out, "study-rotation", inputs=scenes)
    from ..progress import is_quiet

    rows = rotation_study(scenes, ranks=ranks, iterations=args.iterations, out=out, progress=not is_quiet())
    print(rotation_table(rows))
    print(f"wrote {out / 'rotation.md'}, {out / 'rotation.json'} and {out}/trace_*.png")
    return 0


def _segmentation(args) -> int:
    """The paper's §8 conjecture measured (:mod:`arap_gle.study.segmentation`): pose
    invariance of each kernel's segmentation against the subspace step's energy over ARAP."""
    import json

    from ..outpaths import claim_output_dir
    from ..progress import is_quiet
    from ..study.segmentation import DEFAULT_SCENES, correlation, segmentation_study, table
    from ..validate import check_number

    k = check_number(args.k, "--k", lo=2, integer=True)
    iterations = check_number(args.iterations, "--iterations", lo=1, integer=True)
    scenes = list(args.scene) or list(DEFAULT_SCENES)
    out = claim_output_dir(Path(args.out), "study-segmentation", inputs=[s for s in scenes if Path(s).is_file()]) \
        if args.out else None
    rows = segmentation_study(scenes, k=k, iterations=iterations, progress=not is_quiet())
    rho = correlation(rows)
    print(table(rows))
    print("Spearman ρ(Rand, energy ratio): " + ", ".join(f"{name} {v:.3f}" for name, v in rho.items()))
    if out is not None:
        (out / "segmentation.json").write_text(json.dumps({"rows": rows, "spearman": rho}, indent=1))
        (out / "segmentation.md").write_text(table(rows) + "\n\nSpearman ρ(Rand, energy ratio): "
                                             + ", ".join(f"{n} {v:.3f}" for n, v in rho.items()) + "\n")
        print(f"wrote {out / 'segmentation.json'}, {out / 'segmentation.md'}")
    return 0
