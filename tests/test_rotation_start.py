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


def test_the_start_is_rotation_editing_and_its_rotations(twist):
    """``init="rotations"``: the start's positions are rotation editing's, and the first
    global step takes the propagated rotations ``R₀ exp(ω)`` (not the rotations refitted to
    the start), for classic ARAP and for the editor, on the whole mesh and on an ROI."""
    import scipy.sparse.linalg as spla
    from arap_gle.methods.rotation_editing import rotation_start_state
    m, Hr, Cr, roi = twist
    fixed = np.flatnonzero(m.V[:, 0] < m.V[:, 0].min() + 0.01)  # the whole mesh: both caps handles
    H, C = np.concatenate([fixed, Hr]), np.vstack([m.V[fixed], Cr])
    U0, st = rotation_start_state(m, H, C)
    res = ag.rotation_editing(m, H, C)
    assert np.array_equal(U0, res.U) and np.array_equal(U0, rotation_start(m, H, C))
    E = ag.arap_energy(m, "spokes_and_rims")
    R = st.for_energy(E)
    np.testing.assert_allclose(R, res.info["rotations"], atol=1e-14, rtol=0)
    # the global step with those rotations, literally: A_ff x_f = b(R)_f − A_fH C
    free = np.setdiff1d(np.arange(m.n), H)
    A = m.A.tocsc()
    want = np.empty_like(m.V)
    want[H] = C
    want[free] = spla.spsolve(A[free][:, free], E.rhs(R)[free] - A[free][:, H] @ C)
    diag = m.bbox_diagonal
    assert np.abs(want - U0).max() > 1e-6 * diag  # per-vertex rotations: not the Poisson step
    # ARAP starts from that step: one iteration from "rotations" is one iteration from it
    one = ag.arap(m, H, C, iterations=1, tol=0, accelerate=None, init="rotations")
    ref = ag.arap(m, H, C, iterations=1, tol=0, accelerate=None, init=want)
    assert np.abs(one.U - ref.U).max() < 1e-12 * diag
    for step in ("correction", "subspace"):
        ed = ag.Editor(m, accelerate=None, init="rotations", step=step)
        got = ed.solve(H, C, iterations=1, tol=0).U
        other = ag.Editor(m, accelerate=None, step=step)
        if step == "correction":  # the exact kernel's correction step is classic ARAP's
            assert np.abs(got - ref.U).max() < 1e-9 * diag
        assert np.abs(got - other.solve(H, C, iterations=1, tol=0, init=U0).U).max() > 1e-6 * diag
    # on the ROI: the energy's R ∪ B rotations, in its order
    from arap_gle.methods.roi_energy import roi_arap_energy
    U0r, st_roi = rotation_start_state(m, Hr, Cr, roi=roi)
    Er = roi_arap_energy(roi, "spokes_and_rims")
    res_roi = ag.rotation_editing(m, Hr, Cr, roi=roi)
    np.testing.assert_allclose(st_roi.for_energy(Er), res_roi.info["rotations"][Er.order[:Er.n_rot]],
                               atol=1e-14, rtol=0)
    one = ag.arap(m, Hr, Cr, iterations=1, tol=0, accelerate=None, init="rotations", roi=roi)
    ed = ag.Editor(m, accelerate=None, init="rotations", roi=roi).solve(Hr, Cr, iterations=1, tol=0)
    assert np.abs(one.U - ed.U).max() < 1e-9 * diag
    refit = ag.arap(m, Hr, Cr, iterations=1, tol=0, accelerate=None, init=U0r, roi=roi)
    assert np.abs(one.U - refit.U).max() > 1e-6 * diag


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
    # a named start replaces the warm start a frame loop passes
    got = s.solve(H, C, init=m.V + 1.0).U
    want = ag.Editor(m, accelerate=None).solve(H, C, iterations=1, tol=0, init="rotations").U
    assert np.array_equal(got, want)
    assert "init" not in make_solver(m, {"name": "arap"}).params  # optional: no default shown
    with pytest.raises(ValueError, match="init"):
        make_solver(m, {"name": "arap", "init": "rotation"})
    with pytest.raises(ValueError, match="init"):
        ag.Editor(m, init="twist")
    with pytest.raises(ValueError, match="init"):
        ag.arap(m, H, C, init="bogus")


@pytest.mark.parametrize("scene", ["knight", "bumpy", "bar_bend"])
def test_init_rotations_reaches_the_default_starts_converged_energy(scene):
    """``init="rotations"`` (propagated rotations in the first global step) ends at the
    default start's converged energy (1e-6 relative), classic ARAP and the editor."""
    from pathlib import Path
    sc = ag.load_scene(Path(__file__).resolve().parents[1] / "scenes" / f"{scene}.toml")
    H, C = sc.solver_handles(), sc.solver_targets(1.0)
    for run in (lambda init: ag.Editor(sc.mesh, roi=sc.roi).solve(H, C, iterations=3000, tol=1e-10, init=init),
                lambda init: ag.arap(sc.mesh, H, C, iterations=3000, tol=1e-10, init=init, roi=sc.roi)):
        a, b = run(None), run("rotations")
        assert a.converged and b.converged
        assert abs(a.energies[-1] - b.energies[-1]) <= 1e-6 * abs(a.energies[-1])


def test_rotation_start_study_rows_and_table():
    """The study's three starts on a small bar: every start counted against the lowest final
    energy (one of them reaches it by definition), the table names them."""
    from arap_gle.study.rotation_start import rotation_start_study, rotation_start_table
    rows = rotation_start_study(cases=(("twist", 90.0),), steps=("correction",), iterations=40,
                                divisions=(12, 3, 3))
    (r,) = rows
    assert r["case"] == "twist 90°" and r["step"] == "correction"
    finals = [r[k]["final"] for k in ("default", "positions", "rotations")]
    assert r["converged_energy"] <= min(finals) + 1e-15
    assert any(r[k]["iterations"] is not None for k in ("default", "positions", "rotations"))
    table = rotation_start_table(rows)
    assert 'init="rotations"' in table and "twist 90°" in table


def test_rotation_profile_against_converged_arap():
    """The study's diagnosis (``rotation_profile``): on a 90° twist the propagated rotations'
    angle about the bar's axis follows converged ARAP's along the bar (within 3° per bin,
    growing from the fixed end to the twisted one), and at rest (0°) both are the identity
    and the section keeps its shape."""
    from arap_gle.study.rotation_start import rotation_profile, rotation_profile_table
    p = rotation_profile("twist", 90.0, divisions=(16, 4, 4), bins=4, iterations=400)
    a = np.array([r["arap_deg"] for r in p["rows"]])
    q = np.array([r["propagated_deg"] for r in p["rows"]])
    assert len(p["rows"]) == 4 and np.all(np.diff(a) > 0) and np.all(np.diff(q) > 0)
    assert np.abs(a - q).max() < 3.0 and 0 < p["start_gap"] < 1
    assert all(r["error_max_deg"] >= r["error_mean_deg"] >= 0 for r in p["rows"])
    assert "| x |" in rotation_profile_table(p)
    z = rotation_profile("twist", 0.0, divisions=(16, 4, 4), bins=2, iterations=5)
    assert max(r["error_max_deg"] for r in z["rows"]) < 1e-5
    np.testing.assert_allclose(z["section"]["extents"], 1.0, atol=1e-9)
