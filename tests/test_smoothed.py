"""Smoothed rotations (issue 24 step 4): SR-ARAP (Levi & Gotsman 2015) and the kernel-smoothed
local step."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

import arap_gle as ag
from arap_gle.mesh.planar import rectangle
from arap_gle.methods.arap_energy import arap_energy
from arap_gle.methods.smoothed_energy import SmoothedEnergy, greedy_colouring, rotation_jump


@pytest.fixture(scope="module")
def sphere():
    return ag.shapes.icosphere(3)


def pull(mesh):
    """A point handle at the north pole pulled up, the southern cap held."""
    top = int(mesh.V[:, 2].argmax())
    H = np.r_[top, np.flatnonzero(mesh.V[:, 2] < -0.7)]
    C = mesh.V[H].copy()
    C[0, 2] += 0.6
    return top, H, C


def handle_jump(mesh, U, v):
    """Mean ‖R_i − R_j‖ over the edges at vertex ``v`` of the rotations fitted to ``U``."""
    R, _ = arap_energy(mesh, "spokes_and_rims").local(U)
    E = sp.triu(sp.coo_matrix(mesh.L), k=1)
    at = (E.row == v) | (E.col == v)
    return float(rotation_jump(mesh, R)[at].mean())


@pytest.mark.parametrize("energy", ["smoothed", "kernel_smoothed"])
def test_weight_zero_is_the_plain_energy_exactly(sphere, energy):
    _, H, C = pull(sphere)
    for kw in ({"iterations": 15, "tol": 0, "accelerate": None}, {}):
        a = ag.arap(sphere, H, C, energy=energy, smooth_weight=0.0, **kw)
        b = ag.arap(sphere, H, C, **kw)
        assert np.array_equal(a.U, b.U) and a.energies == b.energies


def test_smoothed_energy_never_increases(sphere):
    _, H, C = pull(sphere)
    for w in (0.01, 0.1):
        r = ag.arap(sphere, H, C, energy="smoothed", smooth_weight=w, iterations=80, tol=0, accelerate=None)
        assert np.max(np.diff(r.energies)) <= 1e-10 * abs(r.energies[0])
        # the total is the plain energy plus a positive smoothness: above plain ARAP's minimum
        plain = ag.arap(sphere, H, C)
        assert r.energies[-1] > plain.energies[-1]
    # Anderson-accelerated runs converge to the same total
    acc = ag.arap(sphere, H, C, energy="smoothed", smooth_weight=0.01, iterations=400)
    assert acc.energies[-1] <= ag.arap(sphere, H, C, energy="smoothed", smooth_weight=0.01,
                                       iterations=80, tol=0, accelerate=None).energies[-1] * (1 + 1e-6)


def test_smoothness_term_is_what_the_docstring_says(sphere):
    base = arap_energy(sphere, "spokes_and_rims")
    E = SmoothedEnergy(base, 0.2)
    rng = np.random.default_rng(0)
    R = ag.scene.rotation_matrix([0, 0, 1], 1.0)[None].repeat(sphere.n, 0)
    assert abs(E.smoothness(R)) < 1e-9  # a constant field is smooth
    R2 = R.copy()
    R2[5] = ag.scene.rotation_matrix(rng.normal(size=3), 30)
    W = sp.coo_matrix(sphere.L)
    off = W.row != W.col
    direct = sum(w * np.sum((R2[i] - R2[j]) ** 2) for i, j, w in zip(W.row[off], W.col[off], W.data[off]))
    assert np.isclose(E.smoothness(R2), 0.2 * sphere.mass.sum() * direct, rtol=1e-12)
    colours = greedy_colouring(E.W)
    assert np.all(colours[W.row[off]] != colours[W.col[off]])


def test_kink_at_a_point_handle_reduced(sphere):
    top, H, C = pull(sphere)
    plain = ag.arap(sphere, H, C, iterations=300, tol=0, accelerate=None)
    base = handle_jump(sphere, plain.U, top)
    for energy in ("smoothed", "kernel_smoothed"):
        r = ag.arap(sphere, H, C, energy=energy, smooth_weight=0.01, iterations=300, tol=0, accelerate=None)
        # measured: 0.046 plain, 0.033 smoothed, 0.034 kernel-smoothed
        assert handle_jump(sphere, r.U, top) < 0.8 * base, energy


def test_smoothed_planar_and_editor():
    mesh = rectangle((4.0, 1.0), (24, 6), jitter=0.2)
    V = mesh.V[:, :2]
    H = np.r_[np.flatnonzero(V[:, 0] < 1e-9), np.flatnonzero(V[:, 0] > 4 - 1e-9)]
    C = V[H] + np.where(V[H, :1] > 2, [0.0, 1.0], [0.0, 0.0])
    r = ag.arap(mesh, H, C, energy="smoothed", smooth_weight=0.05, iterations=40, tol=0, accelerate=None)
    assert r.U.shape == (mesh.n, 2) and np.max(np.diff(r.energies)) <= 1e-10 * abs(r.energies[0])
    ed = ag.Editor(mesh, energy="smoothed", smooth_weight=0.05, accelerate=None)
    out = ed.solve(H, C, iterations=40, tol=0)
    assert np.abs(out.U - r.U).max() < 1e-10 * mesh.bbox_diagonal


def test_smoothed_errors(sphere):
    _, H, C = pull(sphere)
    with pytest.raises(ValueError, match="smooth_weight"):
        ag.arap(sphere, H, C, energy="smoothed", smooth_weight=-1)
    with pytest.raises(ValueError, match="roi"):
        ag.arap(sphere, H, C, energy="smoothed", smooth_weight=0.1, roi=ag.ROI.grow(sphere, H, 3))
    for call in (lambda: ag.arap(sphere, H, C, smooth_weight=0.1), lambda: ag.Editor(sphere, smooth_weight=0.1)):
        with pytest.raises(ValueError, match="weight of energy='smoothed'"):
            call()
