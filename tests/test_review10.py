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


def test_run_without_keep_going_on_a_dynamics_scene_does_not_offer_keep_going(tmp_path, monkeypatch, capsys):
    """A failed time step of a [dynamics] scene run without --keep-going: the CLI said the
    later frames were not solved because "--keep-going solves them from the failed frame's
    best iterate", but --keep-going stops at a failed time step all the same."""
    from arap_gle.cli import main as cli_main
    from conftest import SCENES, diverge_solves

    diverge_solves(monkeypatch, lambda k: k == 2)
    out = tmp_path / "o"
    assert cli_main(["run", str(SCENES / "bar_gravity.toml"), "--frames", "4", "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "frames 3..4 were not solved" in err
    assert "--keep-going solves them" not in err
    assert "a dynamics scene's later time steps would integrate from the failed step" in err


def test_viewer_session_says_the_default_kernel_asked_on_an_roi(tmp_path):
    """method_on_roi now fills the gle method's default kernel (the exact bi-Laplacian) as
    "bilaplacian_mesh" on an ROI; the session, which keeps saying what was asked, said
    "bilaplacian_mesh" for a table naming no kernel (and "bilaplacian" when it was named)."""
    from pathlib import Path

    from arap_gle.viewer.session import Session
    src = (Path(__file__).parent.parent / "scenes" / "butterfly_roi.toml").read_text()
    p = tmp_path / "s.toml"
    p.write_text(src.replace('kernel = { type = "spectral", r = 20, penalty = "bilaplacian" }\n', ""))
    s = Session(p)
    assert s.solver.params["kernel"]["penalty"] == "bilaplacian_mesh"      # what ran
    assert s.params["kernel"] == {"type": "exact", "penalty": "bilaplacian"}  # what was asked
    named = Session(p, method={"name": "gle", "kernel": {"type": "exact", "penalty": "bilaplacian"}})
    assert named.params["kernel"] == s.params["kernel"]


def test_out_of_plane_gravity_on_an_n_x_2_mesh_is_refused():
    """A mesh given as n x 2 returns n x 2 results (mesh.output): a time step under gravity
    along z moved the plate out of its plane (z spread 0.5) and handed back its x, y only,
    as if nothing had happened off the plane. Static edits refuse off-plane targets; a time
    step now refuses off-plane forces, on the exact and the subspace paths."""
    import pytest

    from meshdata import plate, plate_bend
    m = plate()
    H, C = plate_bend(m, 0.5)
    for run in (lambda d: ag.arap(m, H, C, dynamics=d),
                lambda d: ag.Editor(m, ag.SpectralKernel(m, 20, progress=False), dynamics=d)
                .solve(H, C, iterations=20, tol=1e-7)):
        with pytest.raises(ValueError, match="planar mesh .* out of its plane"):
            run(ag.Dynamics(0.05, gravity=[0, 0, -9.8], stiffness=40.0))
        res = run(ag.Dynamics(0.05, gravity=[0, -9.8, 0], stiffness=40.0))   # in-plane: as before
        assert res.U.shape == (m.n, 2) and res.stop == "energy"


def test_set_handles_takes_the_targets_of_an_n_x_2_mesh():
    """``Editor.set_handles(H, targets=C)`` with the (l, 2) targets every other call of a
    planar mesh takes raised a numpy broadcast error ((l, 2) against (l, 3))."""
    from meshdata import plate, plate_bend
    m = plate()
    H, C = plate_bend(m, 0.5)
    ed = ag.Editor(m, ag.SpectralKernel(m, 20, progress=False))
    res = ed.solve(H, C, iterations=20, tol=1e-7)
    assert ed.set_handles(H, targets=C) is ed.global_step      # the prepared handle set
    assert res.U.shape == (m.n, 2)
