"""Planar (2-D) meshes (issue 24 step 2): n x 2 meshes and n x 3 meshes with z = 0 edited in
the plane with 2 x 2 rotations, against libigl's ``dim = 2`` ARAP."""
from __future__ import annotations

import numpy as np
import pytest

import arap_gle as ag
import meshdata
from meshdata import plate_bend as bend
from arap_gle.errors import HandleError, MeshError
from arap_gle.methods.arap_energy import PlanarArapEnergy, arap_energy
from solvers.rotations import closest_rotations_2d, closest_rotations_svd


@pytest.fixture(scope="module")
def plate():
    return meshdata.plate()


def test_planar_mesh_kept_as_n_by_3_with_zero_z(plate):
    assert plate.input_dim == 2 and plate.dim == 2 and plate.V.shape == (plate.n, 3)
    assert not np.any(plate.V[:, 2])
    flat = ag.Mesh(plate.V, plate.F)
    assert flat.input_dim == 3 and flat.dim == 2
    assert ag.shapes.icosphere(1).dim == 3
    with pytest.raises(MeshError, match="n x 3 \\(or n x 2"):
        ag.Mesh(np.zeros((4, 4)), plate.F[:1])


def test_rotations_2d_are_the_nearest_rotations():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(500, 2, 2))
    R = closest_rotations_2d(X)
    assert np.allclose(np.einsum("rab,rac->rbc", R, R), np.eye(2), atol=1e-14)
    assert np.allclose(np.linalg.det(R), 1.0)
    # reference: SVD with the last singular vector flipped for a reflection (libigl's planar fit)
    U, _, Vt = np.linalg.svd(X)
    d = np.sign(np.linalg.det(U @ Vt))
    U[:, :, 1] *= d[:, None]
    assert np.abs(R - U @ Vt).max() < 1e-12
    # a 3 x 3 fit of the block diagonal [[X, 0], [0, 1]] agrees where det X > 0
    pos = np.linalg.det(X) > 0
    Y = np.zeros((500, 3, 3))
    Y[:, :2, :2], Y[:, 2, 2] = X, 1e-3
    assert np.abs(closest_rotations_svd(Y)[pos][:, :2, :2] - R[pos]).max() < 1e-12


@pytest.mark.parametrize("energy", ["spokes", "spokes_and_rims"])
def test_arap_2d_equals_libigl_dim_2(plate, energy):
    H, C = bend(plate)
    N = 60
    ours = ag.arap(plate, H, C, energy=energy, iterations=N, tol=0, accelerate=None)
    ref = ag.libigl_arap(plate, H, C, energy=energy, iterations=N)
    assert ours.U.shape == ref.U.shape == (plate.n, 2)
    assert np.abs(ours.U - ref.U).max() < 1e-5 * plate.bbox_diagonal
    assert ours.handle_residual < 1e-12
    assert np.max(np.diff(ours.energies)) <= 1e-9 * abs(ours.energies[0])


def test_planar_n_by_3_input_stays_planar(plate):
    flat = ag.Mesh(plate.V, plate.F)
    H, C = bend(plate)
    C3 = np.c_[C, np.zeros(len(C))]
    res = ag.arap(flat, H, C3)
    assert res.U.shape == (flat.n, 3) and res.converged
    assert np.abs(res.U[:, 2]).max() <= 1e-14 * flat.bbox_diagonal
    two = ag.arap(plate, H, C)
    assert np.abs(res.U[:, :2] - two.U).max() < 1e-12
    # the rotations are 2 x 2 (an in-plane edit), the energy the planar one
    E = arap_energy(flat, "spokes_and_rims", planar=True)
    assert isinstance(E, PlanarArapEnergy) and E.local(res.U)[0].shape == (flat.n, 2, 2)
    # an out-of-plane edit of the flat sheet is a 3-D edit, as before
    up = C3.copy()
    up[len(C) // 2:, 2] = 0.5
    out = ag.arap(flat, H, up, iterations=30)
    assert np.abs(out.U[:, 2]).max() > 0.1


def test_linear_baselines_2d(plate):
    H, C = bend(plate)
    for fn in (ag.naive_laplacian, ag.gradient_editing):
        U = fn(plate, H, C)
        U3 = fn(ag.Mesh(plate.V, plate.F), H, np.c_[C, np.zeros(len(C))])
        assert U.shape == (plate.n, 2) and not np.any(U3[:, 2])
        assert np.array_equal(U, U3[:, :2])
    K = ag.ExactKernel(plate, "bilaplacian")
    f = ag.gle_solve(K, H, C - plate.V[H, :2])
    assert f.shape == (plate.n, 2)
    assert np.abs(plate.V[:, :2] + f - ag.naive_laplacian(plate, H, C)).max() < 1e-9


def test_editor_exact_kernel_is_classic_arap_2d(plate):
    H, C = bend(plate)
    N = 25
    ref = ag.arap(plate, H, C, iterations=N, tol=0, accelerate=None)
    out = ag.Editor(plate, accelerate=None).solve(H, C, iterations=N, tol=0)
    assert out.U.shape == (plate.n, 2) and out.iterations == N
    assert np.abs(np.array(out.energies) - ref.energies).max() <= 1e-10 * abs(ref.energies[0])
    assert np.abs(out.U - ref.U).max() < 1e-10 * plate.bbox_diagonal
    # iterate by iterate
    run = ag.Editor(plate, accelerate=None).begin(H, C, iterations=N, tol=0)
    for k in (1, 5, 12):
        run.step(k - run.iterations)
        r = ag.arap(plate, H, C, iterations=k, tol=0, accelerate=None)
        assert np.abs(run.U - r.U).max() < 1e-10 * plate.bbox_diagonal


def test_planar_targets_validated(plate):
    H, C = bend(plate)
    C3 = np.c_[C, np.zeros(len(C))]
    C3[0, 2] = 0.1
    with pytest.raises(HandleError, match="planar mesh.*handle #0.*z = 0.1"):
        ag.arap(plate, H, C3)


def test_viewer_top_down_camera(plate):
    from arap_gle.viewer.app import top_down_camera
    cam = top_down_camera(plate.V)
    c = 0.5 * (plate.V.min(0) + plate.V.max(0))
    assert np.allclose(cam["target"], c) and np.allclose(cam["eye"][:2], c[:2])
    assert cam["eye"][2] == pytest.approx(1.6 * plate.bbox_diagonal) and cam["up"] == "y"
