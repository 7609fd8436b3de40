"""Many hard handles with an exact kernel: the ``gle`` method solves the Dirichlet problem
GLE is (NOTES.md §2: gradient editing, naive Laplacian editing), the handles eliminated,
instead of the dense ``K[H, H]`` system (l solves, O(l³)); the results are the GLE route's."""
import numpy as np
import pytest

import arap_gle as ag
import arap_gle.methods.linear as linear
from arap_gle.methods.registry import make_solver
from arap_gle.mesh.roi import ROI


def _edit(m):
    z = m.V[:, 2]
    H = np.flatnonzero(np.abs(z) > 0.6)
    C = m.V[H].copy()
    up = z[H] > 0
    C[up] = C[up] @ ag.scene.rotation_matrix([1, 0, 0], 40).T + [0.1, 0, 0]
    return H, C


@pytest.mark.parametrize("penalty, on_roi, eliminated", [
    ("gradient", False, True), ("gradient", True, True), ("bilaplacian", False, True),
    ("bilaplacian_mesh", True, True),
    # an ROI's "bilaplacian" kernel is K₁ M K₁, not the mesh's bi-Laplacian energy: GLE
    ("bilaplacian", True, False)])
def test_the_eliminated_gle_edit_is_the_gle_one(penalty, on_roi, eliminated, monkeypatch):
    m = ag.shapes.icosphere(3)
    H, C = _edit(m)
    roi = ROI(m, np.flatnonzero(m.V[:, 0] > -0.95)) if on_roi else None
    params = {"name": "gle", "kernel": {"type": "exact", "penalty": penalty}}
    monkeypatch.setattr(linear, "ELIMINATION_HANDLES", 10 ** 9)
    ref = make_solver(m, params, roi=roi).solve(H, C)
    monkeypatch.setattr(linear, "ELIMINATION_HANDLES", 0)
    calls = []
    real = linear._solve
    monkeypatch.setattr(linear, "_solve", lambda *a: calls.append(a[1]) or real(*a))
    got = make_solver(m, params, roi=roi).solve(H, C)
    assert bool(calls) == eliminated
    assert np.abs(got.U - ref.U).max() <= 1e-12 * m.bbox_diagonal
    assert got.stop == ref.stop == "direct" and got.handle_residual <= 1e-12 * m.bbox_diagonal
    if roi is not None:
        assert np.array_equal(got.U[roi.fixed], m.V[roi.fixed])


def test_a_component_without_handles_stays_at_rest_both_ways(monkeypatch):
    a = ag.shapes.icosphere(2)
    V = np.vstack([a.V, a.V + [3.0, 0, 0]])
    m = ag.Mesh(V, np.vstack([a.F, a.F + a.n]))
    H, C = _edit(a)
    for thr in (10 ** 9, 0):
        monkeypatch.setattr(linear, "ELIMINATION_HANDLES", thr)
        res = make_solver(m, {"name": "gle", "kernel": {"type": "exact", "penalty": "gradient"}}).solve(H, C)
        assert np.array_equal(res.U[a.n:], m.V[a.n:])
        assert np.abs(res.U[H] - C).max() <= 1e-12


def test_the_default_count():
    assert linear.ELIMINATION_HANDLES == ag.Editor.elimination_handles
    assert linear.eliminates(1000) and not linear.eliminates(999)
