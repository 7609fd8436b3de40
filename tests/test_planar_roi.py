"""ARAP on a region of interest of a planar mesh (issue 24): 2 x 2 rotations, as on the whole
mesh (:class:`~arap_gle.methods.roi_energy.PlanarRoiArapEnergy`)."""
from __future__ import annotations

import numpy as np
import pytest

import arap_gle as ag
import meshdata
from meshdata import plate_bend as bend
from arap_gle.mesh.planar import rectangle
from arap_gle.methods.arap_energy import arap_energy
from arap_gle.methods.roi_energy import PlanarRoiArapEnergy, roi_arap_energy


@pytest.fixture(scope="module")
def plate():
    return meshdata.plate()


@pytest.mark.parametrize("energy", ["spokes", "spokes_and_rims"])
def test_roi_of_everything_is_whole_mesh_2d_arap(plate, energy):
    H, C = bend(plate)
    roi = ag.ROI(plate, np.arange(plate.n))
    ref = ag.arap(plate, H, C, energy=energy, iterations=40, tol=0, accelerate=None)
    out = ag.arap(plate, H, C, energy=energy, iterations=40, tol=0, accelerate=None, roi=roi)
    assert out.U.shape == (plate.n, 2)
    assert np.abs(out.U - ref.U).max() <= 1e-10 * plate.bbox_diagonal
    assert np.allclose(out.energies, ref.energies, rtol=1e-10, atol=1e-13)
    E = roi_arap_energy(roi, energy, planar=True)
    assert isinstance(E, PlanarRoiArapEnergy) and E.dim == 2
    x = np.c_[out.U, np.zeros(plate.n)]
    assert E(x) == pytest.approx(arap_energy(plate, energy, planar=True)(x), rel=1e-12, abs=1e-14)


def test_roi_is_2d_arap_with_the_fixed_vertices_as_handles(plate):
    """An ROI of the right part: the rest are held; the same as 2-D ARAP holding them, and
    the ROI's energy the whole mesh's 2-D energy (with the rest energy of planar rotations)."""
    V = plate.V
    roi = ag.ROI(plate, np.flatnonzero(V[:, 0] > 1.5))
    right = np.flatnonzero(V[:, 0] > 4 - 1e-9)
    H, C = bend(plate, 0.6)
    H, C = H[-right.size:], C[-right.size:]
    out = ag.arap(plate, H, C, iterations=60, tol=0, accelerate=None, roi=roi)
    Hf = np.r_[H, roi.fixed]
    ref = ag.arap(plate, Hf, np.r_[C, V[roi.fixed, :2]], iterations=60, tol=0, accelerate=None)
    assert np.abs(out.U - ref.U).max() <= 1e-10 * plate.bbox_diagonal
    assert np.allclose(out.energies, ref.energies, rtol=1e-10, atol=1e-13)
    # the editor on the ROI (exact kernel): the same iterates
    ed = ag.Editor(plate, roi=roi, accelerate=None).solve(H, C, iterations=60, tol=0)
    assert ed.U.shape == (plate.n, 2)
    assert np.abs(ed.U - ref.U).max() <= 1e-10 * plate.bbox_diagonal


def test_planar_rotations_differ_from_3d_where_a_cell_would_reflect():
    """A strongly jittered plate has rotations whose rest covariance has a negative
    eigenvalue: a 3-D rotation (π about an in-plane axis) reflects them, a planar one may
    not, so the planar rest energies are the larger."""
    from arap_gle.methods.roi_energy import rest_rotation_energies
    m = rectangle((4.0, 1.0), (16, 4), jitter=0.45, seed=1)
    e3 = rest_rotation_energies(m, "spokes")
    e2 = rest_rotation_energies(m, "spokes", planar=True)
    # a 3-D rotation can do all a planar one can (and reflect): never more energy
    assert np.all(e2 >= e3 - 1e-12) and np.any(e2 > e3 + 1e-6)
    # whole-mesh 2-D energy at rest: that of the planar rest rotations
    assert arap_energy(m, "spokes", planar=True)(m.V) == pytest.approx(e2.sum(), abs=1e-12)
