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

__all__ = ["bar_case", "iterations_to", "compare_starts", "rotation_start_study", "rotation_start_table",
           "rotation_profile", "rotation_profile_table"]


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


def rotation_profile(kind: str, degrees: float, divisions=(48, 12, 12), bins=8, iterations=1500):
    """Why a start helps or not: the propagated rotations against converged ARAP's, per
    vertex, by position along the bar.

    Converged ARAP: the editor with the exact gradient kernel (classic ARAP), Anderson,
    ``iterations`` with ``tol = 0``; its rotations are the local step's at the converged
    shape (spokes and rims, the ROI's ``R ∪ B`` vertices); the propagated ones are
    :func:`~arap_gle.rotation_editing`'s ``info["rotations"]`` there. Rotations are
    split into their turn about the case's axis (x for the twist, y for the bend) and the
    rest (the cross-section's own deformation, which no rotation interpolated from the caps
    carries): the twist / swing decomposition about that axis, whose twist angle is averaged
    per bin as an angle (circular mean), so that half a turn does not wrap.

    Returns
    -------
    dict
        ``rows``: per x-bin ``x0, x1``, the mean axial angle of ARAP and of the propagated
        rotations (degrees), the mean and largest angle between the two rotations, and the
        RMS of ARAP's off-axis (swing) angle (degrees); ``section["extents"]``: the converged
        shape's cross-section at mid-bar, its two principal extents over the rest section's
        (1, 1 when the section keeps its shape; a flattened section has one above and one
        below 1); ``start_gap`` / ``energy``: the start's ARAP energy over the
        converged one, minus 1, and the converged energy.
    """
    from ..methods.editor import Editor
    from ..methods.roi_energy import roi_arap_energy
    from ..methods.rotation_editing import rotation_editing
    mesh, roi, H, C = bar_case(kind, degrees, divisions)
    ed = Editor(mesh, roi=roi)
    ref = ed.solve(H, C, iterations=iterations, tol=0.0)
    E = roi_arap_energy(roi, "spokes_and_rims")
    Rs, _ = E.local(ref.U[roi.vertices])
    start = rotation_editing(mesh, H, C, ed.kernel, roi=roi)
    ids = E.order[:E.n_rot]
    Rp = start.info["rotations"][ids]
    cos = (np.einsum("kab,kab->k", Rp, Rs) - 1.0) / 2.0
    err = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    axis = np.array([1.0, 0.0, 0.0]) if kind == "twist" else np.array([0.0, 1.0, 0.0])
    ts, os_ = _twist_swing(Rs, axis)
    tp, _ = _twist_swing(Rp, axis)
    x = mesh.V[ids, 0]
    edges = np.linspace(x.min(), x.max(), bins + 1)
    rows = []
    for a, b in zip(edges[:-1], edges[1:]):
        s = (x >= a) & (x <= b)
        rows.append({"x0": float(a), "x1": float(b), "arap_deg": _circular_mean_deg(ts[s]),
                     "propagated_deg": _circular_mean_deg(tp[s]),
                     "error_mean_deg": float(err[s].mean()), "error_max_deg": float(err[s].max()),
                     "arap_off_axis_deg": float(np.degrees(np.sqrt((os_[s] ** 2).mean())))})
    mid = np.abs(mesh.V[:, 0] - mesh.V[:, 0].mean()) < 0.5 * (mesh.V[:, 0].max() - mesh.V[:, 0].min()) / divisions[0]
    rest, now = _section_extents(mesh.V[mid]), _section_extents(ref.U[mid])
    Es = float(min(ref.energies))
    return {"case": f"{kind} {degrees:g}°", "rows": rows, "energy": Es, "start_gap": float(start.energy - Es) / Es if Es > 0 else float(start.energy),
            "section": {"extents": (now / rest).tolist()}}


def _twist_swing(R, axis):
    """``(twist, swing)`` angles (radians) of (k, 3, 3) rotations about ``axis``: ``R =
    swing · twist`` with the twist about the axis (its angle in (−π, π]) and the swing about
    an axis normal to it; from the quaternion ``(v, w)``: ``twist = 2 atan2(v·axis, w)``,
    ``swing = 2 arccos √(w² + (v·axis)²)``. Unlike the rotation vector's component along the
    axis, the twist angle does not jump where the rotation passes half a turn."""
    from scipy.spatial.transform import Rotation
    q = Rotation.from_matrix(R).as_quat()  # (x, y, z, w)
    va, w = q[:, :3] @ axis, q[:, 3]
    t = 2.0 * np.arctan2(va, w)
    t = (t + np.pi) % (2.0 * np.pi) - np.pi
    return t, 2.0 * np.arccos(np.clip(np.sqrt(w * w + va * va), 0.0, 1.0))


def _circular_mean_deg(t):
    """The circular mean of angles ``t`` (radians), in degrees."""
    return float(np.degrees(np.arctan2(np.sin(t).mean(), np.cos(t).mean())))


def _section_extents(P):
    """(2,) the two principal extents of a cross-section's vertices ``P`` (k, 3): square roots
    of the two largest eigenvalues of their covariance (the smallest is across the section),
    largest first; rotation-invariant, so a twisted or turned section keeps its rest values."""
    Q = P - P.mean(axis=0)
    lam = np.linalg.eigvalsh(Q.T @ Q / len(Q))[::-1]
    return np.sqrt(lam[:2])


def rotation_profile_table(prof) -> str:
    """Markdown of :func:`rotation_profile`: one row per x-bin."""
    out = [f"{prof['case']}: start energy {prof['start_gap']:.3g} above converged ARAP's ({prof['energy']:.6g}); "
           "converged ARAP's mid-bar cross-section: principal extents "
           f"{' × '.join(f'{e:.3f}' for e in prof['section']['extents'])} of the rest section's", "",
           "| x | ARAP axial angle | propagated axial angle | angle between them: mean | max | ARAP off-axis rotation (RMS) |",
           "|---|---:|---:|---:|---:|---:|"]
    for r in prof["rows"]:
        out.append(f"| {r['x0']:+.1f} … {r['x1']:+.1f} | {r['arap_deg']:.1f}° | {r['propagated_deg']:.1f}° | "
                   f"{r['error_mean_deg']:.1f}° | {r['error_max_deg']:.1f}° | {r['arap_off_axis_deg']:.1f}° |")
    return "\n".join(out)


if __name__ == "__main__":  # python -m arap_gle.study.rotation_start [ITERATIONS] [--profile]
    import sys
    its = int(sys.argv[1]) if len(sys.argv) > 1 and sys.argv[1].isdigit() else 1500
    print(rotation_start_table(rotation_start_study(iterations=its)))
    if "--profile" in sys.argv:
        for kind, deg in (("bend", 90.0), ("twist", 90.0), ("twist", 180.0)):
            print()
            print(rotation_profile_table(rotation_profile(kind, deg, iterations=its)))
