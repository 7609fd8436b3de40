"""``arap-gle study compare SCENE...``: every method on the same scenes, one table."""
from __future__ import annotations

import sys
import time
import warnings
from pathlib import Path

import numpy as np

from ..methods.arap_energy import arap_energy
from ..methods.registry import make_solver
from ..scene.loader import load_scene
from ..tables import markdown_table
from .metrics import reference_frames

__all__ = ["COMPARE_METHODS", "COMPARE_COLUMNS", "compare", "compare_scene", "compare_table"]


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
    largest distance from classic ARAP's result (both / bbox diagonal), iterations,
    seconds, converged, reason.
    """
    rows = []
    for p in scene_paths:
        rows += compare_scene(load_scene(p), methods, progress)[0]
    return rows


def compare_scene(scene, methods=COMPARE_METHODS, progress=True):
    """:func:`compare` on one loaded scene, also returning what each method computed.

    The distances are from the result of the last method named ``"arap"`` in ``methods``
    (classic ARAP); without one, from the converged reference
    (:data:`arap_gle.study.metrics.REFERENCE`).

    Returns
    -------
    rows : list of dict, as :func:`compare`
    runs : list of ``(label, params, EditResult, seconds)``, in the order of ``methods``
    """
    m, H, C = scene.mesh, scene.handles(), scene.targets(1.0)
    ref = None
    runs = []
    for label, params in methods:
        solver = make_solver(m, params)
        t = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            res = solver.solve(H, C)
        secs = time.perf_counter() - t
        if params["name"] == "arap":
            ref = res.U
        runs.append((label, params, res, secs))
        if progress:
            sys.stderr.write(f"[compare] {Path(scene.path).stem}: {label}: {res.iterations} it, {secs:.2f} s\n")
    if ref is None:
        ref = reference_frames(m, H, [C])[0][0].U
    E = arap_energy(m, "spokes_and_rims")
    rows = []
    for label, _, res, secs in runs:
        rows.append({"scene": Path(scene.path).stem, "method": label, "energy": float(E(res.U)),
                     "residual": res.handle_residual / m.bbox_diagonal,
                     "dist_arap": float(np.linalg.norm(res.U - ref, axis=1).max() / m.bbox_diagonal),
                     "iterations": res.iterations, "seconds": secs, "converged": res.converged,
                     "reason": res.reason})
    return rows, runs


#: The columns of :func:`compare_table` (``(key, header, format)``, :func:`arap_gle.tables.markdown_table`).
COMPARE_COLUMNS = [
    ("scene", "scene"), ("method", "method"), ("energy", "ARAP energy", "{:.4g}"),
    ("residual", "handle residual", "{:.1e}"), ("dist_arap", "max dist. from classic ARAP", "{:.2e}"),
    ("iterations", "iterations"), ("seconds", "seconds", "{:.2f}"), ("converged", "converged"),
    ("reason", "stop reason")]


def compare_table(rows) -> str:
    """The markdown table of :func:`compare` rows."""
    return markdown_table(rows, COMPARE_COLUMNS)
