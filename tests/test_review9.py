"""Session 9's review: bugs found where features meet, one test each."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import SCENES, diverge_solves

from arap_gle.scene.loader import load_scene
from arap_gle.study import sweep as sw


def test_a_sweep_keeps_the_scenes_intrinsic_laplacian(tmp_path):
    """``[mesh] laplacian = "intrinsic"`` reaches the sweep's runs (the sweep's scene kept V and
    F only, so every run of bar_jittered_intrinsic.toml was the cotan problem, and its row's
    ``laplacian`` said so), the saved scene and the fingerprint (a cotan scene of the same
    mesh is another scene)."""
    path = SCENES / "bar_jittered_intrinsic.toml"
    assert load_scene(path).mesh.laplacian == "intrinsic"
    scene = sw.prepare_scene(str(path), path, 2)
    assert scene.mesh().laplacian == "intrinsic"
    back = sw.load_scene_file(sw.save_scene(tmp_path, scene))
    assert back.mesh().laplacian == "intrinsic" and back.fingerprint == scene.fingerprint
    cot = sw.prepare_scene(str(SCENES / "bar_jittered.toml"), SCENES / "bar_jittered.toml", 2)
    assert cot.mesh().laplacian == "cotan" and np.array_equal(cot.V, scene.V)
    assert cot.fingerprint != scene.fingerprint


def test_a_sweep_run_ended_at_a_failed_time_step_has_no_last_frame(monkeypatch):
    """The run's ``U`` is its last frame's (the report draws it as the last frame, coloured
    by its distance from the reference's last frame): a dynamics run that ended at a failed
    time step has none (it handed back the failed step's shape, of an earlier time)."""
    scene = sw.prepare_scene("bar_gravity.toml", SCENES / "bar_gravity.toml", 4)
    params = {"name": "arap", "iterations": 20}
    ok = sw.run_task(scene, dict(params), None)
    assert ok["U"] is not None and all(r["error"] is None for r in ok["rows"])
    diverge_solves(monkeypatch, lambda k: k == 2)
    got = sw.run_task(scene, dict(params), None)
    assert got["rows"][1]["stop"] == "diverging" and got["rows"][3]["error"].startswith("not run")
    assert got["U"] is None


@pytest.mark.parametrize("name", ["gle", "rotation-gle"])
def test_direct_methods_give_n_by_2_on_a_planar_mesh(name):
    """Every method's result is n × 2 on a mesh given as n × 2 (docs/planar.md): gle's and
    rotation-gle's were n × 3, and rotation-gle refused an n × 2 warm start (a frame loop or the
    viewer after another method's result)."""
    import warnings

    import meshdata
    from arap_gle.methods import registry
    from arap_gle.methods.rotation_editing import rotation_editing
    m = meshdata.plate()
    H, C = meshdata.plate_bend(m)
    solver = registry.make_solver(m, {"name": name})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        r = solver.solve(H, C)
        assert np.asarray(r.U).shape == (m.n, 2) and r.stop == "direct"
        again = solver.solve(H, C, init=np.asarray(r.U))
        np.testing.assert_allclose(again.U, r.U, atol=1e-12)  # the same edit (a kept system)
        if name == "rotation-gle":
            assert rotation_editing(m, H, C).U.shape == (m.n, 2)


def test_lazy_info_setdefault_and_popitem_see_the_made_value():
    """``LazyInfo`` (rotation_editing's ``info``): every read sees the made value; dict's own
    ``setdefault`` and ``popitem`` handed back the placeholder ``None``."""
    from arap_gle.methods.rotation_editing import LazyInfo
    d = LazyInfo({"a": 1}, b=lambda: 2)
    assert d.setdefault("b", 5) == 2 and d["b"] == 2
    d = LazyInfo({}, b=lambda: 2)
    assert d.popitem() == ("b", 2)
