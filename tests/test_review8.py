"""Review of the session's features where they meet (helper review8): bugs reproduced and fixed."""
import numpy as np
import pytest

import arap_gle as ag
from arap_gle import Dynamics, Editor


def _bar():
    m = ag.shapes.bar((4.0, 1.0, 1.0), (8, 2, 2))
    H = np.flatnonzero(m.V[:, 0] == m.V[:, 0].min())
    return m, H, m.V[H] + [0.0, 0.1, 0.0]


@pytest.mark.parametrize("how", ["arap", "editor-subspace"])
def test_a_time_step_that_misses_its_hard_handles_fails(how):
    """ARAP dynamics holds its handles hard, as static ARAP does: a time step whose global
    step leaves them 1e-4 of the diagonal off (as tests/test_stops.py makes static runs miss)
    is 'handles-missed', not converged (it was 'energy', converged)."""
    from arap_gle.kernels.spectral import SpectralKernel
    from arap_gle.methods.arap import arap_run

    m, H, C = _bar()
    d = Dynamics(0.1, gravity=[0, 0, -9.8], stiffness=50.0)
    if how == "arap":
        run = arap_run(m, H, C, iterations=20, dynamics=d)
    else:
        ed = Editor(m, SpectralKernel(m, 30, "gradient", progress=False), step="subspace", dynamics=d)
        run = ed.begin(H, C, iterations=20)
    g = run.loop.global_

    def missing(aux):
        x = g(aux).copy()
        x[run.H] += 1e-4 * m.bbox_diagonal
        return x

    run.loop.global_ = missing
    res = run.run()
    assert res.stop == "handles-missed" and res.failed and not res.converged


def test_a_time_step_that_meets_its_handles_is_not_judged_failed():
    m, H, C = _bar()
    d = Dynamics(0.1, gravity=[0, 0, -9.8], stiffness=50.0)
    for _ in range(2):
        res = ag.arap(m, H, C, dynamics=d)
        assert not res.failed and res.handle_residual <= 1e-10 * m.bbox_diagonal


def test_boundary_run_weights_of_the_wrong_shape_are_not_a_traceback():
    """BoundaryRun.same_handles / retarget with weights not one per handle: False and a
    HandleError, as EditRun's (they were an IndexError from the boolean mask)."""
    from arap_gle.methods.boundary_run import BoundaryRun
    from meshdata import mesh
    from test_subspace_regions import region_edit

    m = mesh("bumpy.off")
    H, C = region_edit(m, "bend")
    run = Editor(m, accelerate=None).begin(H, C, iterations=20, tol=1e-9)
    assert isinstance(run, BoundaryRun)
    run.step(2)
    for w in (np.ones(H.size - 1), 1.0):
        assert not run.same_handles(H, weights=w)
        with pytest.raises(ag.HandleError, match="weights"):
            run.retarget(C, handles=H, weights=w)
    assert run.retargets == 0
    assert run.same_handles(H, weights=np.ones(H.size))
    run.retarget(C, handles=H, weights=np.ones(H.size))
    assert run.retargets == 1


@pytest.mark.parametrize("fixed_groups", ["handles", "boundary"])
def test_a_retargeted_run_in_progress_is_not_a_failed_solve(fixed_groups):
    """Just after retarget (no step yet) the iterate's handles are at the old targets: the
    result so far is a run in progress (stop ""), not 'handles-missed' (it was reported failed,
    "the iteration had stopped: stopped after 0 iterations (not finished)"); the finished run
    meets the new targets."""
    from arap_gle.mesh.planar import rectangle

    m = rectangle((4.0, 1.0), (24, 6))
    x = m.V[:, 0]
    H = np.flatnonzero((x < 0.7) | (x > 3.9))

    def targets(dy):
        C = m.V[H].copy()
        C[m.V[H, 0] > 2] += [0.0, dy, 0.0]
        return C

    run = Editor(m, accelerate=None, fixed_groups=fixed_groups).begin(H, targets(0.5), iterations=300,
                                                                      tol=1e-10)
    run.step(3)
    run.retarget(targets(0.6), handles=H)
    now = run.result()
    assert now.stop == "" and not now.failed and not now.converged
    res = run.run()
    assert res.converged and res.handle_residual <= 1e-10 * m.bbox_diagonal


def test_a_libigl_dynamics_step_that_misses_its_handles_fails(monkeypatch):
    """libigl's dynamics step (hard handles, libigl's bc) judged like libigl's static ARAP: a
    step whose solve leaves the handles 1e-4 of the diagonal off is 'handles-missed' (it was
    'no-tolerance', converged)."""
    import igl

    from arap_gle.methods.libigl_arap import libigl_arap

    m, H, C = _bar()
    ok = libigl_arap(m, H, C, iterations=5, dynamics=Dynamics(0.1, gravity=[0, 0, -9.8]))
    assert not ok.failed and ok.stop == "no-tolerance"
    real = igl.arap_solve
    off = 1e-4 * m.bbox_diagonal
    monkeypatch.setattr(igl, "arap_solve", lambda bc, data, U: np.asarray(real(bc, data, U)) + off)
    res = libigl_arap(m, H, C, iterations=5, dynamics=Dynamics(0.1, gravity=[0, 0, -9.8]))
    assert res.stop == "handles-missed" and res.failed and not res.converged


def test_the_viewer_drags_a_planar_edit_out_of_the_plane():
    """A session on a planar mesh (letter_l_bend) with the editor: a drag that gives a group
    z != 0 begins a 3-D run (as classic ARAP's session does) instead of failing with the
    planar run's retarget HandleError (same_handles said yes to targets retarget refuses)."""
    from pathlib import Path

    from arap_gle.scene.loader import load_scene
    from arap_gle.viewer import Session

    sc = load_scene(Path(__file__).resolve().parents[1] / "scenes" / "letter_l_bend.toml")
    s = Session(sc, method={"name": "arap-gle", "iterations": 50})
    s.step(iterations=3)
    assert s._run.planar
    g = [g.name for g in s.groups if g.moving][0]
    M = s.group_transform(g).copy()
    M[2, 3] += 0.2
    s.set_group_transform(g, M)
    res = s.step()
    assert not s.stats["retargeted"] and not s._run.planar
    assert np.abs(res.U[:, 2]).max() > 0.1 and not res.failed


def test_a_planar_boundary_run_does_not_take_out_of_plane_targets():
    from arap_gle.mesh.planar import rectangle
    from arap_gle.methods.boundary_run import BoundaryRun

    m = rectangle((4.0, 1.0), (24, 6))
    x = m.V[:, 0]
    H = np.flatnonzero((x < 0.7) | (x > 3.9))
    C = m.V[H].copy()
    C[m.V[H, 0] > 2] += [0.0, 0.5, 0.0]
    run = Editor(m, accelerate=None).begin(H, C, iterations=50)
    assert isinstance(run, BoundaryRun) and run.planar
    run.step(2)
    up = C.copy()
    up[-1, 2] = 0.1
    assert run.same_handles(H, targets=C) and not run.same_handles(H, targets=up)


def test_a_retargeted_subspace_run_enriches_for_its_new_targets():
    """Enrichment (regions3) x retarget (the viewer's drag): a run whose span was judged good
    enough for its old targets enriches again for new ones; it stopped enriching before
    (its per-run flag kept) and ended 3.7e-3 above a fresh run's energy on this edit."""
    from arap_gle.kernels.spectral import SpectralKernel
    from meshdata import mesh
    from test_subspace_regions import region_edit

    m = mesh("bumpy.off")
    H, C = region_edit(m, "bend")
    k = H.size // 2

    def editor():
        return Editor(m, SpectralKernel(m, 60, "gradient", progress=False), step="subspace",
                      fixed_groups="handles")

    ed = editor()
    run = ed.begin(H, C, iterations=300, tol=1e-9)
    run.run()
    rounds = ed.global_step.rounds
    C2 = C.copy()
    C2[k:] += [0.0, 0.05 * m.bbox_diagonal, 0.0]
    run.retarget(C2, handles=H)
    res = run.run()
    assert ed.global_step.rounds > rounds
    fresh = editor().solve(H, C2, iterations=300, tol=1e-9)
    assert res.converged and res.energies[-1] <= fresh.energies[-1] * (1 + 1e-3)


def test_the_influence_map_of_a_gle_method_with_the_local_frame_is_its_column(tmp_path):
    """The viewer's influence map of a handle with the localised heat frame: for the ``gle``
    method (GLE with ``K_H``'s columns, made of ``gle_frame(H)``) it is that column; it was
    the subspace step's frame's reproducing kernel, 72 % off here."""
    import textwrap

    from arap_gle.viewer import Session

    p = tmp_path / "cap.toml"
    p.write_text(textwrap.dedent("""
        [mesh]
        generate = "icosphere"
        subdivisions = 4
        [[handle]]
        name = "cap"
        select = { where = "z > 0.97" }
        translate = [0.0, 0.0, 0.2]
        [[handle]]
        name = "south pole"
        select = { nearest = [0.0, 0.0, -1.0] }
        [roi]
        fixed_groups = "handles"
        [method]
        name = "gle"
        kernel = { type = "local-wavelets", penalty = ["alpha", 4.0] }
    """))
    s = Session(p)
    s.step()
    K, H = s.kernel(), s.handles()
    h = int(H[3])
    col = K.columns(H)[:, 3]
    np.testing.assert_allclose(s.influence(h), col, rtol=1e-10, atol=1e-12 * np.abs(col).max())
