"""The benchmark harness (arap_gle/bench/harness.py) and the benchmarks that time through
it: medians, never best-of-N; the wavelet benchmark's operators are the library's. The
clock is scripted, so nothing here depends on the machine's speed."""
from __future__ import annotations

import numpy as np
import pytest

from arap_gle.bench import harness
from arap_gle.bench.harness import Stopwatch, median, median_time, timed


class ScriptedClock:
    """A clock whose every Stopwatch interval (start, lap) lasts the next of ``durations``."""

    def __init__(self, durations):
        self.durations = list(durations)
        self.now = 0.0
        self.calls = 0

    def __call__(self):
        self.calls += 1
        if self.calls % 2 == 0:  # a lap ends the interval the previous call started
            self.now += self.durations[(self.calls // 2 - 1) % len(self.durations)]
        return self.now


@pytest.fixture
def clock(monkeypatch):
    def make(durations):
        c = ScriptedClock(durations)
        monkeypatch.setattr(harness, "_clock", c)
        return c
    return make


def test_timed_is_the_median_of_the_runs_and_keeps_the_last_value(clock):
    clock([4.0, 1.0, 2.0])
    calls = []
    t = timed(lambda: calls.append(1) or len(calls), 3)
    assert t.times == [4.0, 1.0, 2.0]
    assert t.seconds == 2.0            # the median: not the best (1) nor the mean (7/3)
    assert t.runs == 3 and t.value == 3 and len(calls) == 3
    clock([4.0, 1.0, 2.0])
    assert median_time(lambda: None, 3) == 2.0
    assert timed(lambda: 7, 0).runs == 1  # at least one call


def test_timed_budget_stops_repeating(clock):
    clock([5.0, 1.0, 1.0, 1.0])
    t = timed(lambda: None, 4, budget=5.5)
    assert t.runs == 2 and t.times == [5.0, 1.0] and t.seconds == 3.0


def test_stopwatch_laps_and_block(clock):
    clock([2.0, 3.0])
    sw = Stopwatch()
    assert sw.lap() == 2.0
    clock([0.5])
    with Stopwatch() as sw:
        pass
    assert sw.seconds == 0.5
    assert median([3.0, 1.0, 2.0, 10.0]) == 2.5


def test_bench_eigen_reports_medians(clock):
    from arap_gle.bench.eigen import bench_eigen, eigen_rows

    clock([4.0, 1.0, 2.0])
    rows = eigen_rows(n_targets=(162,), r=10, repeats=3, peers=("eigsh",), verbose=False)
    assert [r["solver"] for r in rows] == ["ours", "eigsh"]
    assert rows[0]["seconds"] == 2.0 and rows[1]["seconds"] == 2.0 and rows[1]["ratio"] == 1.0
    assert rows[1]["max_rel_diff"] < 1e-8  # the same pairs as eigsh
    clock([1.0])
    assert "median of 1" in bench_eigen(sizes=[642], repeats=1).title


def test_bench_wavelets_times_the_library_operators():
    """The operators ``bench wavelets`` / ``wavelets-sparse`` time are the ones a
    ``WaveletKernel`` builds (kernels/diffusion.py), entry for entry."""
    from arap_gle.bench import wavelets as bw
    from arap_gle.kernels.diffusion import pointcloud_operator

    X = bw.sphere_points(300)
    assert np.allclose(np.linalg.norm(X, axis=1), 1.0)
    T = bw._operator(300, "knn")
    assert (T != pointcloud_operator(X, k=10)).nnz == 0
    # σ is the library's default: the median distance to the 10 nearest neighbours
    d = np.sort(np.linalg.norm(X[:, None] - X[None], axis=2), axis=1)[:, 1:11]
    assert (T != pointcloud_operator(X, k=10, sigma=float(np.median(d)))).nnz == 0
    M = bw._operator(300, "mesh")
    assert M.shape == (300, 300) and abs(M - M.T).max() < 1e-15
