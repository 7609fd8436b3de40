"""Review 10: bugs found where this session's features meet."""
import warnings

import numpy as np

import arap_gle as ag


def test_rotation_elimination_with_a_component_of_point_handles_only(monkeypatch):
    """The eliminated rotation edit held only the rotation handles for ω: a component whose
    handles are all point handles (no rotation) left A_ff singular (a FactorizationError);
    the GLE route gives it ω = 0. Both routes now agree."""
    import arap_gle.methods.rotation_editing as rot
    a = ag.shapes.icosphere(3)
    m = ag.Mesh(np.vstack([a.V, a.V + [3.0, 0, 0]]), np.vstack([a.F, a.F + a.n]))
    z = a.V[:, 2]
    lo, hi = np.flatnonzero(z < -0.7), np.flatnonzero(z > 0.7)
    R = ag.scene.rotation_matrix([1, 0, 0], 50)
    p = np.array([a.n, a.n + 5])                    # the second sphere: two point handles
    H = np.r_[lo, hi, p]
    C = np.r_[a.V[lo], a.V[hi] @ R.T, m.V[p] + [0, 0.1, 0]]
    got = {}
    for thr in (10 ** 9, 0):
        monkeypatch.setattr(rot.linear, "ELIMINATION_HANDLES", thr)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # point handles have no rotation
            got[thr] = ag.rotation_editing(m, H, C)
    gle, elim = got[10 ** 9], got[0]
    assert elim.info["gle_solver"] == "elimination"
    assert np.abs(gle.U - elim.U).max() <= 1e-12 * m.bbox_diagonal
    assert np.abs(gle.info["log_rotations"] - elim.info["log_rotations"]).max() <= 1e-12
