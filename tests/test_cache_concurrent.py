"""The disk cache with concurrent writers (issue 14): two processes building the same
eigenbasis at once leave one valid entry, and both get the same arrays."""
from __future__ import annotations

import multiprocessing as mp
import os

import numpy as np


def _build(cache_dir, barrier, queue):
    os.environ["ARAP_GLE_CACHE"] = cache_dir
    import solvers.eigen

    from arap_gle import shapes
    from arap_gle.kernels.eigenbasis import eigenbasis

    real, calls = solvers.eigen.smallest_eigenpairs, []

    def counted(*a, **k):
        calls.append(1)
        return real(*a, **k)

    solvers.eigen.smallest_eigenpairs = counted
    mesh = shapes.icosphere(3)
    barrier.wait()
    lam, Phi = eigenbasis(mesh, 60, progress=False)
    queue.put((len(calls), lam, Phi))


def test_two_processes_building_one_basis_leave_one_valid_entry(tmp_path):
    ctx = mp.get_context("spawn")
    barrier, queue = ctx.Barrier(2), ctx.Queue()
    procs = [ctx.Process(target=_build, args=(str(tmp_path), barrier, queue)) for _ in range(2)]
    for p in procs:
        p.start()
    got = [queue.get(timeout=600) for _ in procs]
    for p in procs:
        p.join(timeout=60)
        assert p.exitcode == 0
    assert sorted(n for n, _, _ in got) == [0, 1], "the basis was built twice (or not at all)"
    assert np.array_equal(got[0][1], got[1][1]) and np.array_equal(got[0][2], got[1][2])
    entries = sorted(p.name for p in tmp_path.iterdir() if p.suffix == ".npz")
    assert len(entries) == 1 and entries[0].startswith("eigenbasis-")
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
    with np.load(tmp_path / entries[0]) as z:
        assert np.array_equal(z["Phi"], got[0][2])


def test_a_partial_cache_file_is_ignored_and_rebuilt(tmp_path, monkeypatch):
    from arap_gle import shapes
    from arap_gle.cache import disk_cached

    monkeypatch.setenv("ARAP_GLE_CACHE", str(tmp_path))
    key = {"test": "partial"}
    disk_cached("t", key, lambda: {"x": np.arange(5.0)})
    (entry,) = tmp_path.glob("t-*.npz")
    entry.write_bytes(entry.read_bytes()[:20])  # a torn file (e.g. copied while written)
    got = disk_cached("t", key, lambda: {"x": np.arange(3.0)})
    assert got["x"].tolist() == [0.0, 1.0, 2.0]
    assert shapes  # the package imports
