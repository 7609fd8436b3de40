"""The editor's subspace step on planar meshes (issue 24): the coordinate functions that vanish
on a plane (``φ·z``, skinning ``w·z``, the ``z`` of a region's ``[1, x, y, z]``) are left out and
an in-plane edit solves the x and y columns only."""
from __future__ import annotations

import numpy as np
import pytest

import arap_gle as ag
import meshdata
from meshdata import plate_bend as bend
from arap_gle.methods.subspace import plane_coordinates


@pytest.fixture(scope="module")
def plate():
    return meshdata.plate()


def test_planar_subspace_has_no_z_functions(plate):
    K = ag.SpectralKernel(plate, 20, progress=False)
    ed = ag.Editor(plate, K, step="subspace", lifted=10)
    assert plane_coordinates(plate.V) == 2 and ed.subspace.coords == 2
    # basis, φ·(x, y) and the constant: no column of φ·z
    assert sum(b.shape[1] for b in ed.subspace._blocks) == 20 + 2 * 10 + 1
    H, C = bend(plate)
    step = ed.set_handles(H)
    # the two end groups' skinning functions w·(x, y): two per group, not three
    assert step.subspace.k == 20 + 20 + 1 + H.size + 2 * 2


@pytest.mark.parametrize("r,region_size", [(20, None), (60, 4)])
def test_planar_subspace_stays_planar_meets_handles_and_is_monotone(plate, r, region_size):
    H, C = bend(plate)
    K = ag.SpectralKernel(plate, r, progress=False)
    res = ag.Editor(plate, K, step="subspace", region_size=region_size).solve(H, C, iterations=40, tol=0)
    assert res.U.shape == (plate.n, 2)
    assert np.abs(res.U[H] - C).max() <= 1e-10 * plate.bbox_diagonal
    e = np.array(res.energies)
    assert np.all(np.diff(e) <= 1e-11 * abs(e[0])), np.diff(e).max()
    # the n x 3 input with z = 0: z stays exactly 0
    flat = ag.Mesh(plate.V, plate.F)
    out = ag.Editor(flat, ag.SpectralKernel(flat, r, progress=False), step="subspace",
                    region_size=region_size).solve(H, np.c_[C, np.zeros(len(C))], iterations=10, tol=0)
    assert out.U.shape == (plate.n, 3) and not np.any(out.U[:, 2])
    assert np.abs(out.U[:, :2] - ag.Editor(plate, K, step="subspace", region_size=region_size)
                  .solve(H, C, iterations=10, tol=0).U).max() <= 1e-12 * plate.bbox_diagonal


@pytest.mark.parametrize("region_size", [None, 4])
def test_planar_full_eigenbasis_is_classic_2d_arap_iterate_by_iterate(plate, region_size):
    """With r = n the subspace is all of Rⁿ: the step is classic 2-D ARAP's (2 x 2 rotations),
    with and without the ends as regions (``[1, x, y]`` per region)."""
    H, C = bend(plate)
    K = ag.SpectralKernel(plate, plate.n, "gradient", progress=False)
    a = ag.Editor(plate, accelerate=None, fixed_groups="handles").begin(H, C, iterations=15, tol=0)
    b = ag.Editor(plate, K, step="subspace", accelerate=None, region_size=region_size).begin(
        H, C, iterations=15, tol=0)
    for _ in range(15):
        a.step()
        b.step()
        assert np.abs(a.U - b.U).max() <= 1e-10 * plate.bbox_diagonal
    assert np.allclose(a.result().energies, b.result().energies, rtol=1e-9, atol=1e-14)
    assert len(b.editor.global_step.regions) == (2 if region_size else 0)
    assert b.editor.global_step._plane is not None     # the x and y columns only


def test_out_of_plane_edit_of_a_flat_sheet_runs_in_3d(plate):
    """Targets off the plane: the 3-D step of the same (z-free) subspace; it lifts the sheet."""
    flat = ag.Mesh(plate.V, plate.F)
    H, C = bend(flat)
    C3 = np.c_[C, np.zeros(len(C))]
    C3[-9:, 2] = 0.5
    K = ag.SpectralKernel(flat, 40, progress=False)
    res = ag.Editor(flat, K, step="subspace").solve(H, C3, iterations=30, tol=0)
    assert np.abs(res.U[H] - C3).max() <= 1e-10 * flat.bbox_diagonal
    assert res.U[:, 2].max() > 0.4
    e = np.array(res.energies)
    assert np.all(np.diff(e) <= 1e-11 * abs(e[0]))
