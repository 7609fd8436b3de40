"""Sweeps on Dask (issue 14): the same rows on 2 workers as on 1, failed runs as rows, a
killed worker and an interrupted sweep resumed give the table of an uninterrupted one,
the sweep file's errors name the key, and only the sweep modules import dask/pandas."""
from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import REPO, SCENES

pytest.importorskip("distributed", reason="sweeps need the 'sweep' extra: pip install -e '.[sweep]'")
pd = pytest.importorskip("pandas", reason="sweeps need the 'sweep' extra: pip install -e '.[sweep]'")
pytest.importorskip("pyarrow", reason="sweeps need the 'sweep' extra: pip install -e '.[sweep]'")

from arap_gle.errors import SceneError  # noqa: E402
from arap_gle.study.sweep import RESOURCE_COLUMNS  # noqa: E402
from arap_gle.study.sweep_spec import load_sweep  # noqa: E402

# slow runs (classic ARAP, plain iterations, tol = 0: every iteration) so that a test can
# interrupt the sweep
SWEEP = """\
scenes = ["{knight}"]
frames = 2
[[method]]
name = "arap-gle"
gamma = [0.0, 1e-4]
kernel = {{ type = "spectral", r = [10, 20], penalty = "gradient" }}
[[method]]
name = "arap-gle"
kernel = {{ type = "spectral", r = 100000 }}     # more pairs than vertices: failed runs
[[method]]
name = "naive-laplacian"
[[method]]
name = "arap"
tol = 0.0
accelerate = "none"
iterations = [300, 301, 302, 303, 304, 305, 306, 307]
"""
N_RUNS = 4 + 1 + 1 + 8


def _env(cache):
    env = dict(os.environ)
    env.update({"PYTHONPATH": str(REPO) + os.pathsep + env.get("PYTHONPATH", ""),
                "OPENBLAS_NUM_THREADS": "1", "ARAP_GLE_CACHE": str(cache), "MPLBACKEND": "Agg",
                "ARAP_GLE_QUIET": "1"})
    return env


def _sweep_file(folder):
    folder.mkdir(parents=True, exist_ok=True)
    p = folder / "SWEEP.toml"
    p.write_text(SWEEP.format(knight=os.path.relpath(SCENES / "knight.toml", folder)))
    return p


def _cli(args, cache, timeout=600, **kw):
    return subprocess.run([sys.executable, "-m", "arap_gle", "sweep", *map(str, args)], env=_env(cache),
                          capture_output=True, text=True, timeout=timeout, cwd=REPO, **kw)


def _table(out):
    df = pd.read_parquet(Path(out) / "results.parquet")
    return df.drop(columns=RESOURCE_COLUMNS).sort_values(["run_key", "frame"]).reset_index(drop=True)


def _same(a, b):
    pd.testing.assert_frame_equal(a, b, check_exact=True)


@pytest.fixture(scope="module")
def sweeps(tmp_path_factory):
    """The sweep on 1 and on 2 workers, each with its own basis cache (both build)."""
    base = tmp_path_factory.mktemp("sweep")
    sweep = _sweep_file(base / "spec")
    outs = {}
    for n in (1, 2):
        out = base / f"out{n}"
        r = _cli([sweep, "--out", out, "--workers", n], base / f"cache{n}")
        assert r.returncode == 0, r.stderr
        assert f"{N_RUNS} runs (0 resumed, {N_RUNS} run now on {n} worker(s)" in r.stdout, r.stdout
        outs[n] = out
    return sweep, outs, base


def test_two_workers_give_the_rows_of_one_bit_for_bit(sweeps):
    _, outs, _ = sweeps
    one, two = _table(outs[1]), _table(outs[2])
    assert len(one) == 2 * N_RUNS
    _same(one, two)
    # the CSV holds the same numbers (floats round-trip)
    csv = pd.read_csv(outs[2] / "results.csv")
    parquet = pd.read_parquet(outs[2] / "results.parquet")
    assert np.array_equal(csv["arap_energy"].to_numpy(float), parquet["arap_energy"].to_numpy(float),
                          equal_nan=True)


def test_rows_have_every_parameter_and_metric_column(sweeps):
    _, outs, _ = sweeps
    df = pd.read_parquet(outs[1] / "results.parquet")
    for c in ["run_key", "scene", "scene_file", "method", "label", "gamma", "kernel.type", "kernel.r",
              "kernel.penalty", "param.iterations", "tol", "frame", "t", "arap_energy", "arap_energy_rel",
              "handle_residual", "dist_arap", "iterations", "converged", "reason", "error", "seconds",
              "setup_seconds", "peak_rss_mb"]:
        assert c in df.columns, c
    ok = df[df["error"].isna()]
    assert ok["dist_arap"].notna().all() and (ok["peak_rss_mb"] > 0).all()
    assert (ok["seconds"] >= 0).all()
    arap = ok[ok["method"] == "arap"]
    assert len(arap) == 16 and np.isfinite(arap["dist_arap"]).all()
    last = arap[arap["frame"] == 1]  # (frame 0 is the rest pose: its energy stops decreasing at once)
    assert (last["iterations"] >= 300).all() and last["reason"].str.contains("requested 30").all()
    assert (df["scene"] == "knight").all() and sorted(df["t"].unique()) == [0.0, 1.0]
    assert sorted(p.name for p in (outs[1] / "plots").iterdir()) == ["gamma.png", "iterations.png", "kernel.r.png"]


def test_a_run_that_raises_is_a_row_with_its_error_and_the_others_complete(sweeps):
    _, outs, _ = sweeps
    df = pd.read_parquet(outs[1] / "results.parquet")
    bad = df[df["kernel.r"] == 100000]
    assert len(bad) == 2
    assert bad["error"].str.contains("r must be a whole number between 1 and n = 502").all()
    assert bad["arap_energy"].isna().all()
    assert df[df["kernel.r"] != 100000]["error"].isna().all()


def test_a_frame_that_raises_ends_its_run_only(monkeypatch):
    from arap_gle.methods import registry
    from arap_gle.study import sweep as sw

    scene = sw.prepare_scene("knight.toml", SCENES / "knight.toml", 3)
    real = registry.make_solver

    class Failing:
        def __init__(self, solver):
            self.solver, self.calls = solver, 0

        def solve(self, H, C, init=None):
            self.calls += 1
            if self.calls == 2:
                raise ArithmeticError("boom")
            return self.solver.solve(H, C, init)

    monkeypatch.setattr(registry, "make_solver", lambda mesh, p, roi=None: Failing(real(mesh, p, roi=roi)))
    got = sw.run_task(scene, {"name": "naive-laplacian"}, None)
    rows = got["rows"]
    assert [r["frame"] for r in rows] == [0, 1, 2]
    assert rows[0]["error"] is None and rows[0]["iterations"] == 1
    assert rows[1]["error"] == "frame 1: ArithmeticError: boom"
    assert rows[2]["error"].startswith("not run (no warm start)")
    assert got["U"] is None


#: ``python -c HOOKED what n ARGS...``: ``arap-gle sweep ARGS`` whose ``n``-th finished run
#: (counted by run_sweep's on_run hook, not by a clock) interrupts the sweep as a terminal's
#: Ctrl-C does (SIGINT to the whole process group: the client and its workers), or kills a
#: worker
HOOKED = """
import os, signal, sys
import psutil
import arap_gle.study.sweep_dask as sd
from arap_gle.cli import main

what, n = sys.argv[1], int(sys.argv[2])
original = sd.run_sweep

def hooked(*args, **kw):
    done = []

    def on_run(run, outcome):
        done.append(run.key)
        if len(done) != n:
            return
        if what == "interrupt":
            os.killpg(os.getpgrp(), signal.SIGINT)
        else:
            workers = [c for c in psutil.Process().children(recursive=True)
                       if any("spawn_main" in a for a in c.cmdline())]
            print(f"workers: {len(workers)}", file=sys.stderr, flush=True)
            workers[0].send_signal(signal.SIGKILL)

    return original(*args, on_run=on_run, **kw)

sd.run_sweep = hooked
sys.exit(main(["sweep", *sys.argv[3:]]))
"""


def _hooked(what, n, args, cache):
    """The sweep with the hook above, in its own session (its own process group)."""
    return subprocess.run([sys.executable, "-c", HOOKED, what, str(n), *map(str, args)], env=_env(cache),
                          capture_output=True, text=True, timeout=600, cwd=REPO, start_new_session=True)


def test_a_killed_worker_and_resume_give_the_uninterrupted_table(sweeps):
    sweep, outs, base = sweeps
    out = base / "killed"
    r = _hooked("kill", 2, [sweep, "--out", out, "--workers", 2], base / "cache-killed")
    assert "workers: 2" in r.stderr, r.stderr
    assert r.returncode == 0, r.stderr
    # Dask ran the killed worker's task again; --resume finds nothing left (or finishes it)
    r = _cli([sweep, "--out", out, "--workers", 1, "--resume"], base / "cache-killed")
    assert r.returncode == 0, r.stderr
    _same(_table(out), _table(outs[1]))


def test_an_interrupted_sweep_resumes_with_the_uninterrupted_table(sweeps):
    sweep, outs, base = sweeps
    out = base / "interrupted"
    r = _hooked("interrupt", 3, [sweep, "--out", out, "--workers", 2], base / "cache-int")
    assert r.returncode == 130, r.stderr
    # one line, with the resume hint; the workers (which ignore the terminal's SIGINT) say nothing
    assert r.stderr.strip().splitlines() == [
        f"arap-gle: interrupted: the finished runs are kept in {out}/runs; arap-gle sweep {sweep} "
        f"--out {out} --resume continues"], r.stderr
    done = len(list((out / "runs").glob("*.npz")))
    assert 3 <= done < N_RUNS
    assert not list((out / "runs").glob("*.tmp")), "a partial run file was left"
    r = _cli([sweep, "--out", out, "--workers", 2], base / "cache-int")
    assert r.returncode == 2 and "--resume" in r.stderr, r.stderr  # an earlier sweep: not silently redone
    r = _cli([sweep, "--out", out, "--workers", 2, "--resume"], base / "cache-int")
    assert r.returncode == 0, r.stderr
    assert f"({done} resumed, {N_RUNS - done} run now" in r.stdout, r.stdout
    _same(_table(out), _table(outs[1]))


def test_workers_0_is_refused_before_anything_is_created(sweeps, tmp_path):
    sweep, _, base = sweeps
    r = _cli([sweep, "--out", tmp_path / "new", "--workers", 0], base / "cache1")
    assert r.returncode == 2 and "--workers must be at least 1, got 0" in r.stderr, r.stderr
    assert not (tmp_path / "new").exists()


def test_a_scheduler_address_runs_the_same_sweep(sweeps, tmp_path):
    from distributed import Client, LocalCluster

    from arap_gle.study.sweep_dask import WORKER_ENV

    sweep, outs, base = sweeps
    with LocalCluster(n_workers=1, threads_per_worker=1, dashboard_address=":0", env=WORKER_ENV) as cluster:
        r = _cli([sweep, "--out", tmp_path / "o", "--scheduler", cluster.scheduler_address], base / "cache1")
        assert r.returncode == 0, r.stderr
        with Client(cluster) as c:  # the client closed; the cluster is still up
            assert sum(c.nthreads().values()) == 1
    _same(_table(tmp_path / "o"), _table(outs[1]))


def test_out_with_user_files_is_refused(sweeps, tmp_path):
    sweep, _, base = sweeps
    (tmp_path / "mine.txt").write_text("keep")
    r = _cli([sweep, "--out", tmp_path, "--workers", 1], base / "cache1")
    assert r.returncode == 2 and "did not write" in r.stderr and "mine.txt" in r.stderr
    assert (tmp_path / "mine.txt").read_text() == "keep"


def test_report_of_a_sweep_opens_with_every_image(sweeps, tmp_path):
    from report_browser import check_page

    _, outs, base = sweeps
    r = subprocess.run([sys.executable, "-m", "arap_gle", "report", "--sweep", str(outs[1]), "--out",
                        str(tmp_path / "rep")], env=_env(base / "cache1"), capture_output=True, text=True,
                       timeout=600, cwd=REPO)
    assert r.returncode == 0, r.stderr
    html = (tmp_path / "rep" / "index.html").read_text()
    assert "plots/kernel.r.png" in html and (tmp_path / "rep" / "results.csv").is_file()
    check_page(tmp_path / "rep")


# ------------------------------------------------------------------------------------------
# the sweep file
# ------------------------------------------------------------------------------------------
def _spec(tmp_path, text):
    p = tmp_path / "S.toml"
    p.write_text(text.replace("KNIGHT", os.path.relpath(SCENES / "knight.toml", tmp_path)))
    return p


@pytest.mark.parametrize("text, message", [
    ('scenes = ["KNIGHT"]\nframe = 2\n[[method]]\nname = "arap"\n',
     "unknown key 'frame' in the sweep file (did you mean 'frames'?)"),
    ('scenes = ["KNIGHT"]\n[[method]]\nname = "arap"\n[[method]]\nname = "arap-gle"\nkernel = { type = "spectral", r = [] }\n',
     "[[method]] #2: kernel.r: an empty list sweeps nothing"),
    ('scenes = ["KNIGHT"]\n[[method]]\nname = "arap-gel"\n',
     "[[method]] #1: name: unknown method 'arap-gel' (did you mean 'arap-gle'?)"),
    ('scenes = ["KNIGHT", "nowhere.toml"]\n[[method]]\nname = "arap"\n',
     "scenes[1]: no such scene file 'nowhere.toml'"),
    ('scenes = ["KNIGHT"]\n[[method]]\nname = "gle"\nkernel = { type = "wavelets", penalty = ["alpha", 4.0] }\n',
     "kernel.penalty: ['alpha', 4.0] is one penalty, not a sweep"),
    ('scenes = ["KNIGHT"]\nframes = { knigth = 2 }\n[[method]]\nname = "arap"\n',
     "frames: unknown scene 'knigth' (did you mean 'knight'?)"),
    ('scenes = ["KNIGHT"]\nframes = 0\n[[method]]\nname = "arap"\n', "frames: the frame count must be"),
    ('scenes = ["KNIGHT"]\n[[method]]\nname = "arap"\ntol = [1e-6, 1e-6]\n', "tol: the value 1e-06 is listed twice"),
    ('scenes = ["KNIGHT"]\n', "missing [[method]] tables"),
    ('scenes = ["KNIGHT"]\n[[method]]\nname = ["arap", "gle"]\n', "one [[method]] table per method"),
])
def test_sweep_file_errors_name_the_file_and_key(tmp_path, text, message):
    p = _spec(tmp_path, text)
    with pytest.raises(SceneError) as e:
        load_sweep(p)
    assert str(e.value).startswith(str(p)) and message in str(e.value), str(e.value)


def test_sweep_file_grid_and_warnings(tmp_path):
    p = _spec(tmp_path, 'scenes = ["KNIGHT"]\nframes = { knight = 3 }\n[[method]]\nname = "arap-gle"\n'
                        'step = ["correction", "subspace"]\ngamma = [0.0, 1e-4]\n'
                        'kernel = [{ type = "exact" }, { type = "spectral", r = [20, 100] }]\n'
                        '[[method]]\nname = "gle"\nkernel = { type = "wavelets", penalty = [["alpha", 4.0]] }\n')
    spec = load_sweep(p)
    assert list(spec.frames.values()) == [3]
    assert len(spec.grid()) == 2 * 2 * 3 + 1
    assert spec.swept == ["step", "gamma", "kernel.type", "kernel.r"]
    from arap_gle.methods.registry import METHODS
    if "step" not in METHODS["arap-gle"].keys:  # until the subspace step lands: failed runs, said up front
        assert len(spec.warnings) == 1 and "'step' is not a parameter of 'arap-gle'" in spec.warnings[0]
    assert spec.methods[1].params == [{"name": "gle", "kernel": {"type": "wavelets", "penalty": ["alpha", 4.0]}}]


# ------------------------------------------------------------------------------------------
# dependencies
# ------------------------------------------------------------------------------------------
SWEEP_MODULES = {"arap_gle/study/extras.py", "arap_gle/study/sweep.py", "arap_gle/study/sweep_dask.py",
                 "arap_gle/study/sweep_plots.py", "arap_gle/study/report.py", "arap_gle/bench/sweep.py"}


def test_only_the_sweep_modules_import_dask_pandas_pyarrow_and_lazily():
    bad = []
    for p in sorted((REPO / "arap_gle").rglob("*.py")):
        rel = p.relative_to(REPO).as_posix()
        tree = ast.parse(p.read_text())
        top_level = {id(n) for n in tree.body}
        for node in ast.walk(tree):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            for n in names:
                if n.split(".")[0] in ("dask", "distributed", "pandas", "pyarrow"):
                    if rel not in SWEEP_MODULES or id(node) in top_level:
                        bad.append(f"{rel}:{node.lineno} imports {n}")
    assert not bad, "\n".join(bad)
    code = ("import sys, arap_gle, arap_gle.cli, arap_gle.study.sweep, arap_gle.study.sweep_dask, "
            "arap_gle.study.report, arap_gle.study.sweep_spec\n"
            "print(sorted(m for m in ('dask', 'distributed', 'pandas', 'pyarrow') if m in sys.modules))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=300,
                       env=_env(REPO / ".cache-unused"))
    assert r.returncode == 0 and r.stdout.strip() == "[]", r.stdout + r.stderr


def test_missing_extra_is_one_clear_error(monkeypatch):
    from arap_gle.study.extras import need

    monkeypatch.setitem(sys.modules, "distributed", None)  # as if not installed: import fails
    with pytest.raises(RuntimeError, match=r'pip install -e "\.\[sweep\]"'):
        need("distributed")


@pytest.mark.parametrize("name", ["arap_gle.study.sweep_spec", "arap_gle.study.metrics", "arap_gle.outpaths",
                                  "arap_gle.study.extras", "arap_gle.study.report"])
def test_docstring_examples_of_the_sweep_and_report_modules(name):
    import doctest
    import importlib

    res = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert res.failed == 0 and res.attempted > 0
