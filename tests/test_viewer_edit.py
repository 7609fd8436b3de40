"""Handles and the ROI edited as the viewer's mouse does (issue 23 step 4), headless through
:class:`Session` and ``arap-gle view --script``: groups made by clicks and by a brush,
vertices added and removed, ring growth, a painted ROI, a deleted group, saved scenes that
reproduce the state (same groups, ROI and solve), each error named; the pick → vertex map
with synthetic picks; frames in the input's format with an OBJ's materials copied."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.sparse.csgraph import dijkstra

from arap_gle.errors import HandleError, OutputError, SceneError
from arap_gle.mesh.roi import ROI, edge_graph
from arap_gle.scene.data import shipped_scene
from arap_gle.scene.loader import load_scene
from arap_gle.scene.runner import run_scene
from arap_gle.viewer import Session
from arap_gle.viewer.picking import vertex_of_pick

from conftest import REPO

ARAP = {"name": "arap", "iterations": 30, "tol": 0.0}


@pytest.fixture(scope="module")
def knight():
    return load_scene(shipped_scene("knight"))


def _free(s):
    """Vertices in no group, far from each other in id order."""
    own = np.zeros(s.mesh.n, bool)
    for g in s.groups:
        own[g.ids] = True
    return np.flatnonzero(~own)


def _shift(dy):
    M = np.eye(4)
    M[1, 3] = dy
    return M


def _state(s):
    return ([(g.name, g.ids.tolist(), g.center.tolist()) for g in s.groups], sorted(s.overrides),
            None if s.roi is None else s.roi.tolist(), dict(s._roi_spec), s.U.copy(), s.revision)


def _same_state(a, b):
    assert a[:4] == b[:4] and a[5] == b[5] and np.array_equal(a[4], b[4])


# ------------------------------------------------------------ the brush
def test_brush_is_the_edge_path_ball(knight):
    """A brush around a vertex is exactly the scene's `distance` region around it (Dijkstra
    on rest edge lengths), and a brush around a point starts at the corners of its face."""
    s = Session(knight, method=ARAP)
    v, r = int(_free(s)[40]), 0.08
    ids = s.brush(r, center=v)
    d = dijkstra(edge_graph(s.mesh), indices=[v])[0]
    assert np.array_equal(ids, np.flatnonzero(d <= r)) and ids.size > 3
    assert np.array_equal(ids, ROI.within(s.mesh, [v], r).vertices)
    # a point exactly at a vertex: the same ball
    assert np.array_equal(s.brush(r, point=s.mesh.V[v].tolist()), ids)
    # a point inside a face: min over its corners of (straight distance + edge path)
    f = s.mesh.F[123]
    p = s.mesh.V[f].T @ np.array([0.5, 0.3, 0.2])
    D = dijkstra(edge_graph(s.mesh), indices=f)
    best = (D + np.linalg.norm(s.mesh.V[f] - p, axis=1)[:, None]).min(axis=0)
    assert np.array_equal(s.brush(r, point=p.tolist()), np.flatnonzero(best <= r))


@pytest.mark.parametrize("brush, err, match", [
    ({"radius": 1e-9, "point": None}, SceneError, "empty brush: no vertex within radius 1e-09"),
    ({"radius": 0.0, "center": 3}, SceneError, "radius must be a finite number > 0"),
    ({"radius": 0.1, "center": 10_000}, HandleError, "center vertex 10000 out of range .*502 vertices"),
    ({"radius": 0.1}, SceneError, "give one of center"),
    ({"radius": 0.1, "center": 1, "point": [0, 0, 0]}, SceneError, "give one of center"),
    ({"radius": 0.1, "centre": 1}, SceneError, "unknown key 'centre'"),
])
def test_brush_errors(knight, brush, err, match):
    s = Session(knight, method=ARAP)
    if "point" in brush and brush["point"] is None:  # the middle of a face, away from corners
        brush = {**brush, "point": (s.mesh.V[s.mesh.F[7]].mean(axis=0)).tolist()}
    before = _state(s)
    with pytest.raises(err, match=match) as e:
        s.add_group(brush=brush)
    assert "knight.toml: add_group:" in str(e.value)
    _same_state(_state(s), before)


# ------------------------------------------------------------ groups
def test_group_by_clicks_and_brush_add_remove_grow_delete(knight):
    s = Session(knight, method=ARAP)
    free = _free(s)
    a, b, c = (int(x) for x in free[[10, 20, 30]])
    name = s.add_group([a])                       # a click makes a group
    assert name == "#4" and s.group(name).ids.tolist() == [a]
    assert s.add_vertices(name, ids=[b, c]) == 2  # two more clicks
    assert s.group(name).ids.tolist() == sorted([a, b, c])
    np.testing.assert_array_equal(s.group(name).center, s.mesh.V[[a, b, c]].mean(axis=0))
    assert s.remove_vertices(name, ids=[b]) == 1
    assert s.group(name).ids.tolist() == sorted([a, c])
    # a brush group, grown by a ring, then a brush removes part of it
    v = int(free[200])
    brushed = s.add_group(brush={"radius": 0.05, "center": v}, name="brushed")
    ball = s.brush(0.05, center=v)
    assert np.array_equal(s.group(brushed).ids, ball)
    added = s.grow_group(brushed, 1)
    grown = ROI.grow(s.mesh, ball, 1).vertices
    own = np.zeros(s.mesh.n, bool)
    for g in s.groups:
        if g.name != brushed:
            own[g.ids] = True
    expect = grown[~own[grown]]                   # growth stops at the other groups
    assert np.array_equal(s.group(brushed).ids, expect) and added == expect.size - ball.size
    removed = s.remove_vertices(brushed, brush={"radius": 0.02, "center": v})
    assert removed == s.brush(0.02, center=v).size
    assert not np.isin(s.brush(0.02, center=v), s.group(brushed).ids).any()
    s.remove_group(name)                          # delete a group
    assert [g.name for g in s.groups] == ["head", "foot1", "foot2", "brushed"]
    # the handles are the groups' vertices, and a transform moves the new group
    s.set_group_transform(brushed, _shift(0.05))
    res = s.step()
    g = s.group(brushed)
    np.testing.assert_allclose(res.U[g.ids], s.mesh.V[g.ids] + [0, 0.05, 0], atol=1e-12)


def test_group_errors_are_named_and_change_nothing(knight):
    s = Session(knight, method=ARAP)
    head = s.group("head").ids
    free = _free(s)
    name = s.add_group([int(free[0]), int(free[1])])
    before = _state(s)
    cases = [
        (lambda: s.add_group([int(head[0])]), HandleError,
         f"add_group: vertex {int(head[0])} is already in group 'head'"),
        (lambda: s.add_vertices(name, ids=[int(head[2])]), HandleError,
         f"add_vertices: vertex {int(head[2])} is already in group 'head'"),
        (lambda: s.add_vertices(name, brush={"radius": 0.5, "center": int(free[0])}), HandleError,
         "add_vertices: vertex .* is already in group"),
        (lambda: s.add_vertices(name, ids=[502]), HandleError, "add_vertices: .*502"),
        (lambda: s.add_vertices(name, ids=[int(free[0])]), SceneError, "nothing to add"),
        (lambda: s.add_vertices("hed", ids=[int(free[5])]), SceneError,
         "add_vertices: unknown group 'hed' \\(did you mean 'head'\\?\\)"),
        (lambda: s.add_vertices(name), SceneError, "either as ids or as a brush"),
        (lambda: s.remove_vertices(name, ids=[int(free[7])]), HandleError,
         f"vertex {int(free[7])} is not in group '{name}'"),
        (lambda: s.remove_vertices(name, ids=[int(free[0]), int(free[1])]), SceneError,
         "would leave it empty; use remove_group"),
        (lambda: s.remove_vertices("head", brush={"radius": 1e-6, "center": int(free[9])}), SceneError,
         "the brush holds no vertex of group 'head'"),
        (lambda: s.grow_group(name, 0), SceneError, "grow_group: rings must be"),
        (lambda: s.grow_group("nope"), SceneError, "grow_group: unknown group 'nope'"),
        (lambda: s.remove_group("nope"), SceneError, "remove_group: unknown group 'nope'"),
    ]
    for fn, err, match in cases:
        with pytest.raises(err, match=match):
            fn()
        _same_state(_state(s), before)
    fresh = Session(knight, method=ARAP)  # every group moves: no ROI
    with pytest.raises(SceneError, match="grow_roi: there is no region of interest to grow"):
        fresh.grow_roi()
    # an ROI made only by an unmoving group (its complement) cannot grow
    fresh.add_group([int(free[0])])
    assert fresh.roi is not None and fresh.roi.size == fresh.mesh.n - 1
    with pytest.raises(SceneError, match="cannot grow: it reaches the unmoving groups"):
        fresh.grow_roi()


# ------------------------------------------------------------ the ROI
def test_paint_erase_and_grow_roi(knight):
    s = Session(knight, method=ARAP)
    head = s.group("head").ids
    assert s.roi is None
    # the first stroke starts from the moving handles: every group moves in the knight
    movers = np.unique(np.concatenate([g.ids for g in s.groups]))
    v = int(head[0])
    s.paint_roi(brush={"radius": 0.1, "center": v})
    expect = np.union1d(movers, s.brush(0.1, center=v))
    assert np.array_equal(s.roi, expect)
    w = int(_free(s)[100])
    s.paint_roi(ids=[w])
    assert np.array_equal(s.roi, np.union1d(expect, [w]))
    s.paint_roi(ids=[w], erase=True)
    assert np.array_equal(s.roi, expect)
    before = s.roi.copy()
    s.grow_roi(2)
    assert np.array_equal(s.roi, ROI.grow(s.mesh, before, 2).vertices)
    # erasing a handle vertex is refused, naming it
    state = _state(s)
    with pytest.raises(SceneError, match=f"paint_roi.*vertex {v} .*outside the region of interest"):
        s.paint_roi(ids=[v], erase=True)
    with pytest.raises(SceneError, match="erase must be true or false"):
        s.paint_roi(ids=[w], erase="yes")
    with pytest.raises(HandleError, match="paint_roi: .*out of range"):
        s.paint_roi(ids=[-1])
    _same_state(_state(s), state)
    res = s.step()
    out = np.setdiff1d(np.arange(s.mesh.n), s.roi)
    assert out.size > 0 and np.array_equal(res.U[out], s.mesh.V[out])


# ------------------------------------------------------------ saved scenes
def _edit(s):
    free = _free(s)
    g = s.add_group(brush={"radius": 0.04, "center": int(free[150])}, name="cheek")
    s.add_vertices(g, ids=[int(free[3])])
    s.grow_group(g, 1)
    s.remove_vertices(g, ids=[int(free[3])])
    s.remove_group("foot2")
    s.set_group_transform(g, _shift(0.03))
    s.paint_roi(brush={"radius": 0.15, "center": int(s.group(g).ids[0])})
    s.grow_roi(1)
    return g


def test_saved_scene_reproduces_groups_roi_and_solve(knight, tmp_path):
    s = Session(knight, method=ARAP)
    g = _edit(s)
    res = s.step()
    path = s.save_scene(tmp_path / "edited.toml")
    saved = load_scene(path)
    assert [x.name for x in saved.groups] == [x.name for x in s.groups]
    for a, b in zip(saved.groups, s.groups):
        assert np.array_equal(np.sort(a.ids), np.sort(b.ids))
    back = Session(saved, method=ARAP)
    assert np.array_equal(back.roi, s.roi)
    assert np.array_equal(back.handles(), s.handles())
    np.testing.assert_array_equal(back.targets(), s.targets())
    res2 = back.step()
    assert res2.iterations == res.iterations
    assert np.abs(res2.U - res.U).max() <= 1e-9 * knight.mesh.bbox_diagonal
    run = run_scene(saved, frames=1, progress=False)
    assert np.abs(run.frames_U[0] - res.U).max() <= 1e-9 * knight.mesh.bbox_diagonal
    assert g in path.read_text()


def test_save_never_overwrites_a_users_file(knight, tmp_path):
    s = Session(knight, method={"name": "arap", "iterations": 2})
    mine = tmp_path / "notes.toml"
    mine.write_text("my own notes\n")
    with pytest.raises(OutputError, match="notes.toml: refusing to overwrite the saved scene"):
        s.save_scene(mine)
    assert mine.read_text() == "my own notes\n" and not (tmp_path / "notes_shape.off").exists()
    shape = tmp_path / "fresh_shape.off"
    shape.write_text("OFF\n0 0 0\n")
    with pytest.raises(OutputError, match="fresh_shape.off: refusing to overwrite the current shape"):
        s.save_scene(tmp_path / "fresh.toml")
    assert not (tmp_path / "fresh.toml").exists() and shape.read_text() == "OFF\n0 0 0\n"
    # its own files are replaced: saving twice works
    p = s.save_scene(tmp_path / "again.toml")
    s.step()
    assert s.save_scene(p) == p and (tmp_path / "again_shape.off").is_file()


# ------------------------------------------------------------ action scripts
SCRIPT = """
[[action]]
do = "add_group"
name = "cheek"
brush = { radius = 0.04, center = %(c)d }
[[action]]
do = "add_vertices"
group = "cheek"
ids = [%(x)d]
[[action]]
do = "grow_group"
group = "cheek"
rings = 1
[[action]]
do = "remove_vertices"
group = "cheek"
ids = [%(x)d]
[[action]]
do = "remove_group"
group = "foot2"
[[action]]
do = "set_group_transform"
group = "cheek"
matrix = [[1, 0, 0, 0], [0, 1, 0, 0.03], [0, 0, 1, 0], [0, 0, 0, 1]]
[[action]]
do = "paint_roi"
brush = { radius = 0.15, center = %(p)d }
[[action]]
do = "grow_roi"
[[action]]
do = "step"
[[action]]
do = "save_scene"
path = "saved.toml"
"""


def _cli(*args, cwd):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    return subprocess.run([sys.executable, "-m", "arap_gle", "view", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


def test_script_verbs_equal_the_session(knight, tmp_path):
    s = Session(knight, method=ARAP)
    free = _free(s)
    c, x = int(free[150]), int(free[3])
    ref = Session(knight, method=ARAP)
    _edit(ref)
    p_vertex = int(ref.group("cheek").ids[0])
    ref_res = ref.step()
    script = tmp_path / "edit.toml"
    script.write_text(SCRIPT % {"c": c, "x": x, "p": p_vertex})
    scene = tmp_path / "scene.toml"
    scene.write_text(shipped_scene("knight").read_text().replace(
        'path = "meshes/decimated-knight.off"', f'path = "{shipped_scene("knight").parent}/meshes/decimated-knight.off"')
        .replace('"meshes/decimated-knight-selection.dmat"',
                 f'"{shipped_scene("knight").parent}/meshes/decimated-knight-selection.dmat"')
        .replace("iterations = 500", "iterations = 30\ntol = 0.0"))
    r = _cli(str(scene), "--script", str(script), "--out", str(tmp_path / "out"), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    U = __import__("arap_gle").load_mesh(tmp_path / "out" / "frame_0000.off").V
    assert np.abs(U - ref_res.U).max() <= 1e-9 * knight.mesh.bbox_diagonal
    saved = load_scene(tmp_path / "saved.toml")
    back = Session(saved, method=ARAP)
    assert np.array_equal(back.roi, ref.roi)
    assert [(g.name, g.ids.tolist()) for g in back.groups] == [(g.name, g.ids.tolist()) for g in ref.groups]
    rep = json.loads((tmp_path / "out" / "report.json").read_text())
    assert rep["roi"]["vertices"] == ref.roi.size


def test_script_errors_name_the_action(knight, tmp_path):
    head0 = int(knight.groups[0].ids[0])
    cases = [
        ('do = "add_group"\nids = [%d]' % head0, "#1 \\(do = \"add_group\"\\): .*vertex %d is already in group 'head'" % head0),
        ('do = "add_vertices"\ngroup = "hed"\nids = [1]', "unknown group 'hed' \\(did you mean 'head'\\?\\)"),
        ('do = "add_vertices"\ngroup = "head"\nids = [9999]', "out of range"),
        ('do = "paint_roi"\nbrush = { radius = -1, center = 0 }', "radius must be a finite number > 0"),
        ('do = "grow_group"\ngroup = "head"\nring = 2', "unknown key 'ring' .*rings"),
    ]
    for k, (body, match) in enumerate(cases):
        p = tmp_path / f"bad{k}.toml"
        p.write_text("[[action]]\n" + body + "\n")
        r = _cli(str(shipped_scene("knight")), "--script", str(p), cwd=tmp_path)
        assert r.returncode == 2, (body, r.stderr)
        assert f"bad{k}.toml" in r.stderr and "Traceback" not in r.stderr
        import re
        assert re.search(match, r.stderr), (match, r.stderr)


# ------------------------------------------------------------ picking
def test_pick_maps_to_the_vertex():
    F = np.array([[0, 1, 2], [2, 1, 3], [3, 1, 4]])
    dyn = np.array([10, 11, 12, 13, 14])  # a split's ROI part: local → mesh ids
    surfaces = {"mesh": (dyn, F), "mesh (fixed part)": (None, F)}
    clouds = {"handle 0: head": np.array([40, 41, 42])}

    def pick(name, **data):
        return SimpleNamespace(is_hit=True, structure_name=name, structure_data=data)

    assert vertex_of_pick(pick("mesh", element_type="vertex", index=3), surfaces) == 13
    assert vertex_of_pick(pick("mesh (fixed part)", element_type="vertex", index=3), surfaces) == 3
    # a face pick: the corner of the largest barycentric coordinate
    for bary, corner in (([0.6, 0.3, 0.1], 3), ([0.1, 0.8, 0.1], 1), ([0.2, 0.2, 0.6], 4)):
        assert vertex_of_pick(pick("mesh", element_type="face", index=2, bary_coords=np.array(bary)),
                              surfaces) == dyn[corner]
    assert vertex_of_pick(pick("handle 0: head", index=2), surfaces, clouds) == 42
    assert vertex_of_pick(pick("mesh", element_type="edge", index=0), surfaces) is None
    assert vertex_of_pick(pick("other", element_type="vertex", index=0), surfaces) is None
    assert vertex_of_pick(pick("mesh", element_type="vertex", index=99), surfaces) is None
    assert vertex_of_pick(SimpleNamespace(is_hit=False, structure_name="", structure_data={}), surfaces) is None


# ------------------------------------------------------------ frames in the input's format
def _textured_scene(tmp_path):
    src = tmp_path / "model"
    src.mkdir()
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 0.5, 0.3]], float)
    lines = ["mtllib tri.mtl"] + [f"v {x} {y} {z}" for x, y, z in V]
    lines += ["vt 0 0", "vt 1 0", "vt 1 1", "vt 0 1", "vt 0.5 0.5", "usemtl skin"]
    lines += ["f 1/1 2/2 5/5", "f 2/2 3/3 5/5", "f 3/3 4/4 5/5", "f 4/4 1/1 5/5"]
    (src / "tri.obj").write_text("\n".join(lines) + "\n")
    (src / "tri.mtl").write_text("newmtl skin\nKd 1 1 1\nmap_Kd -s 1 1 1 tex/skin.png\n")
    (src / "tex").mkdir()
    (src / "tex" / "skin.png").write_bytes(b"\x89PNG not really")
    scene = src / "scene.toml"
    scene.write_text('[mesh]\npath = "tri.obj"\n[[handle]]\nname = "a"\nselect = { ids = [0, 1, 2, 3] }\n'
                     '[[handle]]\nname = "top"\nselect = { ids = [4] }\ntranslate = [0, 0, 0.1]\n'
                     '[method]\nname = "arap"\niterations = 5\ntol = 0.0\n')
    return scene


def test_script_out_writes_obj_with_its_materials(tmp_path):
    scene = _textured_scene(tmp_path)
    script = tmp_path / "s.toml"
    script.write_text('[[action]]\ndo = "step"\n')
    out = tmp_path / "out"
    out.mkdir()
    (out / "tri.mtl").write_text("the user's own\n")  # never overwritten
    r = _cli(str(scene), "--script", str(script), "--out", str(out), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    frame = out / "frame_0000.obj"
    text = frame.read_text()
    assert "mtllib tri.mtl" in text and "usemtl skin" in text and "\nvt " in text
    assert (out / "tri.mtl").read_text() == "the user's own\n"
    assert (out / "tex" / "skin.png").read_bytes() == b"\x89PNG not really"
    out2 = tmp_path / "out2"
    r = subprocess.run([sys.executable, "-m", "arap_gle", "run", str(scene), "--out", str(out2)],
                       cwd=tmp_path, capture_output=True, text=True, timeout=300,
                       env={**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")})
    assert r.returncode == 0, r.stderr
    assert (out2 / "tri.mtl").read_text() == (scene.parent / "tri.mtl").read_text()
    assert (out2 / "tex" / "skin.png").is_file()


def test_the_docs_editing_script_runs(knight, tmp_path):
    """docs/viewer.md's example of the editing verbs replays on the knight."""
    import re

    from arap_gle.viewer.script import load_script, replay

    text = (REPO / "docs" / "viewer.md").read_text()
    block = next(b for b in re.findall(r"```toml\n(.*?)```", text, re.S) if "paint_roi" in b)
    p = tmp_path / "doc.toml"
    p.write_text(block)
    s = Session(knight, method={"name": "arap", "iterations": 3})
    replay(s, load_script(p), p)
    assert s.group("chest").ids.size > 1 and s.roi is not None
