"""How much a rotation-aware start saves ARAP (issue 22, step 3): the editor's local/global
iterations started from :func:`~arap_gle.methods.rotation_editing.rotation_start` against the
default start (the rest pose with the targets written in), counted until the ARAP energy is
within ``rel`` of the converged energy.

The bar cases are the shipped twist and bend scenes (fixed end as the ROI's boundary) at 90°
and 180°: the twist turns the far cap about the long axis; the bend turns it about y and
moves it where a circular arc of the bar's length would put it.
"""
from __future__ import annotations

import time

import numpy as np

__all__ = ["bar_case", "iterations_to", "compare_starts"]


def bar_case(kind: str, degrees: float, divisions=(48, 12, 12)):
    """``(mesh, roi, H, C)``: the 4×1×1 bar with its x = −2 cap fixed (the ROI's boundary) and
    its x = +2 cap twisted (``kind="twist"``) or bent (``"bend"``) by ``degrees``."""
    from ..mesh import shapes
    from ..mesh.roi import ROI
    from ..scene.transforms import rotation_matrix
    mesh = shapes.bar((4.0, 1.0, 1.0), divisions)
    x = mesh.V[:, 0]
    fixed = np.flatnonzero(x < x.min() + 0.01)
    H = np.flatnonzero(x > x.max() - 0.01)
    c = mesh.V[H].mean(axis=0)
    th = np.radians(degrees)
    if kind == "twist":
        R, to = rotation_matrix([1, 0, 0], degrees), c
    elif kind == "bend":
        r = 4.0 / th
        R = rotation_matrix([0, 1, 0], -degrees)
        to = np.array([-2.0 + r * np.sin(th), 0.0, r * (1 - np.cos(th))])
    else:
        raise ValueError(f"unknown bar case {kind!r}; expected 'twist' or 'bend'")
    C = (mesh.V[H] - c) @ R.T + to
    return mesh, ROI.complement(mesh, fixed), H, C


def iterations_to(energies, target, rel=1e-5):
    """The first iteration count whose energy is within ``rel`` (relative) of ``target``,
    or ``None``."""
    e = np.asarray(energies)
    hit = np.flatnonzero(e - target <= rel * abs(target))
    return int(hit[0]) + 1 if hit.size else None


def compare_starts(mesh, H, C, roi=None, step="correction", iterations=1000, rel=1e-5, kernel=None):
    """A dict: the converged energy (the lower final energy of the two runs of
    ``iterations``), and for each start (``"default"``, ``"rotations"``) the iterations and
    seconds to reach it within ``rel``, the final energy, and (rotations) the start's own cost."""
    from ..methods.editor import Editor
    from ..methods.rotation_editing import rotation_start
    ed = Editor(mesh, kernel, roi=roi, step=step)
    t = time.perf_counter()
    U0 = rotation_start(mesh, H, C, roi=roi)
    t_start = time.perf_counter() - t
    out = {}
    for name, init in (("default", None), ("rotations", U0)):
        t = time.perf_counter()
        res = ed.solve(H, C, iterations=iterations, tol=0.0, init=init)
        out[name] = {"energies": list(res.energies), "seconds": time.perf_counter() - t,
                     "final": res.energies[-1]}
    E = min(min(out["default"]["energies"]), min(out["rotations"]["energies"]))
    rows = {"converged_energy": E, "start_seconds": t_start}
    for name, o in out.items():
        k = iterations_to(o["energies"], E, rel)
        per = o["seconds"] / max(len(o["energies"]), 1)
        rows[name] = {"iterations": k, "seconds": None if k is None else k * per + (t_start if name == "rotations" else 0.0),
                      "final": o["final"], "first": o["energies"][0]}
    return rows
