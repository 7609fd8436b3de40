"""Shared test helpers: paths, a fake method for the runner tests, the CLI runner."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parent.parent
SCENES = REPO / "scenes"
SHARED_MESHES = REPO.parent / "shared" / "meshes"

sys.path.insert(0, str(Path(__file__).resolve().parent))  # tests/update_expected.py


class _FakeInfo:
    def __init__(self, keys, defaults):
        self.keys = set(keys)
        self.defaults = dict(defaults)


class _FakeResult:
    pass


class FakeSolver:
    """Puts the handles on their targets, moves nothing else; records every ``init``."""

    def __init__(self, mesh, params):
        self.mesh = mesh
        info = FAKE_METHODS[params["name"]]
        self.params = {**info.defaults, **params}
        self.inits = []
        FakeSolver.last = self

    def solve(self, handles, targets, init=None):
        self.inits.append(None if init is None else np.array(init, copy=True))
        U = np.array(self.mesh.V if init is None else init, dtype=float, copy=True)
        U[handles] = targets
        r = _FakeResult()
        r.U = U
        r.energies = [float(len(self.inits))]
        r.handle_residual = 0.0
        r.iterations = len(self.inits)
        r.converged = True
        r.reason = "fake"
        return r


FAKE_METHODS = {
    "fake": _FakeInfo({"gamma", "alpha"}, {"gamma": 0.0, "alpha": 1.0}),
    "fake-linear": _FakeInfo({"gamma"}, {"gamma": 0.0}),
}


@pytest.fixture
def fake_methods(monkeypatch):
    """Registers the methods "fake" (keys gamma, alpha) and "fake-linear" (gamma) next to
    the real ones; returns :class:`FakeSolver` (``FakeSolver.last.inits`` are the warm starts)."""
    from arap_gle.methods import registry as methods

    real = methods.make_solver
    for name, info in FAKE_METHODS.items():
        monkeypatch.setitem(methods.METHODS, name, info)

    def make_solver(mesh, params):
        if params.get("name") in FAKE_METHODS:
            return FakeSolver(mesh, params)
        return real(mesh, params)

    monkeypatch.setattr(methods, "make_solver", make_solver)
    return FakeSolver


def run_command(*args, cwd=None, timeout=300):
    """``python -m arap_gle ARGS`` (any command) in a subprocess."""
    cmd = [sys.executable, "-m", "arap_gle", *args]
    return subprocess.run(cmd, capture_output=True, text=True, cwd=cwd or REPO, timeout=timeout)


def run_cli(*args, cwd=None, timeout=300):
    """``python -m arap_gle run ARGS`` in a subprocess."""
    return run_command("run", *args, cwd=cwd, timeout=timeout)
