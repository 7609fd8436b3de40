"""``arap-gle bench sweep``: the issue-14 sweep (knight and bumpy, spectral r ∈ {20, 100}
× step × γ ∈ {0, 1e-4}, 5 frames) on a local Dask cluster of 1 and of 2 workers, in one
process, and the per-run overhead of Dask.

Both clusters are started first and the repeats alternate between them (1, 2, 1, 2, ...)
so that a change of the machine's load hits both alike. The bases are built once before
timing (the disk cache), the workers warmed (imports, numba) and every sweep writes into
a fresh folder. Reported per cluster: the median wall time of a sweep (first task
submitted to last result), the time inside the tasks summed over the workers, the per-run
overhead ``(wall · workers − task time) / runs`` (scheduling, transfers, the idle tail),
and, apart, the round trip of a no-op task and the speed-up of pure-CPU tasks (what two
cores give on the machine as loaded then: other processes share them).
"""
from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

from .harness import BenchResult, Stopwatch, log, median

__all__ = ["bench_sweep", "sweep_toml"]

DEFAULT_REPEATS = 3
_REPO_SCENES = Path(__file__).resolve().parents[2] / "scenes"


def sweep_toml(scenes, frames=5, step=None) -> str:
    """The benchmark's sweep file. ``step``: the values of the arap-gle ``step`` parameter
    to sweep (None: not swept, for a registry without it)."""
    # JSON strings and lists are TOML strings and arrays
    lines = [f"scenes = {json.dumps([str(s) for s in scenes])}", f"frames = {int(frames)}",
             "[[method]]", 'name = "arap-gle"']
    if step:
        lines.append(f"step = {json.dumps(list(step))}")
    lines += ["gamma = [0.0, 1e-4]", 'kernel = { type = "spectral", r = [20, 100], penalty = "gradient" }']
    return "\n".join(lines) + "\n"


def _noop(x):
    return x


def _spin(n):
    """Pure CPU work (no BLAS, no memory traffic): the calibration of what 2 cores give
    on the machine as loaded at the time."""
    x = 0
    for i in range(n):
        x = (x * 31 + i) % 1000003
    return x


def _warm():
    """Imports and a tiny solve in a worker (numba compiles or loads its cache once)."""
    from arap_gle import shapes
    from arap_gle.methods.registry import make_solver

    m = shapes.icosphere(1)
    make_solver(m, {"name": "arap", "iterations": 2}).solve([0], m.V[[0]])
    return os.getpid()


def bench_sweep(sizes=None, repeats=DEFAULT_REPEATS, armadillo=True):
    """Time the sweep on 1 and 2 workers (``sizes`` and ``armadillo`` are not used)."""
    from ..kernels.eigenbasis import eigenbasis
    from ..methods.registry import METHODS
    from ..scene.data import default_scene_path
    from ..scene.loader import load_scene
    from ..study.sweep_dask import dask_client, run_sweep
    from ..study.sweep_spec import load_sweep

    scenes = [default_scene_path()]
    bumpy = _REPO_SCENES / "bumpy.toml"
    notes = []
    try:
        load_scene(bumpy)
        scenes.append(bumpy)
    except (OSError, ValueError) as exc:
        notes.append(f"bumpy left out: {exc}")
    step = ["correction", "subspace"] if "step" in METHODS["arap-gle"].keys else None
    if step is None:
        notes.append("arap-gle has no `step` parameter yet: the sweep is without it (half the runs); "
                     "it is swept as soon as the registry accepts it")
    with tempfile.TemporaryDirectory(prefix="arap-gle-bench-sweep-") as tmp:
        tmp = Path(tmp)
        spec_path = tmp / "SWEEP.toml"
        spec_path.write_text(sweep_toml(scenes, 5, step))
        spec = load_sweep(spec_path)
        n_runs = len(spec.grid())
        log(f"{n_runs} runs; building the bases once (disk cache)")
        for s in scenes:
            m = load_scene(s).mesh
            for r in (20, 100):
                eigenbasis(m, r, progress=False)
        clusters, startup = {}, {}
        stack = []
        try:
            for n in (1, 2):
                with Stopwatch() as sw:
                    ctx = dask_client(workers=n)
                    client = ctx.__enter__()
                    stack.append(ctx)
                    client.run(_warm)
                startup[n] = sw.seconds
                clusters[n] = client
                log(f"{n} worker(s): cluster started and warmed in {startup[n]:.1f} s")
            times = {1: [], 2: []}
            for rep in range(max(1, int(repeats))):
                for n in (1, 2):
                    res = run_sweep(spec, tmp / f"out-{n}-{rep}", client=clusters[n], progress=False,
                                    plots=False)
                    times[n].append(res)
                    log(f"repeat {rep + 1}, {n} worker(s): {res.seconds:.2f} s, tasks {res.task_seconds:.2f} s, "
                        f"overhead {1e3 * res.overhead_per_run:.0f} ms/run, {res.failed} failed runs")
            spin = {1: [], 2: []}
            for rep in range(max(1, int(repeats))):
                for n in (1, 2):
                    with Stopwatch() as sw:
                        clusters[n].gather(clusters[n].map(_spin, [2_000_000] * 8, pure=False))
                    spin[n].append(sw.seconds)
            spin_speedup = median(spin[1]) / median(spin[2])
            log(f"calibration: 8 CPU-bound tasks, speed-up {spin_speedup:.2f} on 2 workers")
            client = clusters[1]
            k = 200
            client.gather(client.map(_noop, range(10), pure=False))
            with Stopwatch() as sw:
                client.gather(client.map(_noop, range(k), pure=False))
            noop_ms = 1e3 * sw.seconds / k
            with Stopwatch() as sw:
                for i in range(50):
                    client.submit(_noop, i, pure=False).result()
            noop_rt_ms = 1e3 * sw.seconds / 50
        finally:
            for ctx in reversed(stack):
                ctx.__exit__(None, None, None)
    rows = []
    med = {n: median([r.seconds for r in times[n]]) for n in (1, 2)}
    for n in (1, 2):
        rs = times[n]
        rows.append({"workers": n, "runs": n_runs, "wall_s": med[n],
                     "task_s": median([r.task_seconds for r in rs]),
                     "overhead_ms": 1e3 * median([r.overhead_per_run for r in rs]),
                     "speedup": med[1] / med[n], "startup_s": startup[n],
                     "failed": rs[-1].failed})
    extra = (f"Speed-up on 2 workers: **{med[1] / med[2]:.2f}×** (median of {len(times[1])} sweeps each). "
             f"A no-op task through the scheduler (1 worker): {noop_ms:.2f} ms each in a batch of {k}, "
             f"{noop_rt_ms:.1f} ms one at a time (submit, wait, result). What 2 cores gave at the time: "
             f"8 pure-CPU tasks (no BLAS, no memory traffic) ran {spin_speedup:.2f}× faster on 2 workers "
             f"than on 1 (load average {os.getloadavg()[0]:.1f} after the runs).")
    return BenchResult(
        f"Sweep on a local Dask cluster: {n_runs} runs ({', '.join(Path(s).stem for s in scenes)}; spectral r ∈ "
        f"{{20, 100}}{' × step' if step else ''} × γ ∈ {{0, 1e-4}}; 5 frames each), 1 vs 2 single-threaded workers",
        rows,
        [("workers", "workers"), ("runs", "runs"), ("wall_s", "sweep wall time", "{:.2f} s"),
         ("task_s", "time in tasks (sum)", "{:.2f} s"), ("overhead_ms", "Dask overhead per run", "{:.0f} ms"),
         ("speedup", "speed-up", "{:.2f}×"), ("startup_s", "cluster start + warm-up", "{:.1f} s"),
         ("failed", "failed runs")],
        extra=extra, notes=notes)
