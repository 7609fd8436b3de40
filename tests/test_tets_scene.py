"""Tet meshes in scenes (issue 24 step 1): [mesh] path = "x.mesh", arap-gle run writing
.mesh frames, the boundary surface in surface formats, errors exit 2."""
import numpy as np

import arap_gle as ag
from arap_gle.mesh.tetmesh import TetMesh
from arap_gle.scene.loader import load_scene
from arap_gle.scene.runner import run_scene
from conftest import SCENES, run_cli


def test_scene_with_a_tet_mesh_runs_and_writes_mesh_frames(tmp_path):
    s = load_scene(SCENES / "tet_bar_bend.toml")
    assert isinstance(s.mesh, TetMesh) and s.mesh.n == 208
    run = run_scene(s, frames=2, out=tmp_path / "o")
    assert [p.name for p in run.files if p.suffix == ".mesh"] == ["frame_0000.mesh", "frame_0001.mesh"]
    back = ag.load_mesh(tmp_path / "o" / "frame_0001.mesh")
    assert np.array_equal(back.V, run.frames_U[1]) and np.array_equal(back.T, s.mesh.T)
    res = run.results[1]
    assert res.stop == "energy" and res.handle_residual < 1e-12
    # the last frame is classic ARAP with the elements energy, converged, on the ROI the
    # scene makes (the unmoving group is its boundary): libigl's with every group as handles
    assert s.roi is not None and s.roi.fixed.size == 16
    t = s.frame_times(2)[1]
    H, C = s.handles(), s.targets(t)
    ref = ag.libigl_arap(s.mesh, H, C, energy="elements", iterations=1000)
    assert np.abs(run.frames_U[1] - ref.U).max() < 1e-4 * s.mesh.bbox_diagonal


def test_run_cli_on_a_tet_scene(tmp_path):
    r = run_cli(str(SCENES / "tet_bar_bend.toml"), "--out", str(tmp_path / "o"), "--frames", "2")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "o" / "frame_0001.mesh").is_file()
    r = run_cli(str(SCENES / "tet_bar_bend.toml"), "--out", str(tmp_path / "s"), "--frames", "1",
                "--format", "obj")
    assert r.returncode == 0, r.stderr
    surf = ag.load_mesh(tmp_path / "s" / "frame_0000.obj")  # the boundary surface, every vertex
    m = load_scene(SCENES / "tet_bar_bend.toml").mesh
    assert surf.n == m.n and np.array_equal(surf.F, m.boundary_faces)


def test_tet_scene_errors_exit_2(tmp_path):
    text = (SCENES / "tet_bar_bend.toml").read_text().replace(
        'path = "meshes/tet_bar.mesh"', f'path = "{SCENES / "meshes" / "tet_bar.mesh"}"')
    bad = tmp_path / "rims.toml"
    bad.write_text(text.replace('energy = "elements"', 'energy = "spokes_and_rims"'))
    r = run_cli(str(bad), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "tet mesh" in r.stderr and "Traceback" not in r.stderr
    (tmp_path / "flat.mesh").write_text(
        "MeshVersionFormatted 1\nDimension 3\nVertices\n4\n0 0 0 1\n1 0 0 1\n0 1 0 1\n1 1 0 1\n"
        "Tetrahedra\n1\n1 2 3 4 1\nEnd\n")
    bad.write_text(text.replace(str(SCENES / "meshes" / "tet_bar.mesh"), str(tmp_path / "flat.mesh")))
    r = run_cli(str(bad), "--out", str(tmp_path / "o2"))
    assert r.returncode == 2 and "zero-volume" in r.stderr and "tet 0" in r.stderr


def test_study_compare_on_a_tet_scene_reports_the_elements_energy():
    from arap_gle.study.compare import compare_scene

    s = load_scene(SCENES / "tet_bar_bend.toml")
    methods = [("naive Laplacian", {"name": "naive-laplacian"}), ("classic ARAP", {"name": "arap"}),
               ("libigl ARAP", {"name": "libigl-arap", "iterations": 300})]
    rows, runs, ref = compare_scene(s, methods, progress=False)
    E = ag.arap_energy(s.mesh, "elements")
    for row, (_, _, res, _) in zip(rows, runs):
        assert row["energy"] == float(E(res.U))
    assert "elements ARAP energy" in runs[0][2].reason  # the direct method's energy
    assert rows[1]["dist_arap"] < 1e-4 and rows[2]["dist_arap"] < 1e-3
