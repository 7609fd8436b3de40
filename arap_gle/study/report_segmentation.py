"""The segmentation section of ``arap-gle report --segment K`` (issue 22, step 4): per scene,
the kernel segmentation (paper §8, :func:`arap_gle.segment`) of every kernel of the report
into ``K`` parts, pictured on the rest mesh.

"The scene's kernels" are the kernel of the scene's own ``[method]`` (when it has one) and
those of the report's methods, each with its registry defaults filled, deduplicated; a
method without a kernel object is GLE with the exact kernel it is equivalent to (classic
ARAP, libigl's and gradient editing: the gradient kernel; naive Laplacian editing: the
bi-Laplacian kernel, :data:`arap_gle.viewer.session.EQUIVALENT_KERNELS`), and methods with
neither (none today) are left out. On a scene with a region of interest the kernels are the
ROI's and only its vertices are labelled (``-1`` elsewhere, grey in the picture).

``data.json`` gets, per scene, ``segmentation = {"k", "seed", "kernels": [{"label",
"kernel", "methods", "sizes", "image", "labels"}]}``: ``sizes`` the vertex count of every
part (label order), ``labels`` the file of the per-vertex labels (``.dmat``, beside the
picture).
"""
from __future__ import annotations

import json

import numpy as np

__all__ = ["scene_kernels", "segment_scene", "write_segmentation", "SEED"]

#: the seed of every report segmentation (landmarks and k-means: the same report, the same labels)
SEED = 0


def _kernel_label(t) -> str:
    """A short name of a normalised kernel table: ``exact gradient``, ``spectral r=100
    bilaplacian``, ``wavelets alpha=4`` ..."""
    kind = t["type"]
    pen = t.get("penalty")
    pen = " ".join(str(p) for p in pen) if isinstance(pen, (list, tuple)) else pen
    pen = pen.replace("alpha ", "alpha=").replace("beta ", "beta=") if isinstance(pen, str) else pen
    extra = [f"r={t['r']}"] if kind == "spectral" and "r" in t else []
    return " ".join([kind] + extra + ([str(pen)] if pen is not None else []))


def scene_kernels(scene, methods) -> list:
    """``[(label, kernel table, [method labels])]`` of a scene (module docstring), in order of
    first appearance: the scene's ``[method]`` first."""
    from ..kernels.spec import normalize
    from ..methods.registry import METHODS
    from ..viewer.session import EQUIVALENT_KERNELS

    found = {}
    for label, params in [(f"the scene's [method] ({scene.method.get('name')})", scene.method)] + list(methods):
        name = params.get("name")
        if name in METHODS and "kernel" in METHODS[name].defaults:
            table = normalize(params.get("kernel", METHODS[name].defaults["kernel"]))
        elif name in EQUIVALENT_KERNELS:
            table = normalize({"type": "exact", "penalty": EQUIVALENT_KERNELS[name]})
        else:
            continue
        key = json.dumps(table, sort_keys=True)
        found.setdefault(key, (_kernel_label(table), table, []))[2].append(label)
    return list(found.values())


def segment_scene(scene, methods, k) -> dict:
    """The segmentation of every kernel of ``scene`` (:func:`scene_kernels`) into ``k``
    parts: ``{"k", "seed", "kernels": [{"label", "kernel", "methods", "labels" (n,),
    "sizes"}]}``.

    Raises
    ------
    ValueError
        ``k`` not in ``1..n`` (the vertices of the scene's ROI), naming the scene.
    """
    from ..kernels.segmentation import segment
    from ..kernels.spec import make_kernel

    roi = scene.roi
    m = scene.mesh.n if roi is None else roi.n
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 1 <= k <= m:
        raise ValueError(f"{scene.path}: --segment must be a whole number from 1 to {m} (the "
                         f"{'vertices' if roi is None else 'vertices of its region of interest'}), got {k!r}")
    out = []
    for label, table, users in scene_kernels(scene, methods):
        kernel = make_kernel(scene.mesh, table, roi=roi)
        lab = segment(scene.mesh, kernel, int(k), roi=roi, seed=SEED)
        out.append({"label": label, "kernel": table, "methods": users, "labels": lab,
                    "sizes": np.bincount(lab[lab >= 0], minlength=int(k)).tolist()})
    return {"k": int(k), "seed": SEED, "kernels": out}


def write_segmentation(seg, mesh, camera, folder, slug) -> tuple:
    """Picture and ``.dmat`` of every kernel of ``seg`` (:func:`segment_scene`) in
    ``folder``; returns ``(doc, files)``: the ``data.json`` entry (no per-vertex arrays: the
    labels' file and sizes) and the files written."""
    from ..cli.segment import render_labels, write_dmat

    files, kernels = [], []
    for i, e in enumerate(seg["kernels"]):
        img, dm = f"segmentation_{i:02d}.png", f"segmentation_{i:02d}.dmat"
        files.append(render_labels(mesh, e["labels"], folder / img, camera))
        write_dmat(folder / dm, e["labels"])
        files.append(folder / dm)
        kernels.append({"label": e["label"], "kernel": e["kernel"], "methods": e["methods"],
                        "sizes": e["sizes"], "image": f"{slug}/{img}", "labels": f"{slug}/{dm}"})
    return {"k": seg["k"], "seed": seg["seed"], "kernels": kernels}, files


def segmentation_html(s, e) -> list:
    """The HTML of a scene's segmentation section (``e``: ``html.escape``)."""
    seg = s.get("segmentation")
    if not seg:
        return []
    parts = [f"<h3>Kernel segmentation (k = {seg['k']})</h3>"
             f'<p class="info">The vertices clustered by each kernel of the scene as their similarity '
             f"(paper §8; arap_gle.segment, seed {seg['seed']}), on the rest mesh; grey: outside the "
             f"region of interest.</p>"]
    figs = []
    for g in seg["kernels"]:
        cap = f"sizes {', '.join(str(x) for x in g['sizes'])}; for {', '.join(g['methods'])}"
        figs.append(f'<figure><img src="{e(g["image"])}" alt="segmentation: {e(g["label"])}" '
                    f'loading="eager"><figcaption><b>{e(g["label"])}</b>{e(cap)} '
                    f'(<a href="{e(g["labels"])}">labels</a>)</figcaption></figure>')
    parts.append('<div class="grid">' + "".join(figs) + "</div>")
    return parts


def segmentation_markdown(s) -> list:
    """The markdown lines of a scene's segmentation section."""
    seg = s.get("segmentation")
    if not seg:
        return []
    lines = [f"### Kernel segmentation (k = {seg['k']})", ""]
    for g in seg["kernels"]:
        lines.append(f"- **{g['label']}** (sizes {', '.join(str(x) for x in g['sizes'])}; for "
                     f"{', '.join(g['methods'])}): ![segmentation: {g['label']}]({g['image']}) "
                     f"([labels]({g['labels']}))")
    return lines + [""]
