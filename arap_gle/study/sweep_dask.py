"""Running a sweep on Dask (``dask.distributed``): a local cluster of single-threaded
worker processes (``--workers N``) or an existing cluster (``--scheduler ADDRESS``).

The client (this process) reads the sweep and scene files and sends each worker what it
needs (:class:`~arap_gle.study.sweep.SweepScene`: no file access on the workers), so a
cluster on other machines runs the same sweep with arap-gle installed there. The tasks:

1. one reference task per scene (:func:`~arap_gle.study.sweep.reference_task`, classic
   ARAP converged with Anderson over the scene's frames), kept in ``refs/`` for --resume;
2. one task per run (:func:`~arap_gle.study.sweep.run_task`), depending on its scene's
   reference; the client writes ``runs/<key>.npz`` as each one finishes.

A killed worker's task is run again by Dask on another (or the restarted) worker; a task
Dask gives up on (the worker died three times running it) is a row with the error, not
written to ``runs/``, so ``--resume`` tries it again. Bases (eigenbases, wavelet trees) are
built once per machine through the disk cache (:func:`arap_gle.cache.disk_cached`).
"""
from __future__ import annotations

import contextlib
import logging
import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import SceneError
from ..progress import progress_bar
from .extras import need
from ..outpaths import claim_output_dir, read_marker
from .sweep import (load_reference, load_run, plan_runs, prepare_scene, reference_key,
                    reference_task, results_table, run_task, save_reference, save_run, save_scene,
                    write_results)
from .sweep_spec import SweepSpec, load_sweep

__all__ = ["run_sweep", "dask_client", "check_workers", "SweepResult", "WORKER_ENV"]

#: the environment of every worker process of ``--workers``: one thread each
WORKER_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
              "NUMBA_NUM_THREADS": "1"}
_OURS = ("runs", "refs", "scenes", "plots", "results.parquet", "results.csv")


@dataclass
class SweepResult:
    """What :func:`run_sweep` returns.

    Attributes
    ----------
    table : pandas.DataFrame   the results (also in ``results.parquet`` / ``.csv``)
    out : Path
    runs : int                 runs of the sweep
    resumed : int              runs found finished in ``runs/`` and skipped
    ran : int                  runs computed now
    failed : int               runs with an error (their rows have ``error`` set)
    workers : int              worker threads of the cluster (0 when nothing ran)
    seconds : float            wall time of the tasks (first submitted to last done)
    task_seconds : float       time spent inside the tasks, summed over workers
    startup_seconds : float    starting (or connecting to) the cluster
    files : list of Path
    warnings : list of str
    """

    table: object
    out: Path
    runs: int
    resumed: int = 0
    ran: int = 0
    failed: int = 0
    workers: int = 0
    seconds: float = 0.0
    task_seconds: float = 0.0
    startup_seconds: float = 0.0
    files: list = field(default_factory=list)
    warnings: list = field(default_factory=list)

    @property
    def overhead_per_run(self) -> float:
        """Seconds per run that the workers were not inside a task:
        ``(seconds · workers − task_seconds) / ran`` (scheduling, transfers, idle tail)."""
        if not self.ran or not self.workers:
            return float("nan")
        return (self.seconds * self.workers - self.task_seconds) / self.ran


@contextlib.contextmanager
def dask_client(workers: int | None = None, scheduler: str | None = None):
    """A ``distributed.Client``: connected to ``scheduler`` (an address such as
    ``tcp://host:8786``), or to a new ``LocalCluster`` of ``workers`` single-threaded
    worker processes (default: the number of cores), closed on exit."""
    distributed = need("distributed")
    if scheduler is not None:
        client = distributed.Client(scheduler)
        try:
            yield client
        finally:
            client.close()
        return
    n = check_workers(workers)
    with _sigint_ignored():  # the worker processes inherit it: a Ctrl-C is the client's alone
        cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                           dashboard_address=":0", silence_logs=logging.CRITICAL,
                                           env=dict(WORKER_ENV))
    try:
        client = distributed.Client(cluster)
        try:
            yield client
        finally:
            client.close()
    finally:
        cluster.close()


def check_workers(workers) -> int:
    """The number of local workers (default: the number of cores); ``ValueError`` below 1."""
    n = int(workers) if workers is not None else (os.cpu_count() or 1)
    if n < 1:
        raise ValueError(f"--workers must be at least 1, got {workers}")
    return n


@contextlib.contextmanager
def _sigint_ignored():
    """SIGINT ignored while the block runs (main thread only; restored after). Processes
    started meanwhile inherit the ignored signal (Python installs its KeyboardInterrupt
    handler only where SIGINT has the default action), so a Ctrl-C in the terminal, sent to
    the whole process group, stops the client, which shuts the workers down, instead of
    ending each worker with a traceback."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def _prepare_out(out, spec, resume, overwrite):
    out = Path(out)
    marker = read_marker(out) if out.is_dir() else None
    inputs = [spec.path] + [p for _, p in spec.scenes]
    if marker is not None and marker.get("kind") == "sweep":
        done = list((out / "runs").glob("*.npz")) if (out / "runs").is_dir() else []
        if done and not (resume or overwrite):
            raise SceneError(f"{out} holds an earlier sweep ({len(done)} finished runs): --resume "
                             f"continues it (finished runs are kept), --overwrite starts over")
        if overwrite:
            for name in _OURS:
                p = out / name
                if p.is_dir():
                    shutil.rmtree(p)
                elif p.exists():
                    p.unlink()
    return claim_output_dir(out, "sweep", inputs=inputs, sweep_file=str(spec.path.resolve()),
                            complete=False)


def run_sweep(spec, out, workers=None, scheduler=None, client=None, resume=False, overwrite=False,
              progress=True, plots=True, on_run=None) -> SweepResult:
    """Run every run of a sweep not finished yet and write the results.

    Parameters
    ----------
    spec : SweepSpec or path of a sweep file
    out : path      the sweep folder (see :mod:`arap_gle.study.sweep`)
    workers : int   a LocalCluster of this many single-threaded worker processes
    scheduler : str the address of an existing Dask scheduler instead
    client : distributed.Client, optional, used as it is (tests, notebooks)
    resume : bool   keep the finished runs of ``out`` and run the others
    overwrite : bool  remove an earlier sweep's results from ``out`` first
    progress : bool a bar counting finished runs (on a terminal)
    plots : bool    write ``plots/<param>.png``
    on_run : callable ``(run, outcome)``, optional, called after each run computed now is
                    recorded (its file written)

    Returns
    -------
    SweepResult

    Raises
    ------
    SceneError (a ValueError)
        A bad sweep or scene file, or an ``out`` that holds files arap-gle did not write,
        or an earlier sweep without ``resume`` / ``overwrite``.
    RuntimeError
        dask, pandas or pyarrow missing (the ``sweep`` extra).
    KeyboardInterrupt
        Ctrl-C: the runs finished so far are in ``runs/`` and in a partial results table.
    """
    need("distributed"), need("pandas"), need("pyarrow")
    if workers is not None and scheduler is not None:
        raise ValueError("give --workers or --scheduler, not both")
    if scheduler is None and client is None:
        check_workers(workers)  # before any file is read or written
    if not isinstance(spec, SweepSpec):
        spec = load_sweep(spec)
    scenes = {entry: prepare_scene(entry, p, spec.frames[entry]) for entry, p in spec.scenes}
    out = _prepare_out(out, spec, resume, overwrite)
    for sc in scenes.values():
        save_scene(out, sc)
    current = {f"{sc.fingerprint}.npz" for sc in scenes.values()}
    for p in (out / "scenes").glob("*.npz"):  # a scene edited since an earlier sweep
        if p.name not in current:
            p.unlink()
    runs = plan_runs(spec, scenes)
    outcomes = {}
    for r in runs:
        got = load_run(out, r.key)
        if got is not None:
            outcomes[r.key] = got
    result = SweepResult(None, out, len(runs), resumed=len(outcomes), warnings=list(spec.warnings))
    todo = [r for r in runs if r.key not in outcomes]
    try:
        if todo:
            t0 = time.perf_counter()
            ctx = contextlib.nullcontext(client) if client is not None else dask_client(workers, scheduler)
            with ctx as cl:
                result.startup_seconds = time.perf_counter() - t0
                _execute(cl, todo, scenes, out, outcomes, result, progress, on_run)
    finally:
        result.table = results_table(runs, outcomes, scenes)
        result.failed = sum(1 for r in runs if r.key in outcomes and _failed(outcomes[r.key]))
        result.files = write_results(out, result.table)
        complete = all(isinstance(outcomes.get(r.key), dict) for r in runs)
        claim_output_dir(out, "sweep", sweep_file=str(spec.path.resolve()), complete=complete,
                         runs=len(runs))
    if plots:
        from .sweep_plots import write_plots
        swept = {k: {r.key for r in runs if k in spec.methods[r.grid - 1].swept} for k in spec.swept}
        result.files += write_plots(out / "plots", result.table, swept)
    return result


def _failed(outcome) -> bool:
    if not isinstance(outcome, dict):
        return True
    return any(r.get("error") for r in outcome["rows"])


def _execute(client, todo, scenes, out, outcomes, result, progress, on_run=None):
    """Submit the references and runs of ``todo``; record each run as it finishes."""
    from distributed import as_completed

    result.workers = sum(client.nthreads().values())
    needed = list(dict.fromkeys(r.scene for r in todo))
    scene_f = {e: client.scatter(scenes[e], hash=False) for e in needed}
    ref_f, ref_of = {}, {}  # scene -> future of its reference; submitted reference -> scene
    for e in needed:
        ref = load_reference(out, scenes[e])
        if ref is not None:
            ref_f[e] = client.scatter([ref], hash=False)[0]
        else:
            # a first wave of tasks: every run of the scene depends on it
            ref_f[e] = client.submit(reference_task, scene_f[e], pure=False, priority=10,
                                     key=f"arap-gle-reference-{reference_key(scenes[e])}")
            ref_of[ref_f[e].key] = e
    run_of = {}
    for r in todo:
        f = client.submit(run_task, scene_f[r.scene], r.params, ref_f[r.scene], r.key,
                          key=f"arap-gle-run-{r.key}", pure=False)
        run_of[f.key] = (f, r)
    submitted = [ref_f[e] for e in ref_of.values()] + [f for f, _ in run_of.values()]
    t0 = time.perf_counter()
    try:
        with progress_bar(len(todo) + result.resumed, "sweep", enabled=progress, unit="run") as bar:
            bar.update(result.resumed)
            for f in as_completed(submitted):
                if f.key in ref_of:
                    _reference_done(f, scenes[ref_of[f.key]], out, result)
                    continue
                run = run_of[f.key][1]
                try:
                    got = f.result()
                except Exception as exc:  # the task, not the run, failed (a worker died)
                    outcomes[run.key] = f"task failed: {type(exc).__name__}: {exc}"
                else:
                    save_run(out, run, got)
                    outcomes[run.key] = got
                    result.task_seconds += float(got.get("task_seconds") or 0.0)
                result.ran += 1
                bar.update(1)
                if on_run is not None:
                    on_run(run, outcomes[run.key])
    finally:
        result.seconds = time.perf_counter() - t0
        client.cancel(submitted)


def _reference_done(f, scene, out, result):
    try:
        ref = f.result()
    except Exception as exc:
        result.warnings.append(f"{scene.file}: the reference task failed: {type(exc).__name__}: {exc}")
        return
    result.task_seconds += float(ref.get("seconds") or 0.0)
    if "error" in ref:
        result.warnings.append(f"{scene.file}: {ref['error']}")
    else:
        save_reference(out, scene, ref)
