"""``arap-gle segment SCENE|MESH --kernel SPEC --k N --out DIR [--roi] [--seed S] [--no-picture]``:
the kernel segmentation of paper §8 (:func:`arap_gle.segment`).

Writes ``DIR/labels.dmat`` (one label per vertex, libigl's text ``.dmat``: ``-1`` outside an
ROI), ``DIR/segmentation.ply`` (the rest mesh with a colour per vertex) and, unless
``--no-picture``, ``DIR/segmentation.png`` (headless polyscope). ``--roi`` segments only a
scene's region of interest.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

__all__ = ["add_arguments", "main", "write_dmat", "write_colored_ply", "label_colors"]


def add_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the arguments of ``arap-gle segment`` to ``parser``."""
    parser.add_argument("input", help="a scene (.toml) or a mesh file (.off, .obj, .ply, ...)")
    parser.add_argument("--kernel", default="gradient",
                        help="exact[:gradient|bilaplacian], gradient, bilaplacian, spectral[:R[:PENALTY]], "
                             "wavelets[:ALPHA], or a TOML inline table '{type = \"spectral\", r = 300}' "
                             "(default: gradient, the exact gradient kernel)")
    parser.add_argument("--k", type=int, required=True, help="number of parts")
    parser.add_argument("--out", required=True, help="output folder (created if missing)")
    parser.add_argument("--roi", action="store_true", help="segment only the scene's region of interest")
    parser.add_argument("--seed", type=int, default=0, help="seed of the landmarks and k-means (default 0)")
    parser.add_argument("--landmarks", type=int, default=64, help="kernel columns of the embedding (default 64)")
    parser.add_argument("--no-picture", action="store_true", help="do not render segmentation.png")
    return parser


def label_colors(labels) -> np.ndarray:
    """(n, 3) colours in [0, 1]: a distinct hue per label (golden-ratio hues), grey for -1."""
    import colorsys
    labels = np.asarray(labels)
    out = np.full((labels.size, 3), 0.6)
    for lab in np.unique(labels[labels >= 0]):
        out[labels == lab] = colorsys.hsv_to_rgb((0.618034 * lab) % 1.0, 0.65, 0.95)
    return out


def write_dmat(path, values):
    """libigl's text ``.dmat`` of a column (``cols rows`` then the values)."""
    v = np.asarray(values).ravel()
    with open(path, "w") as fh:
        fh.write(f"1 {v.size}\n")
        fh.write("\n".join(str(int(x)) for x in v) + "\n")


def write_colored_ply(path, V, F, colors):
    """ASCII PLY with a ``red green blue`` (uchar) colour per vertex."""
    c = np.clip(np.round(np.asarray(colors) * 255), 0, 255).astype(int)
    with open(path, "w") as fh:
        fh.write("ply\nformat ascii 1.0\ncomment arap-gle segment\n"
                 f"element vertex {len(V)}\nproperty double x\nproperty double y\nproperty double z\n"
                 "property uchar red\nproperty uchar green\nproperty uchar blue\n"
                 f"element face {len(F)}\nproperty list uchar int vertex_indices\nend_header\n")
        for p, q in zip(V, c):
            fh.write(f"{p[0]!r} {p[1]!r} {p[2]!r} {q[0]} {q[1]} {q[2]}\n")
        for f in F:
            fh.write(f"3 {f[0]} {f[1]} {f[2]}\n")


def render_labels(mesh, labels, path, camera=None):
    """``path``: the rest mesh coloured by label (headless polyscope)."""
    from ..render import default_camera, init_headless, save_screenshot, UP_DIRS
    cam = default_camera(mesh.V)
    if camera:
        cam.update({k: v for k, v in camera.items() if v is not None})
    ps = init_headless(int(cam["width"]), int(cam["height"]))
    ps.set_up_dir(UP_DIRS[cam.get("up", "y")])
    sm = ps.register_surface_mesh("mesh", mesh.V, mesh.F, smooth_shade=False, edge_width=0.0)
    sm.add_color_quantity("segment", label_colors(labels), defined_on="vertices", enabled=True)
    ps.look_at(tuple(float(c) for c in cam["eye"]), tuple(float(c) for c in cam["target"]))
    out = save_screenshot(ps, path)
    ps.remove_all_structures()
    return out


def main(args) -> int:
    """Segment and write the outputs; exit status per :mod:`arap_gle.cli`."""
    from ..kernels.segmentation import parse_kernel, segment
    from ..outpaths import check_output_dir
    path = Path(args.input)
    camera, roi = None, None
    if path.suffix.lower() == ".toml":
        from ..scene.loader import load_scene
        scene = load_scene(path)
        mesh, camera = scene.mesh, scene.camera
        roi = scene.roi if args.roi else None
        if args.roi and roi is None:
            raise ValueError(f"{path}: --roi: the scene has no region of interest (no [roi] table "
                             "and no unmoving handle group)")
    else:
        if args.roi:
            raise ValueError("--roi needs a scene (its region of interest); a mesh file has none")
        from ..mesh.io import load_mesh
        mesh = load_mesh(path)
    out = check_output_dir(args.out)
    kernel = parse_kernel(args.kernel)
    labels = segment(mesh, kernel, args.k, roi=roi, seed=args.seed, landmarks=args.landmarks)
    out.mkdir(parents=True, exist_ok=True)
    write_dmat(out / "labels.dmat", labels)
    write_colored_ply(out / "segmentation.ply", mesh.V, mesh.F, label_colors(labels))
    written = ["labels.dmat", "segmentation.ply"]
    if not args.no_picture:
        render_labels(mesh, labels, out / "segmentation.png", camera)
        written.append("segmentation.png")
    sizes = np.bincount(labels[labels >= 0])
    what = f"{mesh.n} vertices" if roi is None else \
        f"the {int(sizes.sum())} vertices of the region of interest (of {mesh.n}; the others -1)"
    print(f"{what} into {sizes.size} parts (sizes {sizes.tolist()}); wrote "
          f"{', '.join(written)} to {out}")
    return 0
