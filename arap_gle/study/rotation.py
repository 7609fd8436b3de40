"""``arap-gle study rotation``: the editor's two global steps against classic ARAP (issue 12).

For every scene, kernel and step the editor's result is compared with classic ARAP
converged with Anderson acceleration (:class:`~arap_gle.methods.editor.Editor` with the
exact gradient kernel, the scene's region of interest, ``tol`` 1e-12): the ARAP energy
relative to it, the largest vertex distance from it, the handle residual (both / bbox
diagonal), the iterations, the time per iteration and why the run stopped.

Every run uses the scene's region of interest (:attr:`Scene.roi`): the complement of the
unmoving handle groups, intersected with the ``[roi]`` table when there is one, so a
spectral kernel there is the ROI's Dirichlet eigenbasis (the "ROI basis"); a scene without
one (the knight) uses the whole mesh's Laplace–Beltrami eigenbasis.

``bar_twist`` runs as 10 frames of 18° (``t = k / 10``), each warm-started from the same
method's previous frame (the reference too); the last frame is reported. The other scenes
run their final frame (``t = 1``) from the rest pose.

The correction step runs without acceleration (its fixed-point map minimises no energy, so
an energy-safeguarded Anderson step has nothing to guard); the subspace step runs with
Anderson, and again plainly for the iteration count (``plain_iterations``).
"""
from __future__ import annotations

import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from ..kernels.spectral import SpectralKernel
from ..kernels.wavelets import AUTO_DENSE_MAX_N, WaveletKernel
from ..methods.arap_energy import arap_energy
from ..methods.editor import Editor
from ..scene.loader import load_scene
from ..tables import markdown_table

__all__ = ["ROTATION_SCENES", "ROTATION_COLUMNS", "rotation_study", "rotation_scene", "rotation_table",
           "handle_ablation", "ablation_table", "ABLATION", "ABLATION_COLUMNS",
           "write_rotation", "scene_path", "scene_frames"]

#: the scenes of issue 12, item 4 (names of ``scenes/*.toml``)
ROTATION_SCENES = ("knight", "bar_twist", "bar_bend", "bumpy", "paper_fig1", "armadillo_arm")

#: wavelet penalty of the study (μ = 1/j²)
WAVELET_PENALTY = ("alpha", 2.0)


def scene_path(name) -> Path:
    """A scene file: ``name`` itself when it is a file, else ``scenes/<name>.toml`` of the
    repository this package was loaded from."""
    p = Path(name)
    if p.is_file():
        return p
    repo = Path(__file__).resolve().parents[2] / "scenes" / f"{p.stem}.toml"
    if repo.is_file():
        return repo
    raise FileNotFoundError(f"no scene {name!r} (neither a file nor scenes/{p.stem}.toml)")


def scene_frames(scene) -> list:
    """The times run, in order: ``bar_twist`` 10 frames of 18° (``k / 10``), else ``[1.0]``."""
    if Path(scene.path).stem == "bar_twist":
        return [k / 10 for k in range(1, 11)]
    return [1.0]


def _run_frames(editor, H, targets, iterations, tol, init=None):
    """Solve the frames in order, each from the previous result; ``(results, seconds)``."""
    results, secs = [], 0.0
    U = init
    for C in targets:
        t = time.perf_counter()
        res = editor.solve(H, C, iterations=iterations, tol=tol, init=U)
        secs += time.perf_counter() - t
        results.append(res)
        U = res.U if np.all(np.isfinite(res.U)) else None
    return results, secs


def rotation_scene(scene, ranks=(20, 100, 300), penalties=("gradient", "bilaplacian"),
                   steps=("correction", "subspace"), wavelets=True, iterations=300, tol=1e-7,
                   ref_iterations=5000, ref_tol=1e-12, progress=True, plain=True):
    """The rows of one loaded scene (:func:`rotation_study`)."""
    name = Path(scene.path).stem
    m, roi = scene.mesh, scene.roi
    dom_n = m.n if roi is None else roi.n
    diag = m.bbox_diagonal
    H = scene.solver_handles()
    times = scene_frames(scene)
    targets = [scene.solver_targets(t) for t in times]
    E = arap_energy(m, "spokes_and_rims")
    if roi is None:
        roi_basis = "n/a (whole mesh)"
    elif scene.roi_spec:
        roi_basis = f"yes: [roi] table, {dom_n} of {m.n}"
    else:
        roi_basis = f"yes: complement of fixed groups, {dom_n} of {m.n}"
    frames_note = f"{len(times)} frames warm-started, last reported" if len(times) > 1 else "t = 1 from rest"

    def log(msg):
        if progress:
            sys.stderr.write(f"[rotation] {name}: {msg}\n")
            sys.stderr.flush()

    # the reference: classic ARAP (exact gradient kernel) with Anderson, to convergence
    t0 = time.perf_counter()
    ref_ed = Editor(m, accelerate="anderson", roi=roi)
    ref_ed.set_handles(H)
    setup = time.perf_counter() - t0
    refs, secs = _run_frames(ref_ed, H, targets, ref_iterations, ref_tol)
    ref = refs[-1]
    Uref, Eref = ref.U, float(E(ref.U))
    its = sum(r.iterations for r in refs)
    base = {"scene": name, "n": m.n, "domain_n": dom_n, "roi_basis": roi_basis, "frames": frames_note}
    rows = [{**base, "kernel": "exact (classic ARAP)", "penalty": "gradient", "r": dom_n, "step": "correction",
             "accelerate": "anderson", "ratio": 1.0, "dist": 0.0, "handle": ref.handle_residual / diag,
             "iterations": ref.iterations, "iterations_all": its, "plain_iterations": None,
             "converged": all(r.converged for r in refs), "reason": ref.reason,
             "ms_per_iteration": 1e3 * secs / max(its, 1), "setup_s": setup, "reference_energy": Eref,
             "trace": [1.0 * e / Eref for e in ref.energies], "note": "reference"}]
    log(f"reference: E = {Eref:.6g}, {ref.iterations} it (all frames {its}), {ref.reason}")

    kernels = []  # (label, penalty, r, factory, subspace_rank, note)
    rs = sorted({min(int(r), dom_n) for r in ranks if int(r) >= 1})
    for r in rs:
        for pen in penalties:
            kernels.append(("spectral", pen, r, (lambda r=r, pen=pen: SpectralKernel(m, r, pen, roi=roi,
                                                                                      progress=False)),
                            None, ""))
    if wavelets:
        if dom_n <= AUTO_DENSE_MAX_N:
            kernels.append(("wavelets (mesh)", f"alpha {WAVELET_PENALTY[1]:g}", None,
                            lambda: WaveletKernel(m, "mesh", penalty=WAVELET_PENALTY, roi=roi, progress=False),
                            min(max(rs), dom_n), ""))
        else:
            kernels.append(("wavelets (mesh)", f"alpha {WAVELET_PENALTY[1]:g}", None, None, None,
                            f"skipped: {dom_n} vertices > {AUTO_DENSE_MAX_N} (the dense wavelet tree and the "
                            "subspace step's dense basis are O(n²); the sparse tree has no basis)"))

    for label, pen, r, factory, srank, note in kernels:
        if factory is None:
            for step in steps:
                rows.append({**base, "kernel": label, "penalty": pen, "r": None, "step": step, "note": note,
                             "trace": []})
            log(f"{label}: {note}")
            continue
        t0 = time.perf_counter()
        kernel = factory()
        kernel_s = time.perf_counter() - t0
        for step in steps:
            acc = "anderson" if step == "subspace" else None
            rr = r if r is not None else (srank if step == "subspace" else dom_n)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # least-squares GLE systems
                t0 = time.perf_counter()
                ed = Editor(m, kernel, step=step, accelerate=acc, roi=roi,
                            subspace_rank=srank if step == "subspace" else None)
                ed.set_handles(H)
                setup = time.perf_counter() - t0
                res_all, secs = _run_frames(ed, H, targets, iterations, tol)
                plain_its = None
                if step == "subspace" and plain:
                    ed.accelerate = None  # same prepared subspace, plain local/global iterations
                    plain_res, _ = _run_frames(ed, H, targets, iterations, tol)
                    plain_its = plain_res[-1].iterations
            res = res_all[-1]
            its = sum(x.iterations for x in res_all)
            finite = bool(np.all(np.isfinite(res.U)))
            row = {**base, "kernel": label, "penalty": pen, "r": rr, "step": step, "accelerate": acc or "none",
                   "ratio": float(E(res.U)) / Eref if finite else float("nan"),
                   "dist": float(np.linalg.norm(res.U - Uref, axis=1).max() / diag) if finite else float("nan"),
                   "handle": res.handle_residual / diag, "iterations": res.iterations, "iterations_all": its,
                   "plain_iterations": plain_its, "converged": res.converged, "reason": res.reason,
                   "ms_per_iteration": 1e3 * secs / max(its, 1), "setup_s": setup + kernel_s,
                   "trace": [float(e) / Eref for e in res.energies], "note": note}
            sub = getattr(ed.set_handles(H), "problem", None) if step == "subspace" else None
            if sub is not None:  # the subspace's rank and how many constraints it can meet
                row["subspace_rank"] = int(sub.S.rank)
                row["constraint_rank"] = int(sub.constraint_rank)
            rows.append(row)
            log(f"{label} {pen} r={rr} {step}: ratio {row['ratio']:.4g}, dist {row['dist']:.2e}, "
                f"handle {row['handle']:.1e}, {res.iterations} it ({row['ms_per_iteration']:.1f} ms/it), "
                f"{res.reason}")
    return rows


def rotation_study(scenes=None, ranks=(20, 100, 300), penalties=("gradient", "bilaplacian"),
                   steps=("correction", "subspace"), wavelets=True, iterations=300, tol=1e-7, out=None,
                   progress=True, ref_iterations=5000, ref_tol=1e-12, plain=True):
    """Rows (dicts) of the rotation study (module docstring) over ``scenes`` (names or paths,
    default :data:`ROTATION_SCENES`); with ``out`` also :func:`write_rotation` (after every
    scene, so that a long study leaves what it finished).

    Row keys: scene, n, domain_n, roi_basis, frames, kernel, penalty, r, step, accelerate,
    ratio (final ARAP energy / the reference's), dist (largest distance from the reference /
    bbox diagonal), handle (handle residual / diagonal), iterations (last frame),
    iterations_all (all frames), plain_iterations (subspace step without Anderson),
    converged, reason, ms_per_iteration, setup_s, trace (energy / reference energy per
    iteration of the last frame), note.
    """
    rows = []
    for s in (ROTATION_SCENES if not scenes else scenes):
        rows += rotation_scene(load_scene(scene_path(s)), ranks, penalties, steps, wavelets, iterations, tol,
                               ref_iterations, ref_tol, progress, plain)
        if out is not None:
            write_rotation(rows, out)
    return rows


#: the columns of :func:`rotation_table` (``(key, header, format)``)
ROTATION_COLUMNS = [
    ("scene", "scene"), ("roi_basis", "ROI basis"), ("kernel", "kernel"), ("penalty", "penalty"), ("r", "r"),
    ("step", "step"), ("ratio", "E / E_ARAP", "{:.4g}"), ("dist", "max dist. / diag", "{:.2e}"),
    ("handle", "handle res. / diag", "{:.1e}"), ("iterations", "iterations"),
    ("plain_iterations", "plain it."), ("converged", "converged"),
    ("ms_per_iteration", "ms / it", "{:.2f}"), ("reason", "stop reason")]


def _short_reason(row):
    if row.get("note") and not row.get("reason"):  # a row that did not run: its note
        return row["note"]
    reason = str(row.get("reason") or "")
    return reason.replace("|", "/")


def rotation_table(rows) -> str:
    """The markdown table of :func:`rotation_study` rows."""
    return markdown_table([{**r, "reason": _short_reason(r)} for r in rows], ROTATION_COLUMNS)


def _label(row):
    if row["kernel"].startswith("exact"):
        return "classic ARAP (reference)"
    pen = {"gradient": "grad", "bilaplacian": "bilap"}.get(row["penalty"], row["penalty"])
    return f"{row['kernel']} {pen} r={row['r']}, {row['step']}"


def write_rotation(rows, out_dir):
    """``rotation.md`` (the table), ``rotation.json`` (the rows, with traces) and one
    ``trace_<scene>.png`` per scene (energy / reference vs iteration, log y) in ``out_dir``
    (an arap-gle output folder, :func:`arap_gle.outpaths.claim_output_dir`).
    Returns the paths written."""
    from ..outpaths import atomic_write, claim_output_dir

    out = claim_output_dir(out_dir, "study-rotation")
    paths = [atomic_write(out / "rotation.md", rotation_table(rows) + "\n"),
             atomic_write(out / "rotation.json", json.dumps(rows, indent=1, default=_json_default) + "\n")]
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colors = {}
    for scene in dict.fromkeys(r["scene"] for r in rows):
        fig, ax = plt.subplots(figsize=(8.0, 5.0))
        for r in rows:
            if r["scene"] != scene or not r.get("trace"):
                continue
            y = np.asarray(r["trace"], float)
            y = np.where(np.isfinite(y) & (y > 0), y, np.nan)
            ref = r["kernel"].startswith("exact")
            key = (r["kernel"], r["r"] if not r["kernel"].startswith("wavelets") else None)
            c = "k" if ref else colors.setdefault(key, f"C{len(colors) % 10}")
            ls = "-" if (ref or r["step"] == "subspace") else ":"
            if not ref and r["penalty"] == "bilaplacian":
                ls = "--" if r["step"] == "subspace" else "-."
            ax.semilogy(np.arange(1, y.size + 1), y, ls, color=c, lw=2.0 if ref else 1.2, label=_label(r))
        ax.axhline(1.0, color="0.5", lw=0.6)
        ax.set_xlabel("iteration" + (" (last frame)" if any(r["scene"] == scene and "frames warm" in
                                                           r.get("frames", "") for r in rows) else ""))
        ax.set_ylabel("ARAP energy / classic ARAP's converged energy")
        ax.set_title(f"{scene}: energy traces (solid/dashed: subspace; dotted/dash-dot: correction)", fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6, ncol=2, loc="upper right")
        fig.tight_layout()
        p = out / f"trace_{scene}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths


def _json_default(x):
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.floating,)):
        return float(x)
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)


#: the handle-function ablation of docs/rotation.md: every subset, without and with lifted functions
ABLATION = [(hf, lifted) for hf in ((), ("columns",), ("skinning",), ("columns", "skinning"))
            for lifted in (0, 30)]


def handle_ablation(scenes=("knight", "bar_bend"), r=100, iterations=300, tol=1e-7, progress=True):
    """Subspace step (Anderson) with the spectral gradient basis of rank ``r`` and every
    :data:`ABLATION` choice of handle functions and lifted functions, against classic
    ARAP (t = 1 from rest). Rows: scene, handle_functions, lifted, ratio, dist, handle,
    iterations, rank (of the subspace), constraint_rank (of the l hard handles), l, seconds."""
    rows = []
    for s in scenes:
        sc = load_scene(scene_path(s))
        m, roi, H, C = sc.mesh, sc.roi, sc.solver_handles(), sc.solver_targets(1.0)
        E, diag = arap_energy(m, "spokes_and_rims"), m.bbox_diagonal
        ref = Editor(m, accelerate="anderson", roi=roi).solve(H, C, iterations=5000, tol=1e-12)
        Eref = float(E(ref.U))
        K = SpectralKernel(m, min(r, m.n if roi is None else roi.n), "gradient", roi=roi, progress=False)
        for hf, lifted in ABLATION:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                t0 = time.perf_counter()
                ed = Editor(m, K, step="subspace", accelerate="anderson", roi=roi, handle_functions=hf,
                            lifted=lifted)
                res = ed.solve(H, C, iterations=iterations, tol=tol)
                secs = time.perf_counter() - t0
            sub = ed.set_handles(H).problem
            rows.append({"scene": Path(sc.path).stem, "handle_functions": "+".join(hf) or "none",
                         "lifted": lifted, "ratio": float(E(res.U)) / Eref,
                         "dist": float(np.linalg.norm(res.U - ref.U, axis=1).max() / diag),
                         "handle": res.handle_residual / diag, "iterations": res.iterations,
                         "rank": int(sub.S.rank), "constraint_rank": int(sub.constraint_rank), "l": int(H.size),
                         "seconds": secs, "reason": res.reason})
            if progress:
                sys.stderr.write(f"[ablation] {rows[-1]['scene']} {rows[-1]['handle_functions']} lifted "
                                 f"{lifted}: ratio {rows[-1]['ratio']:.4g}\n")
    return rows


#: the columns of :func:`ablation_table`
ABLATION_COLUMNS = [
    ("scene", "scene"), ("handle_functions", "handle functions"), ("lifted", "lifted"),
    ("ratio", "E / E_ARAP", "{:.4g}"), ("dist", "max dist. / diag", "{:.2e}"),
    ("handle", "handle res. / diag", "{:.1e}"), ("iterations", "iterations"), ("rank", "subspace rank"),
    ("constraint_rank", "constraint rank"), ("l", "handles"), ("seconds", "s", "{:.1f}")]


def ablation_table(rows) -> str:
    """The markdown table of :func:`handle_ablation` rows."""
    return markdown_table(rows, ABLATION_COLUMNS)
