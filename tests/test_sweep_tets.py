"""Sweeps on a tet scene (noticed in session 8: ``arap-gle sweep`` refused every tet scene,
"needs a triangle mesh", because the sweep's scene kept V and F only): the sweep's scene
carries the tets, every run is the tet problem the scene defines (the same numbers as
solving the scene itself), the saved scene reloads as a TetMesh, and the report draws it."""
from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from conftest import REPO, SCENES

from arap_gle.mesh.tetmesh import TetMesh
from arap_gle.scene.loader import load_scene
from arap_gle.scene.solve import scene_solver, solve_frames
from arap_gle.study import sweep as sw
from arap_gle.study.metrics import energy_of

SCENE = SCENES / "tet_bar_bend.toml"
ARAP = {"name": "arap", "energy": "elements", "iterations": 60}


@pytest.fixture(scope="module")
def scene():
    return sw.prepare_scene(str(SCENE), SCENE, 2)


def test_the_sweep_scene_is_the_tet_mesh(scene):
    sc = load_scene(SCENE)
    assert isinstance(scene.mesh(), TetMesh)
    assert np.array_equal(scene.T, sc.mesh.T) and np.array_equal(scene.F, sc.mesh.boundary_faces)
    assert scene.mesh().m == sc.mesh.m


def test_a_run_is_the_scene_solved_as_a_tet_problem(scene):
    ref = sw.reference_task(scene)
    assert "error" not in ref, ref
    out = sw.run_task(scene, dict(ARAP), ref)
    assert all(r["error"] is None for r in out["rows"]), out["rows"]
    # what `arap-gle run` would compute on the scene, frame by frame
    sc = load_scene(SCENE)
    solver = scene_solver(sc, dict(ARAP))
    frames = solve_frames(solver, sc.solver_handles(), [sc.solver_targets(t) for t in scene.times])
    E = energy_of(sc.mesh)
    for row, (res, _) in zip(out["rows"], frames):
        assert row["arap_energy"] == pytest.approx(E(res.U), rel=1e-12)
        assert row["iterations"] == res.iterations
    assert out["rows"][-1]["arap_energy"] > 1e-3  # the bar is bent, not left at rest
    assert np.allclose(out["U"], frames[-1][0].U, atol=1e-12)


def test_the_saved_scene_reloads_with_its_tets(scene, tmp_path):
    p = sw.save_scene(tmp_path, scene)
    back = sw.load_scene_file(p)
    assert np.array_equal(back.T, scene.T) and isinstance(back.mesh(), TetMesh)
    assert back.fingerprint == scene.fingerprint


def test_the_fingerprint_is_of_the_tets():
    """Two tet meshes with one boundary surface but other tets are other scenes."""
    a = sw.prepare_scene(str(SCENE), SCENE, 2)
    assert a.fingerprint == sw.prepare_scene(str(SCENE), SCENE, 2).fingerprint
    from arap_gle.cache import array_key
    assert a.fingerprint != array_key(a.V, a.F, a.handles, np.asarray(a.times), *a.targets)


def test_sweep_and_report_cli_on_a_tet_scene(tmp_path):
    pytest.importorskip("distributed")
    pytest.importorskip("pandas")
    spec = tmp_path / "sw.toml"
    spec.write_text(f'scenes = ["{SCENE}"]\nframes = 2\n[[method]]\nname = "arap"\nenergy = "elements"\n'
                    'iterations = [20, 40]\n')
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""),
               OPENBLAS_NUM_THREADS="1", ARAP_GLE_CACHE=str(tmp_path / "cache"), MPLBACKEND="Agg",
               ARAP_GLE_QUIET="1")
    r = subprocess.run([sys.executable, "-m", "arap_gle", "sweep", str(spec), "--out", str(tmp_path / "o"),
                        "--workers", "1"], env=env, capture_output=True, text=True, timeout=600, cwd=REPO)
    assert r.returncode == 0, r.stderr
    import pandas as pd
    df = pd.read_parquet(tmp_path / "o" / "results.parquet")
    assert df["error"].isna().all() and len(df) == 4
    r = subprocess.run([sys.executable, "-m", "arap_gle", "report", "--sweep", str(tmp_path / "o")], env=env,
                       capture_output=True, text=True, timeout=600, cwd=REPO)
    assert r.returncode == 0, r.stderr
    md = (tmp_path / "o" / "report" / "report.md").read_text()
    assert "648 tets" in md
