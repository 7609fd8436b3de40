"""The CLI on tet meshes (issue 24): ``arap-gle inspect x.mesh`` says tets (and counts the
boundary faces as such), ``run --format mesh`` writes MEDIT frames of a tet scene and is a
clear error (exit 2) for a triangle mesh."""
from __future__ import annotations

import json

import numpy as np

import arap_gle as ag
from arap_gle.cli import main as cli_main
from arap_gle.mesh.tetmesh import signed_volumes
from conftest import SCENES

TET = SCENES / "meshes" / "tet_bar.mesh"


def _inspect(capsys, *argv):
    code = cli_main(["inspect", *map(str, argv)])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def test_inspect_a_tet_mesh_says_tets(capsys):
    m = ag.load_mesh(TET)
    code, out, err = _inspect(capsys, TET)
    assert code == 0 and "Traceback" not in err
    first = out.splitlines()[0]
    assert f"{m.n} vertices" in first and f"{m.m} tets" in first
    assert f"{m.boundary_faces.shape[0]} boundary faces (triangles)" in first
    assert "genus" not in out and "smallest angle" not in out and "tetrahedral mesh" in out
    interior = m.n - np.unique(m.boundary_faces).size
    assert f"({interior} interior)" in first and interior > 0
    code, out, _ = _inspect(capsys, TET, "--json")
    doc = json.loads(out)
    assert code == 0 and doc["element"] == "tet" and doc["n_tets"] == m.m == 648
    assert doc["n_boundary_faces"] == doc["n_faces"] == m.boundary_faces.shape[0] == 324
    assert doc["n_interior_vertices"] == interior
    assert doc["volume"] == abs(signed_volumes(m.V, m.T).sum()) and abs(doc["volume"] - 4.0) < 1e-12


def test_inspect_tetgen_files_and_triangle_meshes(tmp_path, capsys):
    from arap_gle.mesh.tetmesh import tet_grid
    g = tet_grid(2)
    with open(tmp_path / "g.node", "w") as f:
        f.write(f"{g.n} 3 0 0\n" + "".join(f"{i} {float(x)!r} {float(y)!r} {float(z)!r}\n" for i, (x, y, z) in enumerate(g.V)))
    with open(tmp_path / "g.ele", "w") as f:
        f.write(f"{g.m} 4 0\n" + "".join(f"{i} {' '.join(map(str, t))}\n" for i, t in enumerate(g.T)))
    code, out, _ = _inspect(capsys, tmp_path / "g.ele", "--json")
    doc = json.loads(out)
    assert code == 0 and doc["element"] == "tet" and doc["n_tets"] == g.m
    code, out, _ = _inspect(capsys, SCENES / "meshes" / "decimated-knight.off", "--json")
    doc = json.loads(out)
    assert "element" not in doc and "n_tets" not in doc     # a triangle mesh's: the diagnosis alone
    code, out, _ = _inspect(capsys, SCENES / "meshes" / "letter_l.obj")
    assert code == 0 and "planar: every z is 0" in out and "n x 3 with z = 0" in out


def test_run_format_mesh_for_tets_and_refused_for_triangles(tmp_path, capsys):
    assert cli_main(["run", str(SCENES / "tet_bar_bend.toml"), "--out", str(tmp_path / "o"),
                     "--frames", "1", "--format", "mesh"]) == 0
    capsys.readouterr()
    back = ag.load_mesh(tmp_path / "o" / "frame_0000.mesh")
    m = ag.load_mesh(TET)
    assert np.array_equal(back.T, m.T)
    assert cli_main(["run", str(SCENES / "letter_l_bend.toml"), "--out", str(tmp_path / "t"),
                     "--frames", "1", "--format", "mesh"]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("arap-gle: error: ") and "letter_l_bend.toml" in err
    assert "triangle mesh" in err and "obj, ply or off" in err and "Traceback" not in err
    assert not (tmp_path / "t").exists() or not any((tmp_path / "t").iterdir())
