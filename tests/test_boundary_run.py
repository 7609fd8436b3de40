"""A run whose fixed handle groups are its boundary (``Editor(fixed_groups="boundary")``, the
default) takes new targets for the same handle set like any editor run: the viewer's drag
goes on warm on the prepared system instead of beginning (and factoring) anew each frame."""
import numpy as np
import pytest

import arap_gle as ag
from arap_gle import Editor
from arap_gle.methods.boundary_run import BoundaryRun
from meshdata import mesh
from test_subspace_regions import region_edit


@pytest.fixture(scope="module")
def bend():
    m = mesh("bumpy.off")
    H, C = region_edit(m, "bend")
    return m, H, C


def _moved(m, H, C, k, dy):
    C2 = C.copy()
    C2[k:] += [0.0, dy * m.bbox_diagonal, 0.0]
    return C2


def test_retarget_keeps_the_boundary_system_and_matches_handles_as_handles(bend):
    m, H, C = bend
    k = H.size // 2                       # the first half is the fixed region
    ed = Editor(m, accelerate=None)
    run = ed.begin(H, C, iterations=200, tol=1e-9)
    assert isinstance(run, BoundaryRun) and run.editor is ed.last_editor
    run.step(5)
    made = ed.last_editor.stats["nxn_factorizations"]
    C2 = _moved(m, H, C, k, 0.05)
    assert run.same_handles(H, targets=C2) and run.same_handles(H)
    assert not run.same_handles(H[::-1]) and not run.same_handles(H[:-1])
    run.retarget(C2, handles=H)
    assert run.retargets == 1 and ed.last_editor.stats["nxn_factorizations"] == made
    res = run.run()
    assert res.converged and not res.failed
    assert np.abs(res.U[H] - C2).max() <= 1e-10 * m.bbox_diagonal
    # the same edit with the fixed region as hard handles, from the same start: the same shape
    ref = Editor(m, accelerate=None, fixed_groups="handles").solve(H, C2, iterations=200, tol=1e-9,
                                                                   init=res.U)
    assert np.abs(res.U - ref.U).max() <= 1e-6 * m.bbox_diagonal


def test_a_fixed_group_that_moves_is_not_retargeted(bend):
    m, H, C = bend
    k = H.size // 2
    ed = Editor(m, accelerate=None)
    run = ed.begin(H, C, iterations=50, tol=0)
    run.step(2)
    U, it = run.U.copy(), run.iterations
    C3 = C.copy()
    C3[:k] += [0.01 * m.bbox_diagonal, 0.0, 0.0]   # the fixed region moves
    assert run.same_handles(H) and not run.same_handles(H, targets=C3)
    with pytest.raises(ag.HandleError, match="move a fixed handle group"):
        run.retarget(C3)
    with pytest.raises(ag.HandleError, match="keeps the run's handle set"):
        run.retarget(C3[::-1], handles=H[::-1])
    assert run.iterations == it and np.array_equal(run.U, U) and run.retargets == 0
    # a fresh begin with the moved group treats it as a handle (no boundary)
    assert not isinstance(ed.begin(H, C3, iterations=5), BoundaryRun)


def test_the_session_drag_retargets_with_a_fixed_group():
    """The viewer's drag (Session.set_group_transform on a moving group) over a run whose
    fixed group is its boundary: retargeted, no new handle set."""
    from arap_gle.scene.data import shipped_scene
    from arap_gle.scene.loader import load_scene
    from arap_gle.viewer import Session

    sc = load_scene(shipped_scene("bar_bend"))
    s = Session(sc, method={"name": "arap-gle", "iterations": 30, "tol": 1e-7})
    fixed = [g.name for g in s.groups if not g.moving]
    moving = [g.name for g in s.groups if g.moving]
    assert fixed and moving
    # the fixed pole given an identity transform: a moving group at rest, so a handle group
    # for the scene's ROI but the boundary inside the editor
    s.set_group_transform(fixed[0], np.eye(4))
    s.step(iterations=3)
    ed = s.solver.state["editor"]
    run = s._run
    assert isinstance(run, BoundaryRun), type(run)
    sets = ed.stats["handle_sets"]
    M = s.group_transform(moving[0]).copy()
    M[:3, 3] += 0.01 * sc.mesh.bbox_diagonal
    s.set_group_transform(moving[0], M)
    assert s.stats["retargeted"] and s._run is run and ed.stats["handle_sets"] == sets
