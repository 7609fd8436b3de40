"""ARAP dynamics (issue 24 step 3): the implicit time step of libigl's ``with_dynamics``
ARAP, step by step, in 3-D and in the plane; with h = ∞ static ARAP."""
from __future__ import annotations

import math

import igl
import numpy as np
import pytest

import arap_gle as ag
from arap_gle.mesh.planar import rectangle


def _libigl_steps(V, F, H, bc_frames, h, ym, f_ext, iterations, dim):
    data = igl.ARAPData()
    data.energy = igl.ARAP_ENERGY_TYPE_SPOKES_AND_RIMS
    data.max_iter = iterations
    data.with_dynamics = True
    data.h, data.ym = h, ym
    igl.arap_precomputation(np.ascontiguousarray(V[:, :dim]), F.astype(np.int64), dim,
                            H.astype(np.int32), data)
    data.f_ext = np.ascontiguousarray(f_ext[:, :dim])
    U = np.ascontiguousarray(V[:, :dim]).copy()
    out = []
    for bc in bc_frames:
        U[H] = bc[:, :dim]  # the handles written in first (libigl's own first fit sees them)
        U = igl.arap_solve(np.ascontiguousarray(bc[:, :dim]), data, U.copy())
        out.append(np.array(U))
    return out


@pytest.fixture(scope="module")
def bar():
    return ag.shapes.bar((4.0, 1.0, 1.0), (16, 4, 4))


def test_dynamics_equals_libigl_with_dynamics_3d(bar):
    H = np.flatnonzero(bar.V[:, 0] == bar.V[:, 0].min())
    h, ym, g = 0.05, 1.0, np.array([0, 0, -9.8])
    M = igl.massmatrix(bar.V, bar.F, igl.MASSMATRIX_TYPE_VORONOI).diagonal()
    frames = [bar.V[H] + [0, 0.1 * t, 0] for t in range(6)]
    ref = _libigl_steps(bar.V, bar.F, H, frames, h, ym, M[:, None] * g, 10, 3)
    d = ag.Dynamics.from_libigl(h, ym, gravity=g)
    for t, C in enumerate(frames):
        ours = ag.arap(bar, H, C, "spokes_and_rims", iterations=10, tol=0, accelerate=None, dynamics=d)
        # libigl fits 3-D rotations in single precision: agreement near 1e-7 of the diagonal
        assert np.abs(ours.U - ref[t]).max() < 1e-5 * bar.bbox_diagonal, t
        # both steps minimise the same objective: it never increases
        assert np.max(np.diff(ours.energies)) <= 1e-9 * np.abs(ours.energies).max()
    assert d.steps == len(frames)
    assert ref[-1][:, 2].min() < bar.V[:, 2].min() - 0.5  # it did fall


def test_dynamics_equals_libigl_planar():
    mesh = rectangle((4.0, 1.0), (24, 6), jitter=0.2, seed=1)
    V = mesh.V
    H = np.flatnonzero(V[:, 0] < 1e-9)
    h, ym = 0.1, 2.0
    f = np.zeros((mesh.n, 2))
    f[V[:, 0] > 4 - 1e-9, 1] = -3.0  # a load on the free end
    frames = [np.c_[V[H, :2] + [0.05 * t, 0], np.zeros(H.size)] for t in range(5)]
    ref = _libigl_steps(V, mesh.F, H, frames, h, ym, f, 15, 2)
    d = ag.Dynamics.from_libigl(h, ym, f_ext=f)
    d_igl = ag.Dynamics.from_libigl(h, ym, f_ext=f)
    for t, C in enumerate(frames):
        ours = ag.arap(mesh, H, C[:, :2], "spokes_and_rims", iterations=15, tol=0, accelerate=None, dynamics=d)
        wrapped = ag.libigl_arap(mesh, H, C[:, :2], "spokes_and_rims", iterations=15, dynamics=d_igl)
        assert ours.U.shape == (mesh.n, 2)
        assert np.abs(ours.U - ref[t]).max() < 1e-9 * mesh.bbox_diagonal, t
        assert np.abs(wrapped.U - ref[t]).max() < 1e-12 * mesh.bbox_diagonal, t
    assert not np.any(d.U[:, 2])  # a planar simulation stays in the plane


def test_infinite_time_step_is_static_arap(bar):
    H = np.r_[np.flatnonzero(bar.V[:, 0] == bar.V[:, 0].min()), np.flatnonzero(bar.V[:, 0] == bar.V[:, 0].max())]
    C = bar.V[H] + np.where(bar.V[H, :1] > 0, [0, 0, 0.8], [0, 0, 0])
    d = ag.Dynamics(math.inf)
    for accelerate, kw in ((None, {"iterations": 20, "tol": 0}), ("anderson", {})):
        a = ag.arap(bar, H, C, accelerate=accelerate, dynamics=d, **kw)
        b = ag.arap(bar, H, C, accelerate=accelerate, **kw)
        assert np.array_equal(a.U, b.U) and a.energies == b.energies
        d.reset()
    # a long time step tends to it
    e = [np.abs(ag.arap(bar, H, C, iterations=50, tol=0, accelerate=None, dynamics=ag.Dynamics(h)).U
                - ag.arap(bar, H, C, iterations=50, tol=0, accelerate=None).U).max() for h in (1.0, 10.0, 100.0)]
    assert e[0] > e[1] > e[2] and e[2] < 1e-3 * bar.bbox_diagonal


def test_dynamics_state_and_errors(bar):
    H = np.flatnonzero(bar.V[:, 0] == bar.V[:, 0].min())
    d = ag.Dynamics(0.1, gravity=[0, 0, -9.8], stiffness=10.0)
    ag.arap(bar, H, bar.V[H], iterations=5, dynamics=d)
    assert d.steps == 1 and d.velocity[:, 2].min() < 0 and np.all(d.velocity[H] == 0)
    d.reset()
    assert d.U is None and d.steps == 0
    for bad in ({"h": 0}, {"h": -1}, {"h": 0.1, "stiffness": 0}, {"h": 0.1, "mass": "full"},
                {"h": float("nan")}, {"h": 0.1, "gravity": [1, 2, 3, 4]}):
        with pytest.raises(ValueError):
            ag.Dynamics(**bad)
    with pytest.raises(ValueError, match="roi"):
        ag.arap(bar, H, bar.V[H], dynamics=d, roi=ag.ROI.grow(bar, H, 2))
    with pytest.raises(ValueError, match="f_ext has shape"):
        ag.arap(bar, H, bar.V[H], dynamics=ag.Dynamics(0.1, f_ext=np.zeros((3, 3))))


def test_editor_dynamics_is_classic_arap_dynamics(bar):
    H = np.flatnonzero(bar.V[:, 0] == bar.V[:, 0].min())
    d1 = ag.Dynamics(0.05, gravity=[0, 0, -9.8], stiffness=100.0)
    d2 = ag.Dynamics(0.05, gravity=[0, 0, -9.8], stiffness=100.0)
    ed = ag.Editor(bar, dynamics=d1, accelerate=None)
    for t in range(3):
        C = bar.V[H] + [0, 0, 0.05 * t]
        a = ed.solve(H, C, iterations=8, tol=0)
        b = ag.arap(bar, H, C, iterations=8, tol=0, accelerate=None, dynamics=d2)
        assert np.array_equal(a.U, b.U) and a.energies == b.energies
    assert d1.steps == d2.steps == 3
    with pytest.raises(ValueError, match="exact gradient kernel"):
        ag.Editor(bar, gamma=0.1, dynamics=d1)


def test_out_of_plane_force_makes_a_3d_step():
    mesh = rectangle((2.0, 1.0), (8, 4))
    H = np.flatnonzero(mesh.V[:, 0] < 1e-9)
    d = ag.Dynamics(0.1, gravity=[0, 0, -9.8], stiffness=5.0)
    U = ag.arap(mesh.__class__(mesh.V, mesh.F), H, mesh.V[H], iterations=10, dynamics=d).U
    assert U.shape == (mesh.n, 3) and U[:, 2].min() < -0.01
