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

__all__ = ["bar_case", "iterations_to", "compare_starts", "rotation_start_study", "rotation_start_table"]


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
    """A dict: the converged energy (the lowest final energy of the runs of ``iterations``),
    and for each start the iterations and seconds to reach it within ``rel``, the final and
    first energies. Starts: ``"default"`` (the rest pose with the targets written in),
    ``"positions"`` (rotation editing's positions, rotations refitted to them: the start
    before the propagated rotations were handed over) and ``"rotations"``
    (``init="rotations"``: those positions and, for the first global step, the propagated
    rotations). The rotation starts' seconds include the start's own cost."""
    from ..methods.editor import Editor
    from ..methods.rotation_editing import rotation_start
    ed = Editor(mesh, kernel, roi=roi, step=step)
    t = time.perf_counter()
    U0 = rotation_start(mesh, H, C, kernel=ed.kernel, roi=roi)
    t_start = time.perf_counter() - t
    out = {}
    for name, init in (("default", None), ("positions", U0), ("rotations", "rotations")):
        t = time.perf_counter()
        res = ed.solve(H, C, iterations=iterations, tol=0.0, init=init)
        out[name] = {"energies": list(res.energies), "seconds": time.perf_counter() - t,
                     "final": res.energies[-1]}
    E = min(min(o["energies"]) for o in out.values())
    rows = {"converged_energy": E, "start_seconds": t_start}
    for name, o in out.items():
        k = iterations_to(o["energies"], E, rel)
        extra = 0.0 if name == "default" else t_start  # "rotations" made its start inside solve
        per = (o["seconds"] - (t_start if name == "rotations" else 0.0)) / max(len(o["energies"]), 1)
        rows[name] = {"iterations": k, "seconds": None if k is None else k * per + extra,
                      "final": o["final"], "first": o["energies"][0]}
    return rows


#: the study's cases: (kind, degrees)
CASES = (("twist", 90.0), ("twist", 180.0), ("bend", 90.0), ("bend", 180.0))


def rotation_start_study(cases=CASES, steps=("correction", "subspace"), iterations=1500,
                         divisions=(48, 12, 12), rel=1e-5):
    """Rows of :func:`compare_starts` for the bar cases and editor steps (the subspace step
    with the spectral r = 100 kernel, the correction step with the exact gradient one)."""
    rows = []
    for kind, deg in cases:
        mesh, roi, H, C = bar_case(kind, deg, divisions)
        for step in steps:
            kernel = None
            if step == "subspace":
                from ..kernels.spec import make_kernel
                kernel = make_kernel(mesh, {"type": "spectral", "r": 100, "penalty": "gradient"}, roi=roi)
            r = compare_starts(mesh, H, C, roi=roi, step=step, iterations=iterations, rel=rel, kernel=kernel)
            rows.append({"case": f"{kind} {deg:g}°", "step": step, **r})
    return rows


def rotation_start_table(rows) -> str:
    """Markdown: iterations (seconds) to the converged energy within 1e-5 per start."""
    def cell(r):
        if r["iterations"] is None:
            return f"— (ends at {r['final']:.6g})"
        return f"{r['iterations']} ({r['seconds']:.2f} s)"
    out = ["| case | step | E* | default start | positions only | init=\"rotations\" | rotations / default |",
           "|---|---|---:|---:|---:|---:|---:|"]
    for r in rows:
        d, k = r["default"]["iterations"], r["rotations"]["iterations"]
        ratio = f"{k / d:.2f}" if d and k else "–"
        out.append(f"| {r['case']} | {r['step']} | {r['converged_energy']:.6g} | {cell(r['default'])} | "
                   f"{cell(r['positions'])} | {cell(r['rotations'])} | {ratio} |")
    return "\n".join(out)


if __name__ == "__main__":  # python -m arap_gle.study.rotation_start [ITERATIONS]
    import sys
    print(rotation_start_table(rotation_start_study(iterations=int(sys.argv[1]) if len(sys.argv) > 1 else 1500)))
