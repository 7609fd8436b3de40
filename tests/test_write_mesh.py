"""write_mesh: round trips (bit for bit for OBJ/PLY/OFF), texture coordinates, normals and
materials kept, errors before anything is written; arap-gle run --format; the viewer's save."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import igl
import numpy as np
import pytest

from arap_gle import load_mesh, shapes, write_mesh
from arap_gle.errors import MeshError, OutputError
from arap_gle.mesh.io import read_mesh, write_ply
from arap_gle.mesh.writers import vertex_normals

ROOT = Path(__file__).resolve().parents[1]


def _textured_obj(path: Path) -> Path:
    """A 3x3-quad grid bent into a roof, with awkward coordinates (full precision matters),
    per-corner texture coordinates with a seam down the middle column, hard-edged normals
    (one per side of the ridge), two materials and quads (fanned by the reader)."""
    rng = np.random.default_rng(3)
    xs = np.linspace(0.0, 1.0, 4)
    V = np.array([[x, y, 0.3 * (1 - abs(2 * x - 1))] for y in xs for x in xs])
    V += 1e-7 * rng.standard_normal(V.shape) / 3.0  # digits a %.6f writer would lose
    lines = ["# roof", "mtllib roof.mtl", "o roof"]
    lines += [f"v {x!r} {y!r} {z!r}" for x, y, z in V.tolist()]
    # texture coordinates: one per vertex, plus a second copy of column x = 1/3 (a seam)
    uv = [(float(x), float(y)) for y in xs for x in xs] + [(float(xs[1]) + 0.5, float(y)) for y in xs]
    lines += [f"vt {u!r} {v!r}" for u, v in uv]
    lines += ["vn -0.5 0 1", "vn 0.5 0 1"]  # left and right of the ridge
    faces = []
    for j in range(3):
        for i in range(3):
            q = [j * 4 + i, j * 4 + i + 1, (j + 1) * 4 + i + 1, (j + 1) * 4 + i]
            t = [16 + c // 4 if (c % 4 == 1 and i == 1) else c for c in q]
            n = 1 if i == 0 else 2
            faces.append((q, t, n))
    for k, (q, t, n) in enumerate(faces):
        if k == 0:
            lines.append("usemtl red")
        if k == 5:
            lines.append("usemtl blue")
        lines.append("f " + " ".join(f"{a + 1}/{b + 1}/{n}" for a, b in zip(q, t)))
    path.write_text("\n".join(lines) + "\n")
    (path.parent / "roof.mtl").write_text("newmtl red\nKd 1 0 0\nnewmtl blue\nKd 0 0 1\n")
    return path


@pytest.fixture
def roof(tmp_path):
    return load_mesh(_textured_obj(tmp_path / "roof.obj"))


def _tri_positions(mesh, U):
    return U[mesh.F]


@pytest.mark.parametrize("ext", [".obj", ".ply", ".off"])
def test_round_trip_is_bit_for_bit(tmp_path, ext):
    mesh = shapes.icosphere(2)
    rng = np.random.default_rng(0)
    U = mesh.V * [1.0, 2.0, 0.5] + rng.standard_normal(mesh.V.shape) * np.pi * 1e-3
    U[0] = [1e-300, -2.5e17, 5e-324]  # extremes of the double range
    p = write_mesh(tmp_path / f"u{ext}", mesh, U)
    back = load_mesh(p)
    assert back.V.tobytes() == U.tobytes()
    assert np.array_equal(back.F, mesh.F)
    # and the mesh's own positions when U is not given
    back = load_mesh(write_mesh(tmp_path / f"v{ext}", mesh))
    assert back.V.tobytes() == mesh.V.tobytes()


def test_stl_keeps_the_triangles_in_float32(tmp_path):
    mesh = shapes.icosphere(1)
    U = mesh.V * 1.5
    back = load_mesh(write_mesh(tmp_path / "u.stl", mesh, U))
    assert back.m == mesh.m and back.n == mesh.n
    # each written triangle is the input's, rounded to float32, in face order
    assert np.array_equal(back.V[back.F], U[mesh.F].astype(np.float32).astype(np.float64))


def test_obj_keeps_texcoords_normals_materials(roof, tmp_path):
    d = roof.file_data
    assert d.mtllib == ("roof.mtl",) and [n for _, n in d.materials] == ["red", "blue"]
    assert d.materials[1][0] == 10  # quad 5 starts at triangle 10
    out = write_mesh(tmp_path / "copy.obj", roof)
    back = load_mesh(out)
    b = back.file_data
    assert back.V.tobytes() == roof.V.tobytes() and np.array_equal(back.F, roof.F)
    assert np.array_equal(b.texcoords, d.texcoords)
    assert np.array_equal(b.texcoord_faces, d.texcoord_faces)
    assert np.array_equal(b.normals, d.normals) and np.array_equal(b.normal_faces, d.normal_faces)
    assert b.mtllib == d.mtllib and b.materials == d.materials
    text = out.read_text()
    assert text.count("usemtl") == 2 and "mtllib roof.mtl" in text


def test_deformed_obj_keeps_texcoords_and_recomputes_normals(roof, tmp_path):
    d = roof.file_data
    U = roof.V.copy()
    U[:, 1:] *= -1.0  # the roof turned over (half a turn about x): the normals must follow
    back = load_mesh(write_mesh(tmp_path / "flip.obj", roof, U)).file_data
    assert np.array_equal(back.texcoords, d.texcoords)
    assert np.array_equal(back.texcoord_faces, d.texcoord_faces)
    assert np.array_equal(back.normal_faces, d.normal_faces)  # hard edge kept
    expect = vertex_normals(U, roof.F, d.normal_faces, count=2)
    np.testing.assert_allclose(back.normals, expect, rtol=0, atol=0)
    assert (back.normals[:, 2] < 0).all() and (d.normals[:, 2] > 0).all()
    # the input's normals where asked
    kept = load_mesh(write_mesh(tmp_path / "kept.obj", roof, U, normals="input")).file_data
    assert np.array_equal(kept.normals, d.normals)
    none = load_mesh(write_mesh(tmp_path / "none.obj", roof, U, normals="none")).file_data
    assert none.normals is None and np.array_equal(none.texcoords, d.texcoords)


def test_recomputed_normals_are_libigl_area_weighted(tmp_path):
    mesh = shapes.icosphere(2)
    U = mesh.V * [1.0, 0.7, 1.3]
    back = load_mesh(write_mesh(tmp_path / "n.ply", mesh, U, normals="recompute")).file_data
    ref = igl.per_vertex_normals(U, mesh.F, igl.PER_VERTEX_NORMALS_WEIGHTING_TYPE_AREA)
    np.testing.assert_allclose(back.normals, ref, atol=1e-12)


def test_ply_keeps_per_vertex_texcoords_and_normals(tmp_path):
    mesh = shapes.icosphere(1)
    n = mesh.n
    rng = np.random.default_rng(1)
    uv = rng.random((n, 2))
    N = mesh.V / np.linalg.norm(mesh.V, axis=1, keepdims=True)
    props = "property double x\nproperty double y\nproperty double z\n" \
            "property double nx\nproperty double ny\nproperty double nz\n" \
            "property double s\nproperty double t\n"
    head = (f"ply\nformat binary_little_endian 1.0\nelement vertex {n}\n{props}"
            f"element face {mesh.m}\nproperty list uchar int vertex_indices\nend_header\n")
    faces = np.empty(mesh.m, dtype=[("n", "u1"), ("v", "<i4", (3,))])
    faces["n"], faces["v"] = 3, mesh.F
    src = tmp_path / "src.ply"
    src.write_bytes(head.encode() + np.hstack([mesh.V, N, uv]).astype("<f8").tobytes()
                    + faces.tobytes())
    m = load_mesh(src)
    back = load_mesh(write_mesh(tmp_path / "copy.ply", m)).file_data
    assert back.V.tobytes() == mesh.V.tobytes()
    assert np.array_equal(back.texcoords, uv) and np.array_equal(back.normals, N)
    U = mesh.V * 2.0
    moved = load_mesh(write_mesh(tmp_path / "moved.ply", m, U)).file_data
    assert np.array_equal(moved.texcoords, uv)
    np.testing.assert_allclose(moved.normals, vertex_normals(U, mesh.F), atol=0)
    # PLY -> OBJ: per-vertex coordinates become vt indexed like the vertices
    obj = load_mesh(write_mesh(tmp_path / "copy.obj", m)).file_data
    assert np.array_equal(obj.texcoords[obj.texcoord_faces], uv[mesh.F])


def test_obj_with_a_seam_to_ply_drops_texcoords_with_a_warning(roof, tmp_path, caplog):
    back = load_mesh(write_mesh(tmp_path / "roof.ply", roof, normals="none")).file_data
    assert back.texcoords is None
    assert "seam" in caplog.text and "vertex" in caplog.text


def test_errors_before_anything_is_written(roof, tmp_path):
    with pytest.raises(OutputError, match=r"\.vtk.*\.obj, \.off, \.ply, \.stl"):
        write_mesh(tmp_path / "a.vtk", roof)
    with pytest.raises(OutputError, match="without an extension"):
        write_mesh(tmp_path / "a", roof)
    with pytest.raises(OutputError, match="does not exist"):
        write_mesh(tmp_path / "missing" / "a.obj", roof)
    (tmp_path / "dir.obj").mkdir()
    with pytest.raises(OutputError, match="is a folder"):
        write_mesh(tmp_path / "dir.obj", roof)
    with pytest.raises(MeshError, match=r"shape \(3, 3\).*\(16, 3\)"):
        write_mesh(tmp_path / "b.obj", roof, np.zeros((3, 3)))
    U = roof.V.copy()
    U[7, 1] = np.nan
    with pytest.raises(MeshError, match="vertex 7 are not finite"):
        write_mesh(tmp_path / "c.ply", roof, U)
    with pytest.raises(MeshError, match="normals='input'"):
        write_mesh(tmp_path / "d.obj", shapes.icosphere(0), normals="input")
    if os.geteuid() != 0:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        try:
            with pytest.raises(OutputError, match="not writable"):
                write_mesh(ro / "e.obj", roof)
        finally:
            ro.chmod(0o700)
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == sorted(["roof.obj", "roof.mtl", "dir.obj", "ro"][: 4 if os.geteuid() != 0 else 3])


def test_write_ply_unchanged(tmp_path):
    mesh = shapes.icosphere(1)
    write_ply(tmp_path / "w.ply", mesh.V, mesh.F)
    d = read_mesh(tmp_path / "w.ply")
    assert d.V.tobytes() == mesh.V.tobytes() and d.normals is None and d.texcoords is None


def _cli(*args, cwd):
    env = dict(os.environ, PYTHONPATH=str(ROOT), ARAP_GLE_QUIET="1")
    return subprocess.run([sys.executable, "-m", "arap_gle", *args], cwd=cwd, env=env,
                          capture_output=True, text=True)


SCENE = """[mesh]
path = "roof.obj"
[[handle]]
name = "left"
select = { ids = [0, 4, 8, 12] }
[[handle]]
name = "right"
select = { ids = [3, 7, 11, 15] }
key = [{ t = 1.0, translate = [0.0, 0.0, 0.2] }]
[method]
name = "naive-laplacian"
"""


def test_run_format(tmp_path):
    _textured_obj(tmp_path / "roof.obj")
    (tmp_path / "roof.toml").write_text(SCENE)
    r = _cli("run", "roof.toml", "--frames", "2", "--out", "out", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    out = tmp_path / "out"
    assert sorted(p.name for p in out.glob("frame_*")) == ["frame_0000.obj", "frame_0001.obj"]
    rep = json.loads((out / "report.json").read_text())
    assert rep["frames"][1]["file"] == "frame_0001.obj"
    src = load_mesh(tmp_path / "roof.obj").file_data
    last = load_mesh(out / "frame_0001.obj").file_data
    assert np.array_equal(last.texcoords, src.texcoords) and last.materials == src.materials
    # --format ply replaces the OBJ frames (stale ones removed)
    r = _cli("run", "roof.toml", "--frames", "2", "--out", "out", "--format", "ply", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in out.glob("frame_*")) == ["frame_0000.ply", "frame_0001.ply"]
    r = _cli("run", "roof.toml", "--out", "out", "--format", "vtk", cwd=tmp_path)
    assert r.returncode == 2 and "vtk" in r.stderr and "Traceback" not in r.stderr


def test_run_format_default_ply_for_generated(tmp_path):
    from arap_gle.scene.runner import run_scene

    (tmp_path / "s.toml").write_text(
        '[mesh]\ngenerate = "icosphere"\nsubdivisions = 1\n[[handle]]\nname = "a"\n'
        'select = { where = "z > 0.8" }\n[[handle]]\nname = "b"\nselect = { where = "z < -0.8" }\n'
        '[method]\nname = "naive-laplacian"\n')
    run = run_scene(tmp_path / "s.toml", frames=1, out=tmp_path / "o", progress=False)
    assert [p.name for p in run.files] == ["frame_0000.ply", "report.json"]
    run = run_scene(tmp_path / "s.toml", frames=1, out=tmp_path / "o", progress=False,
                    format="off")
    assert [p.name for p in run.files] == ["frame_0000.off", "report.json"]
    assert not (tmp_path / "o" / "frame_0000.ply").exists()
    back = load_mesh(tmp_path / "o" / "frame_0000.off")
    assert back.V.tobytes() == run.frames_U[0].tobytes()


def test_viewer_save_writes_the_current_shape(tmp_path):
    from arap_gle.scene.loader import load_scene
    from arap_gle.viewer.session import Session

    _textured_obj(tmp_path / "roof.obj")
    (tmp_path / "roof.toml").write_text(SCENE)
    s = Session(load_scene(tmp_path / "roof.toml"), method={"name": "naive-laplacian"})
    s.set_time(1.0)
    s.step()
    assert np.abs(s.U - s.mesh.V).max() > 0.1
    saved = s.save_scene(tmp_path / "sub" / "edit.toml")
    shape = tmp_path / "sub" / "edit_shape.obj"
    assert "edit_shape.obj" in saved.read_text()
    back = load_mesh(shape)
    assert back.V.tobytes() == s.U.tobytes() and np.array_equal(back.F, s.mesh.F)
    src = s.mesh.file_data
    assert np.array_equal(back.file_data.texcoords, src.texcoords)
    assert back.file_data.materials == src.materials
