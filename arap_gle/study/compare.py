"""``arap-gle study compare SCENE...``: every method on the same scenes, one table."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from ..methods.arap_energy import arap_energy
from ..scene.loader import load_scene
from ..scene.solve import laplacian_of, scene_solver, solve_frames
from ..tables import markdown_table
from .metrics import REFERENCE_LABEL, scene_reference, table_energy

__all__ = ["COMPARE_METHODS", "COMPARE_COLUMNS", "compare", "compare_scene", "compare_table", "write_compare"]


#: The methods compared by ``arap-gle study compare`` (name, method table).
COMPARE_METHODS = [
    ("naive Laplacian", {"name": "naive-laplacian"}),
    ("classic ARAP", {"name": "arap", "iterations": 200, "tol": 1e-6}),
    ("libigl ARAP", {"name": "libigl-arap", "iterations": 200, "tol": 1e-6}),
    ("ARAP-GLE exact gradient", {"name": "arap-gle", "iterations": 200, "tol": 1e-6,
                                 "kernel": {"type": "exact", "penalty": "gradient"}}),
    ("ARAP-GLE exact bi-Laplacian", {"name": "arap-gle", "iterations": 200, "tol": 1e-6,
                                     "kernel": {"type": "exact", "penalty": "bilaplacian"}}),
    ("ARAP-GLE spectral r=100 bi-Laplacian, γ=1e-4", {"name": "arap-gle", "iterations": 200, "tol": 1e-6, "gamma": 1e-4,
                                                "kernel": {"type": "spectral", "r": 100, "penalty": "bilaplacian"}}),
    ("ARAP-GLE spectral r=100 gradient, γ=1e-4", {"name": "arap-gle", "iterations": 200, "tol": 1e-6, "gamma": 1e-4,
                                            "kernel": {"type": "spectral", "r": 100, "penalty": "gradient"}}),
    ("ARAP-GLE subspace step, spectral r=100", {"name": "arap-gle", "iterations": 200, "tol": 1e-6,
                                                "step": "subspace", "accelerate": "anderson",
                                                "kernel": {"type": "spectral", "r": 100, "penalty": "gradient"}}),
]


def compare(scene_paths, methods=COMPARE_METHODS, progress=True):
    """Run every method on the final targets (t = 1) of every scene, from the rest pose.

    Returns rows: scene, method, ARAP energy (spokes and rims), handle residual and the
    largest distance from the converged reference (both / bbox diagonal), iterations,
    seconds, converged, stop, reason, the mesh's Laplacian.
    """
    rows = []
    for p in scene_paths:
        rows += compare_scene(load_scene(p), methods, progress)[0]
    return rows


def compare_scene(scene, methods=COMPARE_METHODS, progress=True, reference=None):
    """:func:`compare` on one loaded scene, also returning what each method computed.

    Every method runs as ``arap-gle run --frames 1`` runs it: the scene's solver
    (:func:`arap_gle.scene.solve.scene_solver`: its region of interest, the method's every
    option), its solver handles and targets at t = 1, from the rest pose. The distances are
    from the converged reference (:data:`arap_gle.study.metrics.REFERENCE`, on the scene's
    ROI), the one reports colour their images by.

    Parameters
    ----------
    reference : EditResult, optional
        The reference, when the caller has computed it (:func:`~arap_gle.study.metrics.scene_reference`).

    Returns
    -------
    rows : list of dict, as :func:`compare`
    runs : list of ``(label, params, EditResult, seconds)``, in the order of ``methods``
    reference : EditResult, the reference the distances are from
    """
    m = scene.mesh
    H, C = scene.solver_handles(), scene.solver_targets(1.0)
    runs = []
    for label, params in methods:
        solver = scene_solver(scene, params)
        (res, secs), = solve_frames(solver, H, [C])
        runs.append((label, params, res, secs))
        if progress:
            sys.stderr.write(f"[compare] {Path(scene.path).stem}: {label}: {res.iterations} it, {secs:.2f} s\n")
    ref = reference if reference is not None else scene_reference(scene)[0][0]
    E = arap_energy(m, table_energy(m))  # spokes and rims (elements on a tet mesh)
    lap = laplacian_of(m)
    rows = []
    for label, _, res, secs in runs:
        rows.append({"scene": Path(scene.path).stem, "method": label, "energy": float(E(res.U)),
                     "residual": res.handle_residual / m.bbox_diagonal,
                     "dist_arap": float(np.linalg.norm(res.U - ref.U, axis=1).max() / m.bbox_diagonal),
                     "iterations": res.iterations, "seconds": secs, "converged": res.converged,
                     "stop": str(getattr(res, "stop", "")), "reason": res.reason, "laplacian": lap})
    return rows, runs, ref


def write_compare(rows, out, title="arap-gle study compare") -> list:
    """``compare.md`` (the table), ``compare.json`` (the rows) and ``compare.png`` (energy
    and distance from the reference per method and scene) in ``out`` (an arap-gle output
    folder, created). Returns the files written."""
    import json

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from ..outpaths import atomic_write, jsonable

    out = Path(out)
    files = [atomic_write(out / "compare.md", f"# {title}\n\nDistances are from the reference: "
                          f"{REFERENCE_LABEL}.\n\n{compare_table(rows)}\n"),
             atomic_write(out / "compare.json", json.dumps(jsonable({"reference": REFERENCE_LABEL,
                                                                     "rows": rows}), indent=1) + "\n")]
    scenes = list(dict.fromkeys(r["scene"] for r in rows))
    fig = Figure(figsize=(11, 1.2 + 0.45 * len(rows)), constrained_layout=True)
    FigureCanvasAgg(fig)
    ax_e, ax_d = fig.subplots(1, 2, sharey=True)
    labels = [f"{r['scene']}: {r['method']}" for r in rows]
    y = np.arange(len(rows))
    colours = [f"C{scenes.index(r['scene']) % 10}" for r in rows]
    ax_e.barh(y, [r["energy"] for r in rows], color=colours)
    ax_d.barh(y, [max(r["dist_arap"], 1e-16) for r in rows], color=colours)
    ax_e.set_yticks(y, labels, fontsize=7)
    ax_e.invert_yaxis()
    ax_e.set_xlabel("ARAP energy (spokes and rims)")
    ax_d.set_xscale("log")
    ax_d.set_xlabel("max distance from the reference / diagonal")
    fig.suptitle(f"{title} (reference: {REFERENCE_LABEL})", fontsize=9)
    png = out / "compare.png"
    fig.savefig(png, dpi=90)
    return files + [png]


#: The columns of :func:`compare_table` (``(key, header, format)``, :func:`arap_gle.tables.markdown_table`).
COMPARE_COLUMNS = [
    ("scene", "scene"), ("method", "method"), ("energy", "ARAP energy", "{:.4g}"),
    ("residual", "handle residual", "{:.1e}"), ("dist_arap", "max dist. from the reference", "{:.2e}"),
    ("iterations", "iterations"), ("seconds", "seconds", "{:.2f}"), ("converged", "converged"),
    ("stop", "stop"), ("reason", "stop reason"), ("laplacian", "Laplacian")]


def compare_table(rows) -> str:
    """The markdown table of :func:`compare` rows."""
    return markdown_table(rows, COMPARE_COLUMNS)
