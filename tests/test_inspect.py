"""``arap-gle inspect MESH [--json]`` on every case of the synthetic corpus, written to files
here (issue 18 step 5): what the mesh is, every finding with what the operators do about
it, exit 0 when it can be edited and 2 (``arap-gle: error: ...``) when it cannot."""
from __future__ import annotations

import json

import numpy as np
import pytest

from arap_gle.cli import main
from arap_gle.mesh import Mesh
from test_mesh_defects import CORPUS
from test_mesh_files import _T, _TF, _file_cases, _off


def _inspect(capsys, *argv):
    code = main(["inspect", *map(str, argv)])
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.parametrize("name", list(CORPUS))
def test_each_synthetic_case(tmp_path, capsys, name):
    V, F, H, needle, kinds, rest = CORPUS[name]
    p = tmp_path / f"{name}.off"
    p.write_text(_off(V, F.tolist()))
    want = Mesh(V, F, name=p.name).diagnosis
    code, out, err = _inspect(capsys, p, "--json")
    assert code == 0 and err == ""
    doc = json.loads(out)
    assert doc == {"file": str(p), **json.loads(json.dumps(want.to_dict()))}
    assert {f["kind"] for f in doc["findings"]} == kinds
    assert (doc["n_vertices"], doc["n_faces"]) == (len(V), len(F))
    assert doc["laplacian"] == ("cotan" if doc["clean"] else "intrinsic")
    assert doc["clean"] == (not (kinds - {"negative-cotan-weight"}))
    # the text: what the mesh is, each finding's message (with what is done about it)
    code, out, err = _inspect(capsys, p)
    assert code == 0 and err == ""     # no "arap-gle: warning" line: the summary says it all
    lines = out.splitlines()
    assert lines[0].startswith(f"{p.name}: {len(V)} vertices, {len(F)} faces, {want.n_components} component(s), "
                               f"{want.boundary_loops} boundary loop(s), genus ")
    for f in want.findings:
        assert f"  {f.message}" in lines
    assert lines[-1] == f"  editable: yes ({want.laplacian} Laplacian and mass matrix built)"


def test_counts_of_known_cases(tmp_path, capsys):
    V, F, *_ = CORPUS["two-components"]
    p = tmp_path / "two.off"
    p.write_text(_off(V, F.tolist()))
    doc = json.loads(_inspect(capsys, p, "--json")[1])
    assert (doc["n_components"], doc["genus"], doc["boundary_loops"], doc["findings"]) == (2, 0, 0, [])
    V, F, *_ = CORPUS["edge-in-4"]
    p.write_text(_off(V, F.tolist()))
    doc = json.loads(_inspect(capsys, p, "--json")[1])
    (f,) = doc["findings"]
    assert f["kind"] == "non-manifold-edge" and f["element"] == "edge" and f["count"] == 1
    assert f["ids"] == [sorted(int(i) for i in F[0][:2])] and doc["genus"] is None


@pytest.mark.parametrize("name, polygons, strips", [("quad.off", 54, 0), ("polygon.obj", 12, 0),
                                                    ("strips.ply", 0, 1)])
def test_file_cases_say_how_they_were_read(tmp_path, capsys, name, polygons, strips):
    p = _file_cases(tmp_path)[name]
    code, out, err = _inspect(capsys, p)
    assert code == 0 and err == ""
    read = [line for line in out.splitlines() if line.startswith("  read: ")]
    want = []
    if polygons:
        want.append(f"{polygons} polygon(s) triangulated as fans from their first corner")
    if strips:
        want.append(f"{strips} triangle strip(s) unrolled")
    assert read == ["  read: " + "; ".join(want)]
    doc = json.loads(_inspect(capsys, p, "--json")[1])
    assert doc["clean"] and doc["laplacian"] == "cotan" and doc["genus"] == 0


def test_not_a_mesh_is_exit_2(tmp_path, capsys):
    p = tmp_path / "words.off"
    p.write_text("hello\nthis is not a mesh\n")
    for argv in ((p,), (p, "--json")):
        code, out, err = _inspect(capsys, *argv)
        assert code == 2 and out == ""
        assert err == (f"arap-gle: error: {p}: line 1: not an OFF file: expected the header keyword OFF "
                       "(or COFF, NOFF, STOFF), found 'hello'\n")
    code, out, err = _inspect(capsys, tmp_path / "missing.obj")
    assert code == 2 and err == f"arap-gle: error: {tmp_path / 'missing.obj'}: no such mesh file\n"
    q = tmp_path / "short.off"
    q.write_text("OFF\n4 5 0\n" + _T + _TF)
    code, out, err = _inspect(capsys, q, "--json")
    assert code == 2 and out == "" and "declares 4 vertices and 5 faces" in err


def test_operators_out_of_range_are_not_editable(tmp_path, capsys):
    """Coordinates whose energies (and operators) would overflow are refused at load with
    the range stated (issue 19, step 6): exit 2, saying so."""
    p = tmp_path / "huge.off"
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]]) * 1e170
    p.write_text(_off(V, [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]))
    code, out, err = _inspect(capsys, p)
    assert code == 2 and "editable" not in out
    assert err.startswith("arap-gle: error: ") and "huge.off: coordinates beyond ±1e+150" in err
    assert "rescale" in err
