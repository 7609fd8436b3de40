"""Where this session's features meet (found by review after the merges): fixed groups as the
boundary with smoothed rotations, the localised frame with a non-affine region, smoothed
energies, dynamics and writing on tet and planar meshes."""
from __future__ import annotations

import numpy as np
import pytest

import arap_gle as ag
from arap_gle.errors import MeshError
from arap_gle.mesh.planar import rectangle
from arap_gle.mesh.tetmesh import tet_grid


def _caps(m, frac=0.25):
    z = m.V[:, 2]
    lo, hi = np.quantile(z, [frac, 1 - frac])
    return np.flatnonzero(z <= lo), np.flatnonzero(z >= hi)


def test_smoothed_rotations_are_not_dropped_by_a_fixed_group_at_rest():
    m = ag.shapes.icosphere(3)
    bot, top = _caps(m)
    H = np.concatenate([bot, top[:1]])
    C = m.V[H].copy()
    C[-1] += [0.0, 0.0, 0.3]
    plain = ag.Editor(m).solve(H, C, iterations=30)
    smooth = ag.Editor(m, energy="smoothed", smooth_weight=5.0).solve(H, C, iterations=30)
    ref = ag.Editor(m, energy="smoothed", smooth_weight=5.0, fixed_groups="handles").solve(
        H, C, iterations=30)
    assert np.abs(smooth.U - plain.U).max() > 1e-4 * m.bbox_diagonal
    assert np.abs(smooth.U - ref.U).max() <= 1e-12 * m.bbox_diagonal


def test_local_frame_meets_a_non_affine_region_exactly():
    m = ag.shapes.icosphere(3)
    bot, top = _caps(m, 0.2)
    H = np.concatenate([bot, top])
    C = m.V[H].copy()
    k = bot.size
    C[k:, 2] += 0.1 + 0.02 * np.sin(7 * m.V[top, 0])  # each vertex its own offset
    res = ag.Editor(m, ag.LocalWaveletKernel(m)).solve(H, C, iterations=40)
    assert res.handle_residual <= 1e-10 * m.bbox_diagonal
    assert np.all(np.isfinite(res.U))


def test_smoothed_energies_on_tets_are_named_errors():
    t = tet_grid(3)
    H = np.flatnonzero(t.V[:, 2] <= t.V[:, 2].min() + 1e-12)
    top = int(np.argmax(t.V[:, 2]))
    H = np.append(H, top)
    C = t.V[H].copy()
    C[-1, 2] += 0.2
    for energy in ("smoothed", "kernel_smoothed"):
        with pytest.raises(MeshError, match="one per element"):
            ag.arap(t, H, C, energy=energy, smooth_weight=1.0, iterations=2)


def test_dynamics_masses_on_tets_are_libigls():
    import igl
    t = tet_grid(3)
    for mass, kind in (("voronoi", igl.MASSMATRIX_TYPE_VORONOI),
                       ("barycentric", igl.MASSMATRIX_TYPE_BARYCENTRIC)):
        d = ag.Dynamics(0.1, mass=mass)
        assert np.array_equal(d.masses(t), igl.massmatrix(t.V, t.T, kind).diagonal())


def test_editor_dynamics_validates_weights():
    m = ag.shapes.icosphere(2)
    H = np.array([0, 5])
    with pytest.raises(ValueError):
        ag.Editor(m, dynamics=ag.Dynamics(0.1)).solve(H, m.V[H], weights=[1.0, -3.0])


def test_write_mesh_takes_a_planar_meshs_own_result(tmp_path):
    m = rectangle(divisions=(8, 3))
    assert m.input_dim == 2
    H = np.array([0, m.n - 1])
    C = m.V[H][:, :2] + [[0.0, 0.0], [0.3, 0.1]]
    res = ag.arap(m, H, C, iterations=5)
    assert res.U.shape == (m.n, 2)
    for ext in ("obj", "off", "ply"):
        p = tmp_path / f"p.{ext}"
        ag.write_mesh(p, m, res.U)
        back = ag.load_mesh(p)
        assert np.allclose(back.V[:, :2], res.U) and not np.any(back.V[:, 2])
