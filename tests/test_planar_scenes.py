"""Scenes of planar meshes (an OFF / OBJ file with z = 0) and the [dynamics] table
(issue 24 steps 2 and 3): frames of a scene as ARAP time steps."""
from __future__ import annotations

import json

import numpy as np
import pytest

import arap_gle as ag
from arap_gle.errors import SceneError
from arap_gle.mesh.planar import rectangle
from arap_gle.scene.loader import load_scene
from arap_gle.scene.solve import scene_solver, solve_frames


@pytest.fixture(scope="module")
def plate_file(tmp_path_factory):
    d = tmp_path_factory.mktemp("planar")
    m = rectangle((4.0, 1.0), (24, 6), jitter=0.2, seed=2)
    ag.write_mesh(d / "plate.off", ag.Mesh(m.V, m.F))  # n x 3 with z = 0
    ag.write_mesh(d / "plate.obj", ag.Mesh(m.V, m.F))
    return d


BEND = """
[mesh]
path = "{mesh}"

[[handle]]
name = "left"
select = {{ where = "x < 0.01" }}

[[handle]]
name = "right"
select = {{ where = "x > 3.99" }}
rotate = {{ axis = [0.0, 0.0, 1.0], degrees = 60.0, center = "centroid" }}
translate = [-0.5, 1.5, 0.0]

[method]
name = "{method}"
{extra}

[frames]
count = 3
"""


@pytest.mark.parametrize("name", ["plate.off", "plate.obj"])
def test_planar_scene_stays_planar_and_equals_arap(plate_file, name):
    path = plate_file / f"bend_{name}.toml"
    path.write_text(BEND.format(mesh=name, method="arap", extra="iterations = 40\ntol = 0\naccelerate = \"none\""))
    sc = load_scene(path)
    assert sc.mesh.dim == 2 and not np.any(sc.mesh.V[:, 2])
    H = sc.solver_handles()
    frames = [sc.solver_targets(t) for t in sc.frame_times()]
    assert not np.any(np.vstack(frames)[:, 2])  # an in-plane motion: a planar edit
    out = solve_frames(scene_solver(sc), H, frames)
    U = None
    for (res, _), C in zip(out, frames):
        assert np.abs(res.U[:, 2]).max() <= 1e-14
        ref = ag.arap(sc.mesh, H, C, iterations=40, tol=0, accelerate=None, init=U,
                      roi=sc.roi)
        assert np.abs(res.U - ref.U).max() < 1e-12
        U = ref.U


DYN = """
[mesh]
path = "plate.off"

[[handle]]
name = "left"
select = {{ where = "x < 0.01" }}

[method]
name = "{method}"
iterations = 20
tol = 0
accelerate = "none"

[dynamics]
h = 0.05
gravity = [0.0, -9.8, 0.0]
stiffness = 40.0

[frames]
count = 4
"""


@pytest.mark.parametrize("method", ["arap", "arap-gle"])
def test_dynamics_scene_frames_are_time_steps(plate_file, method):
    path = plate_file / f"sag_{method}.toml"
    path.write_text(DYN.format(method=method))
    sc = load_scene(path)
    assert sc.roi is None and sc.dynamics == {"h": 0.05, "gravity": [0.0, -9.8, 0.0], "stiffness": 40.0}
    H = sc.solver_handles()
    frames = [sc.solver_targets(t) for t in sc.frame_times()]
    out = solve_frames(scene_solver(sc), H, frames)
    d = ag.Dynamics(0.05, gravity=[0, -9.8, 0], stiffness=40.0)
    lows = []
    for (res, _), C in zip(out, frames):
        ref = ag.arap(sc.mesh, H, C, iterations=20, tol=0, accelerate=None, dynamics=d)
        assert np.abs(res.U - ref.U).max() < 1e-12
        assert not np.any(res.U[:, 2])
        lows.append(res.U[:, 1].min())
    assert lows[0] > lows[1] > lows[2] > lows[3]  # it falls, frame after frame


@pytest.mark.parametrize("table, message", [
    ("[dynamics]\ngravity = [0, -9.8, 0]\n", "missing key 'h'"),
    ("[dynamics]\nh = -1\n", "h"),
    ("[dynamics]\nh = 0.1\ndamping = 2\n", "unknown key 'damping'"),
    ("[dynamics]\nh = 0.1\nmass = \"full\"\n", "mass must be one of"),
])
def test_dynamics_table_errors(plate_file, table, message):
    text = DYN.format(method="arap").split("[dynamics]")[0] + table + "\n[frames]\ncount = 2\n"
    path = plate_file / "bad.toml"
    path.write_text(text)
    with pytest.raises(SceneError, match=message):
        load_scene(path)
    path.write_text(DYN.format(method="naive-laplacian").replace("iterations = 20\ntol = 0\naccelerate = \"none\"\n", ""))
    with pytest.raises(SceneError, match="dynamics run with the methods"):
        load_scene(path)


def test_shipped_letter_l_is_planar_and_its_file_the_generator():
    """scenes/letter_l_bend.toml: the shipped L is ``letter_l()`` (z = 0), every frame stays in
    the plane, and the stored subspace case is near the classic one (and not below its energy
    by more than round-off: the subspace holds fewer shapes)."""
    from conftest import SCENES
    from update_expected import load_expected
    from arap_gle.mesh.planar import letter_l

    sc = load_scene(SCENES / "letter_l_bend.toml")
    ref = letter_l()
    assert sc.mesh.dim == 2 and np.array_equal(sc.mesh.V, ref.V) and np.array_equal(sc.mesh.F, ref.F)
    a, b = load_expected("letter_l_bend"), load_expected("letter_l_bend:arap-gle-subspace")
    assert not np.any(a["positions"][:, 2]) and not np.any(b["positions"][:, 2])
    assert np.linalg.norm(a["positions"] - b["positions"], axis=1).max() <= 1e-3 * a["diagonal"]
    assert b["energy"] >= a["energy"] * (1 - 1e-9)
    # the foot end is where the scene puts it, the stem top held
    H = sc.solver_handles()
    assert np.abs(a["positions"][H] - sc.solver_targets(1.0)).max() <= 1e-10


def test_shipped_gravity_scene_is_classic_dynamics_frame_by_frame():
    """scenes/bar_gravity.toml: the frames are the time steps of ``arap(..., dynamics=d)``
    warm-started frame by frame, falling ever faster; the subspace case near it."""
    from conftest import SCENES
    from update_expected import load_expected

    sc = load_scene(SCENES / "bar_gravity.toml")
    assert sc.roi is None and sc.dynamics == {"h": 0.05, "gravity": [0.0, 0.0, -9.8], "stiffness": 1000.0}
    H = sc.solver_handles()
    frames = [sc.solver_targets(t) for t in sc.frame_times()]
    out = solve_frames(scene_solver(sc), H, frames)
    d = ag.Dynamics(0.05, gravity=[0, 0, -9.8], stiffness=1000.0)
    drops = []
    for (res, _), C in zip(out, frames):
        ref = ag.arap(sc.mesh, H, C, iterations=50, dynamics=d)
        assert np.abs(res.U - ref.U).max() < 1e-12
        drops.append(sc.mesh.V[:, 2].min() - res.U[:, 2].min())
    assert np.all(np.diff(np.diff(drops)) > 0)      # accelerating
    a, b = load_expected("bar_gravity"), load_expected("bar_gravity:arap-gle-subspace")
    assert np.abs(a["positions"] - out[-1][0].U).max() <= 1e-6 * a["diagonal"]
    assert np.linalg.norm(a["positions"] - b["positions"], axis=1).max() <= 1e-3 * a["diagonal"]
