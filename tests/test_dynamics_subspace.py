"""ARAP dynamics with a GLE kernel (issue 24): the editor's subspace step carries the inertia
(β BᵀMB in its small system); with the full eigenbasis it is the exact time step."""
from __future__ import annotations

import numpy as np
import pytest

import arap_gle as ag
from arap_gle.mesh.planar import rectangle


@pytest.fixture(scope="module")
def bar():
    return ag.shapes.bar((4.0, 1.0, 1.0), (8, 2, 2))


def _held(mesh):
    return np.flatnonzero(mesh.V[:, 0] == mesh.V[:, 0].min())


@pytest.mark.parametrize("mass", ["voronoi", "barycentric"])
def test_full_eigenbasis_dynamics_is_the_exact_time_step_iterate_by_iterate(bar, mass):
    H = _held(bar)
    kw = dict(gravity=[0, 0, -9.8], stiffness=40.0, mass=mass)
    d1, d2 = ag.Dynamics(0.05, **kw), ag.Dynamics(0.05, **kw)
    exact = ag.Editor(bar, dynamics=d1, accelerate=None)
    K = ag.SpectralKernel(bar, bar.n, "gradient", progress=False)
    sub = ag.Editor(bar, K, step="subspace", dynamics=d2, accelerate=None)
    for t in range(4):
        C = bar.V[H] + [0, 0, 0.05 * t]
        a = exact.begin(H, C, iterations=6, tol=0)
        b = sub.begin(H, C, iterations=6, tol=0)
        for _ in range(6):
            a.step()
            b.step()
            assert np.abs(a.U - b.U).max() <= 1e-9 * bar.bbox_diagonal
        ra, rb = a.result(), b.result()
        assert np.allclose(ra.energies, rb.energies, rtol=1e-9, atol=1e-12)
    assert d1.steps == d2.steps == 4
    assert np.abs(d1.velocity - d2.velocity).max() <= 1e-7
    # one subspace step for the time steps at rest (t = 0), one for the moved ones
    assert sub.stats["handle_sets"] == 2


def test_truncated_subspace_dynamics_sags_monotone_with_handles_met(bar):
    H = _held(bar)
    d = ag.Dynamics(0.05, gravity=[0, 0, -9.8], stiffness=40.0)
    ed = ag.Editor(bar, ag.SpectralKernel(bar, 20, progress=False), dynamics=d)
    assert ed.step == "subspace"
    zmin = []
    for _ in range(3):
        res = ed.solve(H, bar.V[H], iterations=30, tol=0)
        e = np.array(res.energies)
        assert np.all(np.diff(e) <= 1e-11 * max(abs(e).max(), 1.0)), np.diff(e).max()
        assert np.abs(res.U[H] - bar.V[H]).max() <= 1e-10 * bar.bbox_diagonal
        zmin.append(res.U[:, 2].min())
    assert zmin[0] > zmin[1] > zmin[2] and d.steps == 3
    # close to the exact time steps (20 eigenfunctions + lifted + handle functions)
    d2 = ag.Dynamics(0.05, gravity=[0, 0, -9.8], stiffness=40.0)
    ex = ag.Editor(bar, dynamics=d2)
    for _ in range(3):
        ref = ex.solve(H, bar.V[H], iterations=30, tol=0)
    assert np.abs(res.U - ref.U).max() <= 0.05 * bar.bbox_diagonal


def test_planar_subspace_dynamics_is_the_exact_one_with_the_full_basis():
    plate = rectangle((2.0, 0.5), (12, 3))
    H = np.flatnonzero(plate.V[:, 0] < 1e-9)
    kw = dict(gravity=[0, -9.8], stiffness=20.0)
    d1, d2 = ag.Dynamics(0.05, **kw), ag.Dynamics(0.05, **kw)
    K = ag.SpectralKernel(plate, plate.n, progress=False)
    sub = ag.Editor(plate, K, step="subspace", dynamics=d2, accelerate=None)
    ex = ag.Editor(plate, dynamics=d1, accelerate=None)
    for _ in range(3):
        a = ex.solve(H, plate.V[H, :2], iterations=8, tol=0)
        b = sub.solve(H, plate.V[H, :2], iterations=8, tol=0)
        assert b.U.shape == (plate.n, 2)
        assert np.abs(a.U - b.U).max() <= 1e-9 * plate.bbox_diagonal
    assert not np.any(d2.U[:, 2])


def test_dynamics_errors_name_what_runs(bar):
    d = ag.Dynamics(0.05)
    with pytest.raises(ValueError, match="exact gradient kernel.*step='subspace'"):
        ag.Editor(bar, ag.SpectralKernel(bar, 20, progress=False), step="correction", dynamics=d)
    with pytest.raises(ValueError, match="gamma = 0"):
        ag.Editor(bar, ag.SpectralKernel(bar, 20, progress=False), gamma=0.1, dynamics=d)


def test_named_starts_of_a_subspace_time_step(bar):
    """``init="rest"`` is the current time's positions (as the exact step), and the steps
    continue from the dynamics' state."""
    H = _held(bar)
    K = ag.SpectralKernel(bar, 20, progress=False)
    kw = dict(gravity=[0, 0, -9.8], stiffness=40.0)
    d1, d2 = ag.Dynamics(0.05, **kw), ag.Dynamics(0.05, **kw)
    a, b = ag.Editor(bar, K, dynamics=d1), ag.Editor(bar, K, dynamics=d2, init="rest")
    for _ in range(2):
        ra = a.solve(H, bar.V[H], iterations=10, tol=0)
        rb = b.solve(H, bar.V[H], iterations=10, tol=0, init="rest")
        assert np.array_equal(ra.U, rb.U)


def test_a_subspace_time_step_enriches_its_span_as_static_runs_do():
    """``Editor(enrich=)`` reaches the dynamics path: a time step that stalls adds the
    full-space direction of its residual to the span (lower energy than without, monotone,
    handles met); with ``tol = 0`` (a fixed path) nothing is added, as in static runs."""
    bar = ag.shapes.bar((4.0, 1.0, 1.0), (16, 4, 4))
    x = bar.V[:, 0]
    H = np.flatnonzero((x <= x.min() + 0.5) | (x >= x.max() - 0.5))
    C = bar.V[H].copy()
    C[x[H] > 0, 2] += 0.3
    K = ag.SpectralKernel(bar, 20, progress=False)
    got = {}
    for enrich, tol in ((0, 1e-7), (5, 1e-7), (5, 0.0)):
        d = ag.Dynamics(0.05, gravity=[0, 0, -9.8], stiffness=40.0)
        ed = ag.Editor(bar, K, dynamics=d, enrich=enrich)
        res = ed.solve(H, C, iterations=60 if tol else 8, tol=tol)
        e = np.array(res.energies)
        assert np.all(np.diff(e) <= 1e-11 * abs(e).max())
        assert np.abs(res.U[H] - C).max() <= 1e-10 * bar.bbox_diagonal
        got[enrich, tol] = (e[-1], ed.set_handles(H, targets=C).rounds, res.U)
    assert got[0, 1e-7][1] == 0 and got[5, 1e-7][1] >= 1 and got[5, 0.0][1] == 0
    assert got[5, 1e-7][0] < got[0, 1e-7][0] * (1 - 1e-4)
    ref = ag.Editor(bar, K, dynamics=ag.Dynamics(0.05, gravity=[0, 0, -9.8], stiffness=40.0),
                    enrich=0).solve(H, C, iterations=8, tol=0.0)
    assert np.array_equal(ref.U, got[5, 0.0][2])
