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

    def make_solver(mesh, params, roi=None):
        if params.get("name") in FAKE_METHODS:
            return FakeSolver(mesh, params)  # ignores the ROI: puts the handles on their targets
        return real(mesh, params) if roi is None else real(mesh, params, roi=roi)

    monkeypatch.setattr(methods, "make_solver", make_solver)
    return FakeSolver


def diverge_solves(monkeypatch, which):
    """Every solver the registry builds from now on reports its solves numbered ``which``
    (1-based; a callable ``k -> bool``) as diverged (``stop = "diverging"``, reason "made to
    diverge by the test"): a failed time step or frame without a real divergence."""
    from arap_gle.methods import registry

    real = registry.make_solver

    class Diverging:
        def __init__(self, solver):
            self.solver, self.calls = solver, 0

        def solve(self, H, C, init=None):
            self.calls += 1
            res = self.solver.solve(H, C, init)
            if which(self.calls):
                res.stop, res.converged, res.reason = "diverging", False, "made to diverge by the test"
            return res

    monkeypatch.setattr(registry, "make_solver", lambda mesh, p, roi=None: Diverging(real(mesh, p, roi=roi)))


def run_command(*args, cwd=None, timeout=300):
    """``python -m arap_gle ARGS`` (any command) in a subprocess."""
    cmd = [sys.executable, "-m", "arap_gle", *args]
    return subprocess.run(cmd, capture_output=True, text=True, cwd=cwd or REPO, timeout=timeout)


def run_cli(*args, cwd=None, timeout=300):
    """``python -m arap_gle run ARGS`` in a subprocess."""
    return run_command("run", *args, cwd=cwd, timeout=timeout)
