"""Parameter sweeps (``arap-gle sweep``): the runs of a sweep file, what one run computes,
the files a sweep folder keeps, and the results table. How the runs are distributed is
:mod:`arap_gle.study.sweep_dask`; the plots are :mod:`arap_gle.study.sweep_plots`.

A *run* is one scene with one parameter set: every frame of the scene, each warm-started
from the previous one (frame 0 from the rest pose), as ``arap-gle run`` does; it gives one
row per frame. Each frame is measured against the *reference* of that frame: classic ARAP
converged with Anderson (:data:`arap_gle.study.metrics.REFERENCE`), over the same
warm-started sequence, computed once per scene.

The sweep folder (``--out``)::

    .arap-gle.json      marker: arap-gle wrote this folder (kind "sweep")
    scenes/<fp>.npz     each scene's mesh, handles, frame times and targets (for reports)
    refs/<key>.npz      each scene's reference frames
    runs/<key>.npz      one file per finished run (its rows, traces, last frame): what
                        --resume skips
    results.parquet, results.csv, plots/<param>.png

Every file is written under a temporary name and renamed (:func:`atomic_write`), so a
Ctrl-C or a killed process leaves whole files only.
"""
from __future__ import annotations

import contextlib
import hashlib
import io
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from solvers.threads import blas_threads

from ..cache import array_key
from ..mesh.mesh import Mesh
from ..mesh.roi import ROI
from ..mesh.tetmesh import TetMesh, is_tet_mesh, surface_faces
from ..outpaths import atomic_write, jsonable
from ..scene.loader import load_scene
from ..scene.solve import laplacian_of, solve_frames, solver_for, with_dynamics
from .extras import need
from .metrics import REFERENCE, PeakMemory, energy_of, relative_energy
from .sweep_spec import flatten, full_params

__all__ = ["SweepScene", "Run", "prepare_scene", "plan_runs", "reference_task", "run_task",
           "save_run", "load_run", "save_reference", "load_reference", "save_scene", "load_scene_file",
           "results_table", "write_results", "METRICS", "RESOURCE_COLUMNS", "KEY_COLUMNS", "FORMAT"]

#: version of the run files and keys: bump when what a run computes changes (2: the scene's
#: region of interest, the stop and the Laplacian)
FORMAT = 2
#: metric columns of the results, in order (parameters come before them)
METRICS = ["arap_energy", "arap_energy_rel", "handle_residual", "dist_arap", "iterations",
           "converged", "stop", "reason", "laplacian", "error"]
#: measured resources: differ between two runs of the same sweep by nature
RESOURCE_COLUMNS = ["seconds", "setup_seconds", "peak_rss_mb"]
#: what identifies a row (with the parameter columns)
KEY_COLUMNS = ["run_key", "scene", "scene_file", "method", "label"]


@dataclass
class SweepScene:
    """What a worker needs of a scene (no file access: a remote worker gets this).

    ``handles`` and ``targets[k]`` are the solver's handles and their targets of frame ``k``
    at time ``times[k]`` (``scene.solver_handles()``, ``scene.solver_targets(t)``); ``F`` the
    triangles drawn (a tet scene's boundary surface) and ``T`` the tets of a tet scene (``None``:
    a triangle mesh); ``roi`` the
    free vertices of the scene's region of interest (``None``: the whole mesh);
    ``fingerprint`` hashes the mesh, handles, targets and ROI (run keys include it, so an
    edited scene is run again on ``--resume``)."""

    file: str
    name: str
    resolved: str
    V: np.ndarray
    F: np.ndarray
    mesh_name: str
    handles: np.ndarray
    groups: list
    times: list
    targets: list
    camera: dict | None
    description: str
    fingerprint: str
    roi: np.ndarray | None = None
    dynamics: dict | None = None  # the scene's [dynamics] table: every method's solve a time step
    T: np.ndarray | None = None  # (m, 4) tets of a tet scene
    laplacian: str = "auto"  # the scene's [mesh] laplacian (a triangle mesh's operators)

    def mesh(self):
        """A new Mesh (empty caches): every run starts from the same state, whichever runs
        its worker did before (an eigenbasis of larger r kept in memory would otherwise
        serve a smaller one, differing in the last bits)."""
        if self.T is not None:
            return TetMesh(self.V, self.T, name=self.mesh_name)
        return Mesh(self.V, self.F, name=self.mesh_name, laplacian=self.laplacian)

    def roi_of(self, mesh):
        """The scene's region of interest on ``mesh`` (an ROI or ``None``)."""
        return None if self.roi is None else ROI(mesh, self.roi)

    def solver(self, mesh, params):
        """The scene's solver for ``params`` on ``mesh`` (:func:`arap_gle.scene.solve.solver_for`
        with the scene's ROI and ``[dynamics]``, as :func:`~arap_gle.scene.solve.scene_solver`
        makes it)."""
        return solver_for(mesh, with_dynamics(params, self.dynamics, f"{self.file}: "), self.roi_of(mesh))


@dataclass
class Run:
    """One run of the sweep: ``params`` as written (with ``name``), ``full`` with every
    default filled, ``flat`` the flattened ``full`` (the table's parameter columns)."""

    scene: str
    grid: int
    params: dict
    full: dict
    flat: dict
    key: str
    label: str


def prepare_scene(entry: str, path, frames: int | None) -> SweepScene:
    """Load a scene of the sweep (``entry`` as written in ``scenes``, ``path`` resolved)."""
    sc = load_scene(path)
    times = sc.frame_times(frames)
    targets = [np.ascontiguousarray(sc.solver_targets(t)) for t in times]
    H = sc.solver_handles()
    roi = None if sc.roi is None else np.asarray(sc.roi.vertices, dtype=np.int64)
    extra = () if roi is None else (np.asarray([-1], dtype=np.int64), roi)  # no ROI: the old keys
    dyn = None if sc.dynamics is None else dict(sc.dynamics)
    if dyn is not None:  # the same targets with and without time steps are other runs
        extra = extra + (np.frombuffer(json.dumps(jsonable(dyn), sort_keys=True).encode(), np.uint8),)
    T = np.asarray(sc.mesh.T, dtype=np.int64) if is_tet_mesh(sc.mesh) else None
    elements = sc.mesh.F if T is None else T  # a tet scene's fingerprint is of its tets
    lap = laplacian_of(sc.mesh)
    if lap == "intrinsic":  # other operators, other runs (cotan: the old keys)
        extra = extra + (np.frombuffer(b"laplacian=intrinsic", np.uint8),)
    fp = array_key(sc.mesh.V, elements, H, np.asarray(times), *targets, *extra)
    return SweepScene(entry, Path(entry).stem, str(Path(path).resolve()), sc.mesh.V,
                      np.asarray(surface_faces(sc.mesh), dtype=np.int64), sc.mesh.name, H,
                      [(g.name, g.ids) for g in sc.groups], times, targets, sc.camera,
                      sc.description, fp, roi, dyn, T, "auto" if T is not None else lap)


def _hash(obj) -> str:
    return hashlib.sha1(json.dumps(jsonable(obj), sort_keys=True).encode()).hexdigest()[:20]


def reference_key(scene: SweepScene) -> str:
    return _hash({"scene": scene.fingerprint, "reference": REFERENCE, "v": FORMAT})


def plan_runs(spec, scenes: dict) -> list:
    """Every :class:`Run` of ``spec`` (``scenes``: entry -> SweepScene), in the order of
    :meth:`SweepSpec.grid`; parameter sets equal after filling defaults run once."""
    runs, seen = [], set()
    names = [g.name for g in spec.methods]
    for entry, grid, params in spec.grid():
        full = full_params(params)
        flat = {k: v for k, v in flatten(full).items() if k != "name"}
        key = _hash({"scene": scenes[entry].fingerprint, "params": full, "reference": REFERENCE,
                     "v": FORMAT})
        if key in seen:
            continue
        seen.add(key)
        label = grid.name + (f" #{grid.index}" if names.count(grid.name) > 1 else "")
        given = flatten({k: v for k, v in params.items() if k != "name"})
        shown = [f"{k}={_short(given[k])}" for k in grid.swept if k in given]
        if shown:
            label += ": " + ", ".join(shown)
        runs.append(Run(entry, grid.index, params, full, flat, key, label))
    return runs


def _short(v) -> str:
    return f"{v:g}" if isinstance(v, float) else (json.dumps(v) if isinstance(v, list) else str(v))


# --------------------------------------------------------------------------------------
# what the workers run
# --------------------------------------------------------------------------------------
@contextlib.contextmanager
def one_thread():
    """BLAS and numba on one thread (restored after): a worker is one core's worth, and
    the results of threaded reductions differ in the last bits with the thread count,
    which would make a sweep's numbers depend on its workers. (``--workers`` also sets
    ``OPENBLAS_NUM_THREADS`` etc. in the worker processes; a cluster of ``--scheduler``
    may not have.)"""
    import numba

    before = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        with blas_threads(1):
            yield
    finally:
        numba.set_num_threads(before)


def reference_task(scene: SweepScene) -> dict:
    """The reference frames of a scene: ``{"U": [(n,3)...], "energy": [...],
    "iterations": [...], "converged": [...], "reason": [...], "seconds": float}``, or
    ``{"error": message}`` (the runs are then recorded without distances)."""
    t0 = time.perf_counter()
    with one_thread():
        try:
            mesh = scene.mesh()
            E = energy_of(mesh)
            frames = solve_frames(scene.solver(mesh, dict(REFERENCE)), scene.handles, scene.targets,
                                  stop_on_failure=scene.dynamics is not None)
        except Exception as exc:  # recorded, never the end of the sweep
            return {"error": f"reference failed: {type(exc).__name__}: {exc}"}
        if len(frames) < len(scene.targets):  # a time step failed: no later frames to measure against
            bad = frames[-1][0]
            return {"error": f"reference failed: time step {len(frames) - 1} failed ({bad.stop}: {bad.reason})"}
    return {"U": [np.asarray(r.U, dtype=np.float64) for r, _ in frames],
            "energy": [E(r.U) for r, _ in frames],
            "iterations": [int(r.iterations) for r, _ in frames],
            "converged": [bool(r.converged) for r, _ in frames],
            "stop": [str(getattr(r, "stop", "")) for r, _ in frames],
            "reason": [str(r.reason) for r, _ in frames],
            "seconds": time.perf_counter() - t0}


def run_task(scene: SweepScene, params: dict, ref: dict | None, key: str = "") -> dict:
    """One run: every frame of ``scene`` with the method ``params``, measured against the
    reference ``ref`` (:func:`reference_task`). Never raises for the run's own failures:
    a method that cannot be built, or a frame that raises, gives rows with ``error`` set
    (frames after a failed one are not run: they have no warm start).

    Returns
    -------
    dict: ``key``; ``rows`` (one dict per frame: ``frame``, ``t``, the metrics and the
    resources); ``traces`` (per frame: ``energies``, ``residuals`` per iteration); ``U``
    the last frame's positions (None if it failed); ``task_seconds`` the whole run.
    """
    t_task = time.perf_counter()
    rows, traces, U_last = [], [], None
    ref_ok = ref is not None and "error" not in ref
    with one_thread(), PeakMemory() as peak:
        mesh = scene.mesh()
        diag = mesh.bbox_diagonal
        E = energy_of(mesh)
        error, solver_built = None, False
        t0 = time.perf_counter()
        lap = laplacian_of(mesh)
        try:
            solver = scene.solver(mesh, params)
            solver_built = True
        except Exception as exc:
            error = f"{type(exc).__name__}: {exc}"
        setup = time.perf_counter() - t0

        def on_frame(k, res, secs):
            U = np.asarray(res.U, dtype=np.float64)
            e = E(U)
            row = {"arap_energy": e, "handle_residual": float(res.handle_residual) / diag,
                   "iterations": int(res.iterations), "converged": bool(res.converged),
                   "stop": str(getattr(res, "stop", "")), "reason": str(res.reason), "laplacian": lap,
                   "error": None, "seconds": secs}
            if ref_ok:
                row["arap_energy_rel"] = relative_energy(e, ref["energy"][k], mesh)
                row["dist_arap"] = float(np.linalg.norm(U - ref["U"][k], axis=1).max() / diag)
            rows.append(row)
            traces.append({"energies": [float(x) for x in res.energies],
                           "residuals": [float(x) / diag for x in (res.residuals or [res.handle_residual])]})

        if error is None:
            try:
                # a time step that failed leaves the simulation no state to go on from (its
                # velocity would be of a diverged shape): the later steps are not run
                frames = solve_frames(solver, scene.handles, scene.targets, on_frame,
                                      stop_on_failure=scene.dynamics is not None)
                if len(frames) == len(scene.targets):  # a run ended at a failed time step
                    # has no last frame (its shape is of an earlier time: not drawn as the last)
                    U_last = np.asarray(frames[-1][0].U, dtype=np.float64)
            except Exception as exc:
                error = f"frame {len(rows)}: {type(exc).__name__}: {exc}"
    failed_at = len(rows)
    if error is None and failed_at < len(scene.times):  # a failed time step ended the run
        bad = rows[-1]
        for k in range(failed_at, len(scene.times)):
            rows.append({"error": f"not run: time step {failed_at - 1} failed ({bad['stop']}: {bad['reason']}); "
                                  "a simulation does not go on from a failed step"})
            traces.append({"energies": [], "residuals": []})
    for k in range(failed_at, len(scene.times)):
        if error is None:
            break
        # a method that cannot be built fails every frame alike; a failed frame ends the run
        later = k > failed_at and solver_built
        rows.append({"error": f"not run (no warm start): {error}" if later else error})
        traces.append({"energies": [], "residuals": []})
    for k, row in enumerate(rows):
        row.update({"frame": k, "t": float(scene.times[k]), "setup_seconds": setup,
                    "peak_rss_mb": peak.mb})
    return {"key": key, "rows": rows, "traces": traces, "U": U_last,
            "task_seconds": time.perf_counter() - t_task,
            "reference_error": None if ref is None or ref_ok else ref["error"]}


# --------------------------------------------------------------------------------------
# the sweep folder's files
# --------------------------------------------------------------------------------------
def _npz_bytes(arrays: dict) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def _meta(obj) -> np.ndarray:
    return np.array(json.dumps(jsonable(obj)))


def save_run(out, run: Run, outcome: dict) -> Path:
    """``runs/<key>.npz``: the run's rows and traces (JSON) and last frame."""
    arrays = {"meta": _meta({"key": run.key, "format": FORMAT, "params": run.full, "label": run.label,
                             "scene": run.scene, "rows": outcome["rows"], "traces": outcome["traces"],
                             "task_seconds": outcome.get("task_seconds"),
                             "reference_error": outcome.get("reference_error")})}
    if outcome.get("U") is not None:
        arrays["U"] = np.asarray(outcome["U"], dtype=np.float64)
    d = Path(out) / "runs"
    d.mkdir(exist_ok=True)
    return atomic_write(d / f"{run.key}.npz", _npz_bytes(arrays))


def load_run(out, key: str) -> dict | None:
    """A finished run's outcome (as :func:`run_task` returned it), or None if absent,
    unreadable or of another key / format."""
    p = Path(out) / "runs" / f"{key}.npz"
    if not p.is_file():
        return None
    try:
        with np.load(p, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            U = z["U"] if "U" in z.files else None
    except Exception:
        return None
    if meta.get("key") != key or meta.get("format") != FORMAT:
        return None
    rows = [{k: (float("nan") if v is None and k in _FLOATS else v) for k, v in r.items()}
            for r in meta["rows"]]
    return {"key": key, "rows": rows, "traces": meta["traces"], "U": U,
            "task_seconds": meta.get("task_seconds"), "reference_error": meta.get("reference_error"),
            "label": meta.get("label"), "params": meta.get("params")}


_FLOATS = {"arap_energy", "arap_energy_rel", "handle_residual", "dist_arap", "seconds",
           "setup_seconds", "peak_rss_mb"}


def save_reference(out, scene: SweepScene, ref: dict) -> Path:
    d = Path(out) / "refs"
    d.mkdir(exist_ok=True)
    arrays = {"meta": _meta({k: v for k, v in ref.items() if k != "U"} | {"format": FORMAT}),
              **{f"U{k}": U for k, U in enumerate(ref.get("U", []))}}
    return atomic_write(d / f"{reference_key(scene)}.npz", _npz_bytes(arrays))


def load_reference(out, scene: SweepScene) -> dict | None:
    p = Path(out) / "refs" / f"{reference_key(scene)}.npz"
    if not p.is_file():
        return None
    try:
        with np.load(p, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            if meta.pop("format", None) != FORMAT:
                return None
            if "error" not in meta:
                meta["U"] = [z[f"U{k}"] for k in range(len(scene.times))]
    except Exception:
        return None
    return meta


def save_scene(out, scene: SweepScene) -> Path:
    """``scenes/<fingerprint>.npz``: what a report needs to draw the scene's runs."""
    d = Path(out) / "scenes"
    d.mkdir(exist_ok=True)
    meta = {"file": scene.file, "name": scene.name, "resolved": scene.resolved, "mesh_name": scene.mesh_name,
            "groups": [(n, []) for n, _ in scene.groups], "times": scene.times, "camera": scene.camera,
            "description": scene.description, "fingerprint": scene.fingerprint,
            "dynamics": scene.dynamics, "laplacian": scene.laplacian}
    arrays = {"meta": _meta(meta), "V": scene.V, "F": scene.F, "handles": scene.handles,
              **{f"group{k}": ids for k, (_, ids) in enumerate(scene.groups)},
              **{f"targets{k}": C for k, C in enumerate(scene.targets)},
              **({} if scene.roi is None else {"roi": np.asarray(scene.roi, dtype=np.int64)}),
              **({} if scene.T is None else {"T": np.asarray(scene.T, dtype=np.int64)})}
    return atomic_write(d / f"{scene.fingerprint}.npz", _npz_bytes(arrays))


def load_scene_file(path) -> SweepScene:
    """A scene saved by :func:`save_scene`."""
    with np.load(path, allow_pickle=False) as z:
        meta = json.loads(str(z["meta"]))
        groups = [(n, z[f"group{k}"]) for k, (n, _) in enumerate(meta["groups"])]
        targets = [z[f"targets{k}"] for k in range(len(meta["times"]))]
        return SweepScene(meta["file"], meta["name"], meta["resolved"], z["V"], z["F"], meta["mesh_name"],
                          z["handles"], groups, meta["times"], targets, meta["camera"],
                          meta["description"], meta["fingerprint"], z["roi"] if "roi" in z.files else None,
                          meta.get("dynamics"), z["T"] if "T" in z.files else None,
                          meta.get("laplacian", "auto"))


# --------------------------------------------------------------------------------------
# the table
# --------------------------------------------------------------------------------------
def param_columns(runs) -> list:
    """Every parameter column (flattened keys, first seen first), renamed ``param.<key>``
    where a key would clash with a fixed column."""
    keys = list(dict.fromkeys(k for r in runs for k in r.flat))
    fixed = set(KEY_COLUMNS) | set(METRICS) | set(RESOURCE_COLUMNS) | {"frame", "t"}
    return [(k, f"param.{k}" if k in fixed else k) for k in keys]


def _typed(pd, values):
    """One column with one type: bools, whole numbers, floats, or strings (lists and
    tables as JSON); missing values as NA (a parameter another method does not have)."""
    present = [v for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))]
    if present and all(isinstance(v, bool) for v in present):
        return pd.array(values, dtype="boolean")
    if present and all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        return pd.array(values, dtype="Int64")
    if present and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
        return pd.array([np.nan if v is None else float(v) for v in values], dtype="float64")
    return pd.array([None if v is None else (v if isinstance(v, str) else json.dumps(v)) for v in values],
                    dtype="string")


def results_table(runs, outcomes: dict, scenes: dict):
    """The results DataFrame: one row per run and frame, runs in plan order.

    Columns: ``run_key, scene, scene_file, method, label``, the parameters, ``frame, t``,
    :data:`METRICS`, :data:`RESOURCE_COLUMNS`. A run without an outcome (not finished) has
    no rows; ``outcomes[key]`` may be an error string (the run's task failed outside the
    run: a worker died), which gives rows with only ``error`` set.
    """
    pd = need("pandas")
    pcols = param_columns(runs)
    data = {c: [] for c in KEY_COLUMNS + [c for _, c in pcols] + ["frame", "t"] + METRICS + RESOURCE_COLUMNS}
    for run in runs:
        out = outcomes.get(run.key)
        if out is None:
            continue
        sc = scenes[run.scene]
        rows = out["rows"] if isinstance(out, dict) else [{"frame": k, "t": float(t), "error": out}
                                                         for k, t in enumerate(sc.times)]
        for row in rows:
            data["run_key"].append(run.key)
            data["scene"].append(sc.name)
            data["scene_file"].append(run.scene)
            data["method"].append(run.full["name"])
            data["label"].append(run.label)
            for k, c in pcols:
                data[c].append(run.flat.get(k))
            for c in ["frame", "t"] + METRICS + RESOURCE_COLUMNS:
                data[c].append(row.get(c))
    cols = {}
    for c, v in data.items():
        if c in _FLOATS or c == "t":
            cols[c] = pd.array([np.nan if x is None else float(x) for x in v], dtype="float64")
        elif c in ("frame", "iterations"):
            cols[c] = pd.array(v, dtype="Int64")
        elif c == "converged":
            cols[c] = pd.array(v, dtype="boolean")
        elif c in ("stop", "reason", "laplacian", "error") or c in KEY_COLUMNS:
            cols[c] = pd.array(v, dtype="string")
        else:
            cols[c] = _typed(pd, v)
    return pd.DataFrame(cols)


def write_results(out, df) -> list:
    """``results.parquet`` and ``results.csv`` (each written whole, then renamed)."""
    out = Path(out)
    buf = io.BytesIO()
    df.to_parquet(buf, index=False)
    p1 = atomic_write(out / "results.parquet", buf.getvalue())
    p2 = atomic_write(out / "results.csv", df.to_csv(index=False))
    return [p1, p2]
