"""``init = "rotations"`` (issue 22, step 3): classic ARAP and the editor start from
rotation-aware linear editing, in Python (``arap(init=)``, ``Editor(init=)``,
``Editor.solve(init=)``) and in scenes (``[method] init``)."""
import numpy as np
import pytest

import arap_gle as ag
from arap_gle.methods.registry import make_solver
from arap_gle.methods.rotation_editing import rotation_start
from arap_gle.study.rotation_start import bar_case


@pytest.fixture(scope="module")
def twist():
    """(mesh, H, C, roi): the bar's far cap twisted by 90°, the near cap the ROI's boundary."""
    m, roi, H, C = bar_case("twist", 90.0, divisions=(24, 6, 6))
    return m, H, C, roi


def test_the_start_is_rotation_editing(twist):
    m, H, C, roi = twist
    U0 = rotation_start(m, H, C)
    one = ag.arap(m, H, C, iterations=1, tol=0, accelerate=None, init="rotations", roi=roi)
    ref = ag.arap(m, H, C, iterations=1, tol=0, accelerate=None, init=rotation_start(m, H, C, roi=roi),
                  roi=roi)
    assert np.array_equal(one.U, ref.U)
    ed = ag.Editor(m, accelerate=None, init="rotations")
    assert np.array_equal(ed.solve(H, C, iterations=1, tol=0).U,
                          ag.Editor(m, accelerate=None).solve(H, C, iterations=1, tol=0, init=U0).U)


def test_rotations_reach_the_same_energy_in_fewer_iterations(twist):
    """On the 90° bar twist the start saves iterations and ends at the same converged
    energy (1e-6 relative) as the rest start, both with the default Anderson acceleration
    (measured on this 24 × 6 × 6 bar: 30 iterations from rest, 14 from the rotations)."""
    m, H, C, roi = twist
    rest = ag.arap(m, H, C, iterations=2000, roi=roi)
    rot = ag.arap(m, H, C, iterations=2000, init="rotations", roi=roi)
    assert rest.converged and rot.converged
    assert abs(rot.energy - rest.energy) <= 1e-6 * rest.energy
    assert rot.iterations < rest.iterations


def test_scene_parameter_and_errors(twist):
    m, H, C, roi = twist
    s = make_solver(m, {"name": "arap-gle", "init": "rotations", "iterations": 1, "tol": 0.0,
                        "accelerate": "none"})
    assert s.params["init"] == "rotations"
    U0 = rotation_start(m, H, C)
    # a named start replaces the warm start a frame loop passes
    got = s.solve(H, C, init=m.V + 1.0).U
    want = ag.Editor(m, accelerate=None).solve(H, C, iterations=1, tol=0, init=U0).U
    assert np.array_equal(got, want)
    assert "init" not in make_solver(m, {"name": "arap"}).params  # optional: no default shown
    with pytest.raises(ValueError, match="init"):
        make_solver(m, {"name": "arap", "init": "rotation"})
    with pytest.raises(ValueError, match="init"):
        ag.Editor(m, init="twist")
    with pytest.raises(ValueError, match="init"):
        ag.arap(m, H, C, init="bogus")
