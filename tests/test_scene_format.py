"""The scene format: predicates, generated meshes, transforms, selections, errors, runner."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from arap_gle.errors import MeshError, SceneError
from arap_gle.scene.where import ALLOWED, Predicate, evaluate_predicate
from arap_gle.mesh import load_mesh
from arap_gle.cli import main as cli_main
from arap_gle.mesh.io import write_ply
from arap_gle.scene.data import default_scene_path
from arap_gle.outpaths import default_output_dir
from arap_gle.scene.runner import resolve_method, run_scene
from arap_gle.scene import load_scene, rotation_matrix
from arap_gle.mesh.shapes import bar, icosphere, uv_sphere
from conftest import SCENES, run_cli, run_command

pytestmark = pytest.mark.usefixtures("fake_methods")

ICO = '[mesh]\ngenerate = "icosphere"\nsubdivisions = 2\n'
FAKE = '[method]\nname = "fake"\n'


def write(tmp_path, text, name="scene.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def scene_file(tmp_path, handles, mesh=ICO, method=FAKE, extra="", name="scene.toml"):
    return write(tmp_path, f"{mesh}\n{handles}\n{method}\n{extra}", name)


def load(tmp_path, handles, **kw):
    return load_scene(scene_file(tmp_path, handles, **kw))


def edges_in_two_faces(F):
    E = np.sort(F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, counts = np.unique(E, axis=0, return_counts=True)
    return bool(np.all(counts == 2))


def signed_volume(V, F):
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6)


# ------------------------------------------------------------------ predicates
V_RAND = np.random.default_rng(0).uniform(-1, 1, size=(200, 3))


@pytest.mark.parametrize("text, expected", [
    ("abs(z) < 0.1", lambda x, y, z: np.abs(z) < 0.1),
    ("-0.5 < x <= 0.5", lambda x, y, z: (-0.5 < x) & (x <= 0.5)),
    ("x > 0 and not y > 0 or z == 0", lambda x, y, z: ((x > 0) & ~(y > 0)) | (z == 0)),
    ("sqrt(x**2 + y**2) < 0.7", lambda x, y, z: np.hypot(x, y) < 0.7),
    ("min(x, y, z) > -0.2", lambda x, y, z: np.minimum(np.minimum(x, y), z) > -0.2),
    ("max(x, -y) < 0.3 * 2 / 3 - -0.1", lambda x, y, z: np.maximum(x, -y) < 0.3 * 2 / 3 + 0.1),
    ("x > max(x) - 0.25", lambda x, y, z: x > x.max() - 0.25),
    ("x != x + 1", lambda x, y, z: np.ones_like(x, bool)),
    ("1 > 2", lambda x, y, z: np.zeros_like(x, bool)),
    ("+x >= 1e-1", lambda x, y, z: x >= 0.1),
])
def test_predicate_evaluates_vectorised(text, expected):
    got = evaluate_predicate(text, V_RAND)
    assert got.dtype == bool and got.shape == (200,)
    np.testing.assert_array_equal(got, expected(*V_RAND.T))


@pytest.mark.parametrize("text, part", [
    ("os.system(1)", "'os.system' is not allowed"),
    ("__import__('os').system('ls') == 0", "not allowed"),
    ("x.real > 0", "'x.real' is not allowed"),
    ("x[0] > 0", "'x[0]' is not allowed"),
    ("(lambda: 1)() > 0", "'lambda: 1' is not allowed"),
    ("'a' < x", "''a'' is not allowed"),
    ("foo < 1", "'foo' is not allowed"),
    ("pow(x, 2) < 1", "'pow' is not allowed"),
    ("x if y > 0 else z", "not allowed"),
    ("x > 0 and open", "'open' is not allowed"),
    ("x % 2 == 0", "'%' is not allowed"),
    ("x > 0 & (y > 0)", "use 'and'"),
    ("x in [1, 2]", "'in' is not allowed"),
    ("abs(x=1) > 0", "keyword arguments"),
    ("abs(x, y) > 0", "takes one argument"),
    ("True", "'True' is not allowed"),
    ("abs > 0", "is a function"),
])
def test_predicate_rejects_other_constructs(text, part):
    with pytest.raises(SceneError) as e:
        Predicate(text)
    msg = str(e.value)
    assert part in msg
    assert f'where = "{text}"' in msg


def test_predicate_error_lists_what_is_allowed():
    with pytest.raises(SceneError, match="allowed: x, y, z, numbers"):
        Predicate("os.system(1)")
    assert "abs min max sqrt" in ALLOWED


@pytest.mark.parametrize("text", ["x + 1", "abs(z)", "3", "min(x, y)"])
def test_predicate_must_be_boolean(text):
    with pytest.raises(SceneError, match="not a true/false condition"):
        Predicate(text)


@pytest.mark.parametrize("text, part", [
    ("(x > 0) * 2 > 1", "arithmetic needs a number"),
    ("not x", "'not' needs a boolean"),
    ("x and y", "'and' needs a boolean"),
    ("abs(x > 0) > 0", "'abs' needs a number"),
    ("x >", "syntax error"),
    ("x = 1", "use '=='"),
    ("", "empty predicate"),
])
def test_predicate_type_and_syntax_errors(text, part):
    with pytest.raises(SceneError, match=part.replace("(", r"\(")):
        Predicate(text)


# ---------------------------------------------------------------- generated meshes
@pytest.mark.parametrize("s, n", [(0, 12), (2, 162), (3, 642)])
def test_icosphere_counts_and_closed(s, n):
    m = icosphere(s, radius=2.0)
    assert m.n == n and edges_in_two_faces(m.F) and m.n_components == 1
    np.testing.assert_allclose(np.linalg.norm(m.V, axis=1), 2.0)
    assert signed_volume(m.V, m.F) > 0


@pytest.mark.parametrize("rows, cols", [(2, 3), (21, 32), (8, 13)])
def test_uv_sphere_structure(rows, cols):
    m = uv_sphere(rows, cols, radius=1.5)
    assert m.n == 2 + (rows - 1) * cols and m.m == 2 * (rows - 1) * cols
    assert edges_in_two_faces(m.F) and m.n_components == 1
    np.testing.assert_allclose(m.V[0], [0, 0, 1.5])
    np.testing.assert_allclose(m.V[-1], [0, 0, -1.5])
    np.testing.assert_allclose(np.linalg.norm(m.V, axis=1), 1.5)
    assert len(np.unique(np.round(m.V, 9), axis=0)) == m.n  # no duplicated vertices
    z = np.unique(np.round(m.V[1:-1, 2], 9))
    assert z.size == rows - 1  # the rings
    assert signed_volume(m.V, m.F) > 0  # outward orientation


def test_uv_sphere_default_matches_icosphere_count():
    assert uv_sphere().n == icosphere(3).n == 642


@pytest.mark.parametrize("size, div", [((4, 1, 1), (40, 10, 10)), ((4, 1, 1), (48, 12, 12)),
                                       ((1, 2, 3), (1, 2, 3))])
def test_bar_structure(size, div):
    m = bar(size, div)
    nx, ny, nz = div
    assert m.n == (nx + 1) * (ny + 1) * (nz + 1) - (nx - 1) * (ny - 1) * (nz - 1)
    assert edges_in_two_faces(m.F) and m.n_components == 1
    assert len(np.unique(np.round(m.V, 9), axis=0)) == m.n
    np.testing.assert_allclose(m.V.max(axis=0), np.array(size) / 2)
    np.testing.assert_allclose(m.V.min(axis=0), -np.array(size) / 2)
    assert math.isclose(signed_volume(m.V, m.F), float(np.prod(size)), rel_tol=1e-12)


def test_shipped_bars_have_a_few_thousand_vertices():
    for name in ("bar_twist", "bar_bend"):
        m = load_scene(SCENES / f"{name}.toml").mesh
        assert 2000 <= m.n <= 3000
        ext = m.V.max(axis=0) - m.V.min(axis=0)
        assert np.argmax(ext) == 0  # long axis along x


@pytest.mark.parametrize("call", [lambda: icosphere(-1), lambda: uv_sphere(1, 8),
                                  lambda: uv_sphere(4, 2), lambda: bar((4, 1), (4, 1, 1)),
                                  lambda: bar((4, 1, 1), (0, 1, 1)), lambda: icosphere(2, 0.0)])
def test_generators_reject_bad_parameters(call):
    with pytest.raises(MeshError):
        call()


# ------------------------------------------------------------------- transforms
def test_transform_order_scale_rotate_translate_about_center(tmp_path):
    s = load(tmp_path, '''
[[handle]]
name = "a"
select = { ids = [0, 5, 17] }
scale = [2.0, 1.0, 3.0]
rotate = { axis = [0, 0, 1], degrees = 90, center = [1.0, 0.0, 0.0] }
translate = [0.0, 0.0, 1.0]
''')
    P = s.mesh.V[[0, 5, 17]]
    c = np.array([1.0, 0.0, 0.0])
    R = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # 90° about z, by hand
    S = np.diag([2.0, 1.0, 3.0])
    expected = (P - c) @ S.T @ R.T + c + [0, 0, 1]
    # written out for the first point: scale, then rotate, then translate
    q = P[0] - c
    q = np.array([2 * q[0], q[1], 3 * q[2]])
    q = np.array([-q[1], q[0], q[2]]) + c + [0, 0, 1]
    np.testing.assert_allclose(expected[0], q, atol=1e-14)
    np.testing.assert_allclose(s.targets(1.0), expected, atol=1e-14)
    # half way: 45°, scale halfway to (2, 1, 3), half the translation
    R45 = rotation_matrix([0, 0, 1], 45)
    S2 = np.diag([1.5, 1.0, 2.0])
    np.testing.assert_allclose(s.targets(0.5), (P - c) @ S2.T @ R45.T + c + [0, 0, 0.5], atol=1e-14)
    np.testing.assert_allclose(s.targets(0.0), P, atol=1e-15)


def test_centroid_is_the_default_center_and_stays_put(tmp_path):
    s = load(tmp_path, '''
[[handle]]
name = "a"
select = { where = "z > 0.5" }
rotate = { axis = [1, 1, 0], degrees = 70 }
scale = 0.5
''')
    g = s.groups[0]
    np.testing.assert_allclose(g.center, s.mesh.V[g.ids].mean(axis=0))
    np.testing.assert_allclose(s.targets(1.0).mean(axis=0), g.center, atol=1e-14)
    d0 = np.linalg.norm(s.mesh.V[g.ids] - g.center, axis=1)
    np.testing.assert_allclose(np.linalg.norm(s.targets(1.0) - g.center, axis=1), 0.5 * d0)


def test_center_outside_rotate_table_and_conflicts(tmp_path):
    s = load(tmp_path, '[[handle]]\nselect = { ids = [3] }\nscale = [0.5, 0.5, 1]\ncenter = [0, 0, 0]\n')
    np.testing.assert_allclose(s.targets(1.0)[0], s.mesh.V[3] * [0.5, 0.5, 1])
    with pytest.raises(SceneError, match="a group has one center"):
        load(tmp_path, '[[handle]]\nselect = { ids = [3] }\ncenter = [0, 0, 0]\n'
                       'rotate = { axis = [0, 0, 1], degrees = 5, center = "centroid" }\n')


def test_keyframes_piecewise_linear_from_identity_and_hold(tmp_path):
    s = load(tmp_path, '''
[[handle]]
name = "k"
select = { ids = [7] }
[[handle.key]]
t = 0.25
translate = [1.0, 0.0, 0.0]
[[handle.key]]
t = 0.75
translate = [1.0, 2.0, 0.0]
''')
    p = s.mesh.V[7]
    for t, d in [(0.0, [0, 0, 0]), (0.125, [0.5, 0, 0]), (0.25, [1, 0, 0]), (0.5, [1, 1, 0]),
                 (0.75, [1, 2, 0]), (0.9, [1, 2, 0]), (1.0, [1, 2, 0])]:
        np.testing.assert_allclose(s.targets(t)[0], p + d, atol=1e-15, err_msg=f"t = {t}")


def test_keyframe_at_zero_is_used_as_is(tmp_path):
    s = load(tmp_path, '[[handle]]\nselect = { ids = [7] }\n'
                       '[[handle.key]]\nt = 0.0\ntranslate = [0, 0, 1]\n'
                       '[[handle.key]]\nt = 1.0\ntranslate = [0, 0, 3]\n')
    p = s.mesh.V[7]
    np.testing.assert_allclose(s.targets(0.0)[0], p + [0, 0, 1])
    np.testing.assert_allclose(s.targets(0.5)[0], p + [0, 0, 2])


def test_rotation_keys_interpolate_the_angle(tmp_path):
    s = load(tmp_path, '''
[[handle]]
select = { ids = [0, 1, 2] }
center = [0, 0, 0]
[[handle.key]]
t = 0.5
rotate = { axis = [0, 0, 1], degrees = 180 }
[[handle.key]]
t = 1.0
rotate = { axis = [0, 0, 1], degrees = 360 }
''')
    P = s.mesh.V[[0, 1, 2]]
    for t, deg in [(0.25, 90), (0.5, 180), (0.75, 270), (1.0, 360)]:
        np.testing.assert_allclose(s.targets(t), P @ rotation_matrix([0, 0, 1], deg).T, atol=1e-14)
    # a transform without keys: identity at t = 0 to itself at t = 1, linear in the angle
    s = load(tmp_path, '[[handle]]\nselect = { ids = [0] }\ncenter = [0, 0, 0]\n'
                       'rotate = { axis = [1, 0, 0], degrees = 270 }\n')
    np.testing.assert_allclose(s.targets(1 / 3)[0], rotation_matrix([1, 0, 0], 90) @ s.mesh.V[0],
                               atol=1e-14)


def test_rotation_keys_with_different_axes_slerp(tmp_path):
    s = load(tmp_path, '''
[[handle]]
select = { ids = [0, 1, 2, 3] }
center = [0, 0, 0]
[[handle.key]]
t = 0.5
rotate = { axis = [0, 0, 1], degrees = 90 }
[[handle.key]]
t = 1.0
rotate = { axis = [1, 0, 0], degrees = 90 }
''')
    P = s.mesh.V[[0, 1, 2, 3]]
    np.testing.assert_allclose(s.targets(1.0), P @ rotation_matrix([1, 0, 0], 90).T, atol=1e-12)
    T = s.groups[0].transform(0.75)[:3, :3]
    np.testing.assert_allclose(T @ T.T, np.eye(3), atol=1e-12)  # still a rotation
    assert np.linalg.det(T) > 0


def test_matrix_transform_interpolates_from_identity(tmp_path):
    M = [[0.0, -1.0, 0.0, 1.0], [1.0, 0.0, 0.0, 2.0], [0.0, 0.0, 2.0, 3.0], [0.0, 0.0, 0.0, 1.0]]
    s = load(tmp_path, f'[[handle]]\nselect = {{ ids = [4, 9] }}\nmatrix = {M}\n')
    P = s.mesh.V[[4, 9]]
    A = np.array(M)
    np.testing.assert_allclose(s.targets(1.0), P @ A[:3, :3].T + A[:3, 3])
    H = 0.5 * (np.eye(4) + A)
    np.testing.assert_allclose(s.targets(0.5), P @ H[:3, :3].T + H[:3, 3])


def test_group_without_transform_stays_fixed(tmp_path):
    s = load(tmp_path, '[[handle]]\nname = "fixed"\nselect = { ids = [1, 2] }\n'
                       '[[handle]]\nname = "moving"\nselect = { ids = [3] }\ntranslate = [1, 0, 0]\n')
    assert not s.groups[0].moving and s.groups[1].moving
    for t in (0.0, 0.3, 1.0):
        np.testing.assert_array_equal(s.targets(t)[:2], s.mesh.V[[1, 2]])
    np.testing.assert_array_equal(s.handles(), [1, 2, 3])
    np.testing.assert_array_equal(s.group_of, [0, 0, 1])
    assert s.frame_times(1) == [1.0] and s.frame_times(3) == [0.0, 0.5, 1.0]


# ------------------------------------------------------------------- selections
def test_select_ids_keeps_order(tmp_path):
    s = load(tmp_path, '[[handle]]\nselect = { ids = [9, 2, 40] }\n')
    np.testing.assert_array_equal(s.groups[0].ids, [9, 2, 40])


def test_select_dmat(tmp_path):
    n = icosphere(2).n
    vals = -np.ones(n, int)
    vals[[3, 8, 100]] = 1
    vals[[5, 6]] = 0
    (tmp_path / "sel.dmat").write_text(f"1 {n}\n" + "\n".join(map(str, vals)) + "\n")
    s = load(tmp_path, '[[handle]]\nname = "one"\nselect = { dmat = "sel.dmat", group = 1 }\n'
                       '[[handle]]\nname = "zero"\nselect = { dmat = "sel.dmat", group = 0 }\n')
    np.testing.assert_array_equal(s.groups[0].ids, [3, 8, 100])
    np.testing.assert_array_equal(s.groups[1].ids, [5, 6])
    assert (tmp_path / "sel.dmat").resolve() in s.input_paths


def test_select_dmat_matches_libigl_reader():
    import igl

    s = load_scene(SCENES / "knight.toml")
    sel = igl.readDMAT(str(SCENES / "meshes" / "decimated-knight-selection.dmat")).ravel()
    for g, grp in enumerate(s.groups):
        np.testing.assert_array_equal(grp.ids, np.flatnonzero(sel == g))


def test_select_where(tmp_path):
    s = load(tmp_path, '[[handle]]\nselect = { where = "abs(z) < 0.3 and x > 0" }\n')
    V = s.mesh.V
    np.testing.assert_array_equal(s.groups[0].ids, np.flatnonzero((np.abs(V[:, 2]) < 0.3) & (V[:, 0] > 0)))


def test_select_nearest(tmp_path):
    s = load(tmp_path, '[[handle]]\nselect = { nearest = [0.3, 0.2, 1.0], count = 5 }\n'
                       '[[handle]]\nselect = { nearest = [0, 0, -1] }\n')
    V = s.mesh.V
    d = np.linalg.norm(V - [0.3, 0.2, 1.0], axis=1)
    np.testing.assert_array_equal(s.groups[0].ids, np.sort(np.argsort(d)[:5]))
    assert s.groups[1].ids.tolist() == [int(np.argmin(np.linalg.norm(V - [0, 0, -1], axis=1)))]


def test_select_box(tmp_path):
    s = load(tmp_path, '[[handle]]\nselect = { box = [[-0.5, -0.5, 0.2], [0.5, 1.0, 2.0]] }\n')
    V = s.mesh.V
    inside = np.all((V >= [-0.5, -0.5, 0.2]) & (V <= [0.5, 1.0, 2.0]), axis=1)
    np.testing.assert_array_equal(s.groups[0].ids, np.flatnonzero(inside))


# ------------------------------------------------------------------------ errors
def error_of(tmp_path, text, name="scene.toml"):
    p = write(tmp_path, text, name)
    with pytest.raises(SceneError) as e:
        load_scene(p)
    msg = str(e.value)
    assert msg.startswith(str(p)), msg  # every error names the file first
    return msg


H1 = '[[handle]]\nname = "a"\nselect = { ids = [0] }\n'


UNKNOWN_KEYS = [
    (ICO + H1 + FAKE + "[frame]\ncount = 2\n",
     ["unknown key 'frame'", "did you mean 'frames'?"]),
    ('[mesh]\ngenerate = "icosphere"\nsubdivision = 2\n' + H1 + FAKE,
     ["[mesh]", "unknown key 'subdivision'", "did you mean 'subdivisions'?"]),
    ('[mesh]\npth = "x.off"\n' + H1 + FAKE, ["[mesh]", "unknown key 'pth'", "'path'"]),
    ('[mesh]\ngenerate = "icosfere"\n' + H1 + FAKE, ["did you mean 'icosphere'?"]),
    (ICO + '[[handle]]\nname = "arm"\nselect = { ids = [0] }\ntranlate = [1, 0, 0]\n' + FAKE,
     ["[[handle]] 'arm' (#1)", "unknown key 'tranlate'", "did you mean 'translate'?"]),
    (ICO + H1 + '[[handle]]\nname = "b"\nselect = { wher = "x > 0" }\n' + FAKE,
     ["[[handle]] 'b' (#2): select", "unknown key 'wher'", "did you mean 'where'?"]),
    (ICO + '[[handle]]\nname = "r"\nselect = { ids = [0] }\n'
     'rotate = { axis = [0, 0, 1], degree = 3 }\n' + FAKE,
     ["[[handle]] 'r' (#1): rotate", "unknown key 'degree'", "did you mean 'degrees'?"]),
    (ICO + H1 + '[method]\nname = "fake"\ngama = 1.0\n',
     ["[method]", "unknown key 'gama'", "did you mean 'gamma'?"]),
    (ICO + H1 + '[method]\nname = "fak"\n', ["[method]", "unknown method", "did you mean 'fake'?"]),
    (ICO + '[[handle]]\nselect = { ids = [0] }\n[[handle.key]]\nt = 0.5\ntransalte = [1, 0, 0]\n' + FAKE,
     ["[[handle]] #1: [[handle.key]] #1", "did you mean 'translate'?"]),
    (ICO + H1 + FAKE + '[view]\neye = [1, 2, 3]\ntraget = [0, 0, 0]\n', ["[view]", "'target'"]),
]


@pytest.mark.parametrize("text, parts", UNKNOWN_KEYS, ids=[f"case{i}" for i in range(len(UNKNOWN_KEYS))])
def test_unknown_keys_name_table_and_suggest(tmp_path, text, parts):
    msg = error_of(tmp_path, text)
    for part in parts:
        assert part in msg, msg


def test_bad_predicate_names_handle_and_part(tmp_path):
    msg = error_of(tmp_path, ICO + H1 + '[[handle]]\nname = "arm"\nselect = { where = "os.system(1)" }\n' + FAKE)
    assert "scene.toml: [[handle]] 'arm' (#2): select" in msg
    assert "'os.system' is not allowed; allowed:" in msg
    msg = error_of(tmp_path, ICO + '[[handle]]\nselect = { where = "x + 1" }\n' + FAKE)
    assert "not a true/false condition" in msg


def test_overlapping_groups_name_vertex_and_both_groups(tmp_path):
    msg = error_of(tmp_path, ICO + '[[handle]]\nname = "left"\nselect = { ids = [4, 5, 6] }\n'
                                   '[[handle]]\nname = "right"\nselect = { ids = [7, 6] }\n' + FAKE)
    assert "vertex 6 is in two handle groups" in msg
    assert "'left' (#1)" in msg and "'right' (#2)" in msg


def test_missing_mesh_names_resolved_path(tmp_path):
    msg = error_of(tmp_path, '[mesh]\npath = "meshes/nothere.off"\n' + H1 + FAKE)
    assert "[mesh]" in msg and str((tmp_path / "meshes" / "nothere.off").resolve()) in msg


def test_missing_dmat_names_resolved_path(tmp_path):
    msg = error_of(tmp_path, ICO + '[[handle]]\nselect = { dmat = "no.dmat", group = 0 }\n' + FAKE)
    assert str((tmp_path / "no.dmat").resolve()) in msg


@pytest.mark.parametrize("select", ['{ where = "z > 5" }', '{ box = [[5, 5, 5], [6, 6, 6]] }'])
def test_empty_selection(tmp_path, select):
    msg = error_of(tmp_path, ICO + f'[[handle]]\nname = "e"\nselect = {select}\n' + FAKE)
    assert "[[handle]] 'e' (#1): select" in msg and "empty selection" in msg


def test_empty_dmat_group(tmp_path):
    n = icosphere(2).n
    (tmp_path / "s.dmat").write_text(f"1 {n}\n" + "0\n" * n)
    msg = error_of(tmp_path, ICO + '[[handle]]\nselect = { dmat = "s.dmat", group = 3 }\n' + FAKE)
    assert "empty selection" in msg and "values present: 0" in msg


def test_toml_syntax_error_gives_line(tmp_path):
    msg = error_of(tmp_path, ICO + '[[handle]]\nname = "a"\nselect = { ids = [0 }\n' + FAKE)
    assert "TOML syntax error" in msg and "line 6" in msg


OTHER_ERRORS = [
    (ICO + FAKE, "no [[handle]] tables"),
    ('[mesh]\npath = "a.off"\ngenerate = "bar"\n' + H1 + FAKE, "exactly one of path"),
    (ICO + '[[handle]]\nselect = { ids = [0, 999] }\n' + FAKE, "out of range"),
    (ICO + '[[handle]]\nselect = { ids = [1, 1] }\n' + FAKE, "listed more than once"),
    (ICO + '[[handle]]\nselect = { ids = [1], where = "x > 0" }\n' + FAKE, "not 'ids' and 'where'"),
    (ICO + '[[handle]]\nselect = { nearest = [0, 0] }\n' + FAKE, "three numbers"),
    (ICO + '[[handle]]\nselect = { ids = [1] }\ntranslate = [1, 0, "a"]\n' + FAKE, "translate must be three numbers"),
    (ICO + '[[handle]]\nselect = { ids = [1] }\ntranslate = [1, 0, 0]\n[[handle.key]]\nt = 1\n' + FAKE, "not both"),
    (ICO + '[[handle]]\nselect = { ids = [1] }\n[[handle.key]]\nt = 0.5\n[[handle.key]]\nt = 0.5\n' + FAKE,
     "increasing t"),
    (ICO + '[[handle]]\nselect = { ids = [1] }\n[[handle.key]]\nt = 1.5\n' + FAKE, "t must be in [0, 1]"),
    (ICO + '[[handle]]\nselect = { ids = [1] }\nrotate = { axis = [0, 0, 0], degrees = 3 }\n' + FAKE,
     "axis must not be"),
    (ICO + '[[handle]]\nselect = { ids = [1] }\nmatrix = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [1, 0, 0, 1]]\n' + FAKE,
     "last row"),
    (ICO + '[[handle]]\nselect = { ids = [1] }\nmatrix = [[1, 0, 0, 0]]\ntranslate = [1, 0, 0]\n' + FAKE,
     "not matrix and translate"),
    (ICO + '[[handle]]\nselect = { ids = [1] }\ncenter = "centriod"\nscale = 2\n' + FAKE, "did you mean 'centroid'?"),
    (ICO + '[[handle]]\nname = "a"\nselect = { ids = [1] }\n[[handle]]\nname = "a"\nselect = { ids = [2] }\n' + FAKE,
     "already used"),
    (ICO + '[handle]\nselect = { ids = [1] }\n' + FAKE, "write [[handle]]"),
    (ICO + H1 + FAKE + "[frames]\ncount = 0\n", "count must be between 1"),
    (ICO + H1 + FAKE + "[frames]\ncount = 2.5\n", "count must be an integer"),
]


@pytest.mark.parametrize("body, part", OTHER_ERRORS, ids=[f"case{i}" for i in range(len(OTHER_ERRORS))])
def test_other_scene_errors(tmp_path, body, part):
    assert part in error_of(tmp_path, body)


def test_dmat_row_count_must_match(tmp_path):
    (tmp_path / "s.dmat").write_text("1 3\n0\n0\n0\n")
    assert "has 3 rows but the mesh has 162" in error_of(
        tmp_path, ICO + '[[handle]]\nselect = { dmat = "s.dmat", group = 0 }\n' + FAKE)


def test_missing_scene_file(tmp_path):
    with pytest.raises(SceneError, match="no such scene file"):
        load_scene(tmp_path / "none.toml")


# ------------------------------------------------------------------------ CLI
CLI_ERRORS = {
    "bad_key": (ICO + H1 + '[method]\nname = "arap"\n[frames]\ncont = 2\n', "did you mean 'count'?"),
    "bad_predicate": (ICO + '[[handle]]\nselect = { where = "os.system(1)" }\n', "'os.system' is not allowed"),
    "overlap": (ICO + H1 + '[[handle]]\nname = "b"\nselect = { ids = [0] }\n', "vertex 0 is in two handle groups"),
    "missing_mesh": ('[mesh]\npath = "gone.off"\n' + H1, "gone.off"),
    "empty_selection": (ICO + '[[handle]]\nselect = { where = "x > 9" }\n', "empty selection"),
    "toml_syntax": (ICO + '[[handle\nname = "a"\n', "line 4"),
}


@pytest.mark.parametrize("case", sorted(CLI_ERRORS))
def test_cli_reports_scene_errors_without_traceback(tmp_path, case):
    text, part = CLI_ERRORS[case]
    p = write(tmp_path, text, f"{case}.toml")
    r = run_cli(str(p), "--out", str(tmp_path / "out"))
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    assert r.stderr.startswith("arap-gle: error: ") and part in r.stderr, r.stderr
    assert str(p) in r.stderr
    assert not (tmp_path / "out").exists()


def test_cli_run_in_process_default_out_and_progress(tmp_path, capsys):
    p = scene_file(tmp_path, '[[handle]]\nselect = { ids = [2] }\ntranslate = [0, 0, 1]\n',
                   extra="[frames]\ncount = 2\n", name="walk.toml")
    assert cli_main(["run", str(p)]) == 0
    out = tmp_path / "walk_out"
    assert sorted(x.name for x in out.iterdir()) == [".arap-gle.json", "frame_0000.ply", "frame_0001.ply",
                                                    "report.json"]
    err = capsys.readouterr().err
    assert "frame 1/2" in err and "frame 2/2" in err and "iterations" in err and "residual" in err
    # and an error: exit code 2, message, no traceback
    assert cli_main(["run", str(tmp_path / "none.toml")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("arap-gle: error: ") and "no such scene file" in err


def test_default_scene_is_the_knight():
    """The default scene ships inside the package and is the repository's knight, byte for byte."""
    p = default_scene_path()
    assert p.is_file() and p.name == "knight.toml"
    assert p.read_bytes() == (SCENES / "knight.toml").read_bytes()


# ------------------------------------------------------------------------ runner
MOVE = ('[[handle]]\nname = "fixed"\nselect = { nearest = [0, 0, -1] }\n'
        '[[handle]]\nname = "top"\nselect = { where = "z > 0.9" }\ntranslate = [0, 0, 1]\n'
        'rotate = { axis = [0, 0, 1], degrees = 30 }\n')


def test_report_json_fields_and_ply_frames(tmp_path):
    p = scene_file(tmp_path, MOVE, method='[method]\nname = "fake"\nalpha = 2.5\n',
                   extra="[frames]\ncount = 4\n")
    out = tmp_path / "out"
    run = run_scene(p, frames=3, out=out, progress=False)
    rep = json.loads((out / "report.json").read_text())
    assert rep == run.report
    assert rep["scene"] == str(p)
    assert rep["mesh"] == {**rep["mesh"], "name": "icosphere(2)", "vertices": 162, "faces": 320}
    assert rep["method"]["name"] == "fake"
    assert rep["method"]["parameters"] == {"name": "fake", "gamma": 0.0, "alpha": 2.5}
    assert [h["name"] for h in rep["handles"]] == ["fixed", "top"]
    assert len(rep["frames"]) == 3 and rep["frame_count"] == 3
    for k, fr in enumerate(rep["frames"]):
        assert fr["t"] == [0.0, 0.5, 1.0][k]
        for key in ("iterations", "energies", "handle_residual", "converged", "reason", "seconds"):
            assert key in fr
        assert isinstance(fr["energies"], list) and fr["file"] == f"frame_{k:04d}.ply"
        m = load_mesh(out / fr["file"])  # same vertex order as the input
        np.testing.assert_array_equal(m.V, run.frames_U[k])
        np.testing.assert_array_equal(m.F, run.scene.mesh.F)
    np.testing.assert_allclose(run.frames_U[-1][run.scene.handles()], run.scene.targets(1.0))


def test_frames_are_warm_started(tmp_path, fake_methods):
    p = scene_file(tmp_path, MOVE)
    run = run_scene(p, frames=4, progress=False)
    inits = fake_methods.last.inits
    assert len(inits) == 4 and inits[0] is None  # frame 0 from the rest pose
    for k in range(1, 4):
        np.testing.assert_array_equal(inits[k], run.frames_U[k - 1])
    s = run.scene
    for k, t in enumerate(s.frame_times(4)):
        np.testing.assert_allclose(run.frames_U[k][s.handles()], s.targets(t))


def test_method_override_keeps_accepted_parameters(tmp_path):
    p = scene_file(tmp_path, MOVE, method='[method]\nname = "fake"\ngamma = 0.25\nalpha = 3.0\n')
    s = load_scene(p)
    assert resolve_method(s, "fake-linear") == ({"name": "fake-linear", "gamma": 0.25}, ["alpha"])
    assert resolve_method(s, None) == (s.method, [])
    run = run_scene(s, method="fake-linear", progress=False)
    m = run.report["method"]
    assert m["name"] == "fake-linear" and m["overridden"] and m["scene_method"] == "fake"
    assert m["parameters"] == {"name": "fake-linear", "gamma": 0.25} and m["dropped"] == ["alpha"]
    with pytest.raises(SceneError, match="did you mean 'fake'"):
        run_scene(s, method="fakee", progress=False)


def test_output_never_over_input(tmp_path):
    p = scene_file(tmp_path, MOVE)
    with pytest.raises(SceneError, match="refusing to write the output into the scene file's own directory"):
        run_scene(p, out=tmp_path, progress=False)
    assert default_output_dir(load_scene(p)) == tmp_path / "scene_out"
    # a mesh that sits where a frame would be written
    d = tmp_path / "data"
    d.mkdir()
    ico = icosphere(2)
    write_ply(d / "frame_0000.ply", ico.V, ico.F)
    before = (d / "frame_0000.ply").read_bytes()
    sub = tmp_path / "sub"
    sub.mkdir()
    q = scene_file(sub, MOVE, mesh='[mesh]\npath = "../data/frame_0000.ply"\n')
    with pytest.raises(SceneError, match="would overwrite an input file"):
        run_scene(q, out=d, progress=False)
    assert (d / "frame_0000.ply").read_bytes() == before
    # an output path that is an existing file
    with pytest.raises(SceneError, match="not a directory"):
        run_scene(p, out=d / "frame_0000.ply", progress=False)
    with pytest.raises(SceneError, match="frames must be"):
        run_scene(p, frames=0, progress=False)


def test_stale_frames_of_a_longer_run_are_removed(tmp_path):
    p = scene_file(tmp_path, MOVE)
    out = tmp_path / "o"
    run_scene(p, frames=3, out=out, progress=False)
    (out / "notes.txt").write_text("mine")
    (out / "frame_0001.png").write_bytes(b"old picture")
    run_scene(p, frames=2, out=out, progress=False)
    assert sorted(x.name for x in out.iterdir()) == [".arap-gle.json", "frame_0000.ply", "frame_0001.ply",
                                                    "notes.txt", "report.json"]


def test_files_arap_gle_did_not_write_are_never_overwritten(tmp_path):
    p = scene_file(tmp_path, MOVE)
    for name, content in (("report.json", '{"mine": true}\n'), ("frame_0000.ply", "my mesh")):
        out = tmp_path / f"user_{name}"
        out.mkdir()
        (out / name).write_text(content)
        with pytest.raises(SceneError, match=f"refusing to overwrite .*{name}.*did not write"):
            run_scene(p, frames=2, out=out, progress=False)
        assert (out / name).read_text() == content and len(list(out.iterdir())) == 1
    # a folder of the user's without such names is fine, and then it is ours
    out = tmp_path / "mixed"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    run = run_scene(p, frames=2, out=out, progress=False)
    assert run.report["generator"] == "arap-gle"
    run_scene(p, frames=1, out=out, progress=False)  # rewrites its own report and frames
    assert sorted(x.name for x in out.iterdir()) == [".arap-gle.json", "frame_0000.ply", "notes.txt",
                                                    "report.json"]


def test_screenshot_png_of_the_view_size(tmp_path):
    import matplotlib.image as mpimg

    p = scene_file(tmp_path, MOVE, extra='[view]\neye = [3, -4, 2]\ntarget = [0, 0, 0.3]\nup = "z"\n'
                                          'width = 320\nheight = 240\n')
    out = tmp_path / "shots"
    run = run_scene(p, frames=2, out=out, screenshot=True, progress=False)
    for k in range(2):
        png = out / f"frame_{k:04d}.png"
        assert png.stat().st_size > 1000
        img = mpimg.imread(png)
        assert img.shape[:2] == (240, 320)
        assert img[..., :3].std() > 0.01  # not a blank image
        assert run.report["frames"][k]["screenshot"] == png.name
    with pytest.raises(SceneError, match="screenshots need an output directory"):
        run_scene(p, screenshot=True, progress=False)


def test_cli_runs_a_shipped_scene(tmp_path):
    r = run_cli(str(SCENES / "paper_fig1.toml"), "--out", str(tmp_path / "o"))
    assert r.returncode == 0, r.stderr
    assert "frame 1/1" in r.stderr
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    assert rep["method"]["name"] == "naive-laplacian" and rep["mesh"]["vertices"] == 642
    r = run_cli(str(SCENES / "paper_fig1.toml"), "--out", str(tmp_path / "o"), "--method", "arapp")
    assert r.returncode == 2 and "did you mean 'arap'" in r.stderr and "Traceback" not in r.stderr


# ------------------------------------------------------- bad input: dmat, transforms, where
BAD_DMAT = {
    "not a number": (b"1 162\n" + b"0\n" * 100 + b"zero\n" + b"0\n" * 61, "value #100 ('zero') is not a number"),
    "wrong count": (b"1 162\n" + b"0\n" * 161, "header says 1x162 = 162 values, found 161"),
    "negative size": (b"1 -162\n0\n", "the header says 1 x -162: sizes must not be negative"),
    "header": (b"one column\n0\n", "the header 'one column' is not two whole numbers"),
    "empty": (b"", "no 'cols rows' header"),
    "binary libigl": (b"0 0\n1 162\n" + np.zeros(162).tobytes(), "binary .dmat files are not supported"),
    "binary garbage": (b"1 162\n" + bytes(range(128, 256)) * 4, "not a text .dmat file"),
    "infinite": (b"1 162\n" + b"0\n" * 7 + b"inf\n" + b"0\n" * 154, "value #7 is inf, not a finite number"),
    "two columns": (b"2 162\n" + b"0\n" * 324, "has 2 columns; a selection needs one column"),
}


@pytest.mark.parametrize("case", sorted(BAD_DMAT))
def test_malformed_dmat_names_the_file_and_the_handle(tmp_path, case):
    content, part = BAD_DMAT[case]
    (tmp_path / "groups.dmat").write_bytes(content)
    msg = error_of(tmp_path, ICO + '[[handle]]\nname = "g"\nselect = { dmat = "groups.dmat", group = 0 }\n' + FAKE)
    assert "[[handle]] 'g' (#1): select.dmat" in msg, msg
    assert str((tmp_path / "groups.dmat").resolve()) in msg, msg
    assert part in msg, msg


MOVER = '[[handle]]\nname = "fixed"\nselect = { ids = [0] }\n[[handle]]\nname = "arm"\nselect = { ids = [5, 6] }\n'
NON_FINITE_TRANSFORMS = [
    ("translate = [inf, 0, 0]", "[[handle]] 'arm' (#2): translate must be three numbers"),
    ("translate = [0, nan, 0]", "[[handle]] 'arm' (#2): translate must be three numbers"),
    ("rotate = { axis = [0, 0, 1], degrees = inf }", "'arm' (#2): rotate: degrees must be a finite number, got inf"),
    ("rotate = { axis = [0, 0, 1], degrees = nan }", "'arm' (#2): rotate: degrees must be a finite number, got nan"),
    ("rotate = { axis = [0, -inf, 1], degrees = 30 }", "'arm' (#2): rotate: axis must be three numbers"),
    ("rotate = { axis = [0, 0, 1], degrees = 30, center = [0, inf, 0] }", "'arm' (#2): rotate.center must be three numbers"),
    ("scale = inf", "'arm' (#2): scale must be a finite number, got inf"),
    ("scale = -nan", "'arm' (#2): scale must be a finite number, got nan"),
    ("scale = [1, nan, 1]", "'arm' (#2): scale (three numbers, or one for a uniform scale) must be three numbers"),
    ("matrix = [[1, 0, 0, inf], [0, 1, 0, 0], [0, 0, 1, 0]]", "'arm' (#2): matrix: row 1, entry 4 is inf"),
    ("matrix = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, nan]]", "'arm' (#2): matrix: row 4, entry 4 is nan"),
    ("center = [nan, 0, 0]\nscale = 2", "'arm' (#2): center must be three numbers"),
    ("[[handle.key]]\nt = nan\ntranslate = [1, 0, 0]", "'arm' (#2): [[handle.key]] #1: t must be a finite number, got nan"),
    ("[[handle.key]]\nt = inf\ntranslate = [1, 0, 0]", "'arm' (#2): [[handle.key]] #1: t must be a finite number, got inf"),
    ("[[handle.key]]\nt = 0.5\ntranslate = [1, 0, 0]\n[[handle.key]]\nt = 1\nrotate = { axis = [1, 0, 0], degrees = -inf }",
     "'arm' (#2): [[handle.key]] #2: rotate: degrees must be a finite number, got -inf"),
    # finite numbers whose transform overflows
    ("scale = 1e308\ncenter = [100, 0, 0]", "'arm' (#2): the transform moves vertex 5 to [-inf"),
    ("[[handle.key]]\nt = 0.5\nmatrix = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1e308, 1e308]]",
     "'arm' (#2): [[handle.key]] #1 (t = 0.5) moves vertex"),
]


@pytest.mark.parametrize("text, part", NON_FINITE_TRANSFORMS, ids=[f"case{i}" for i in range(len(NON_FINITE_TRANSFORMS))])
def test_non_finite_transforms_name_the_handle_and_key(tmp_path, text, part):
    msg = error_of(tmp_path, ICO + MOVER + text + "\n" + FAKE)
    assert part in msg, msg


def test_huge_axis_is_a_direction_not_an_overflow(tmp_path):
    s = load(tmp_path, '[[handle]]\nselect = { ids = [5] }\n'
                       'rotate = { axis = [1e300, 1e300, 0], degrees = 90, center = [0, 0, 0] }\n')
    R = s.groups[0].transform(1.0)[:3, :3]
    np.testing.assert_allclose(R, rotation_matrix([1, 1, 0], 90), atol=1e-15)


NON_FINITE_WHERE = [
    ("(x + 2)**1e308 > 0", "'(x + 2)**1e308' is not finite at vertex"),
    ("1/(x-x) > 0", "'1/(x-x)' is not finite at vertex 0"),
    ("sqrt(-1) > 0", "'sqrt(-1)' is not finite (nan): it does not depend on the vertex"),
    ("sqrt(z) > 0.5", "'sqrt(z)' is not finite at vertex"),
    ("x*1e308*10 > 0", "'x*1e308*10' is not finite at vertex"),
    ("x < 1e400", "the number '1e400' is not finite"),
]


@pytest.mark.parametrize("text, part", NON_FINITE_WHERE)
def test_where_that_is_not_finite_names_the_predicate_and_vertex(tmp_path, text, part):
    msg = error_of(tmp_path, ICO + f'[[handle]]\nname = "w"\nselect = {{ where = "{text}" }}\n' + FAKE)
    assert f"[[handle]] 'w' (#1): select: where = \"{text}\"" in msg, msg
    assert part in msg, msg


def test_where_overflow_message_gives_the_vertex_coordinates():
    V = np.array([[0.5, 0.0, 0.0], [2.0, 1.0, -1.0], [-3.0, 0.0, 0.0]])
    with pytest.raises(SceneError) as e:
        evaluate_predicate("x**1e308 > 0", V)
    assert str(e.value) == ('where = "x**1e308 > 0": \'x**1e308\' is not finite at vertex 1 '
                            "(x = 2, y = 1, z = -1): inf; 2 vertices in all; keep every value "
                            "finite (overflow or an undefined operation)")
    # finite predicates that only approach the limits still work
    np.testing.assert_array_equal(evaluate_predicate("x**2 < 1e308", V), [True, True, True])
    np.testing.assert_array_equal(evaluate_predicate("x > max(x) - 0.1", V), [False, True, False])


# ------------------------------------------------------------ every vertex a handle
ALL = '[[handle]]\nname = "all"\nselect = { where = "x > min(x) - 1" }\nscale = [1.5, 1.0, 0.5]\ntranslate = [0, 0.3, 1]\n'


@pytest.mark.parametrize("method", ['name = "arap"\niterations = 5', 'name = "libigl-arap"\niterations = 5',
                                    'name = "arap-gle"\niterations = 5', 'name = "naive-laplacian"',
                                    'name = "gradient"', 'name = "gle"',
                                    'name = "arap-gle"\nkernel = { type = "spectral", r = 20 }'])
def test_every_vertex_a_hard_handle_gives_the_targets_exactly(tmp_path, method):
    """Nothing is free: every method returns the targets, bit for bit (an empty free set
    reached cholespy, which failed with "Failed to resize matrix arrays!" and corrupted the
    heap, and GLE built a dense n×n system)."""
    p = scene_file(tmp_path, ALL, method=f"[method]\n{method}\n")
    run = run_scene(p, progress=False)
    s = run.scene
    assert s.handles().size == s.mesh.n
    U = run.frames_U[-1]
    C = s.targets(1.0)
    assert np.array_equal(U[s.handles()], C)
    fr = run.report["frames"][-1]
    assert fr["handle_residual"] == 0.0 and np.isfinite(fr["energy"]) and fr["converged"]


def test_all_handles_with_soft_constraints_still_solve(tmp_path):
    """γ > 0 is a real problem even with every vertex a handle (the targets are smoothed)."""
    p = scene_file(tmp_path, ALL, method='[method]\nname = "naive-laplacian"\ngamma = 0.1\n')
    run = run_scene(p, progress=False)
    res = run.report["frames"][-1]["handle_residual"]
    assert 1e-4 < res < 0.1
    q = scene_file(tmp_path, ALL, method='[method]\nname = "gle"\ngamma = 0.1\n', name="gle.toml")
    np.testing.assert_allclose(run_scene(q, progress=False).frames_U[-1], run.frames_U[-1], atol=1e-10)


def test_empty_factorisation_is_the_empty_solve():
    import scipy.sparse as sp
    from solvers.cholesky import available_backends, cholesky, count_factorizations

    for backend in available_backends():
        with count_factorizations() as made:
            f = cholesky(sp.csc_matrix((0, 0)), backend=backend)
        assert f(np.zeros((0, 3))).shape == (0, 3)
        assert made.count == 0  # nothing was factored
    # and the backend that crashed on it still works afterwards
    g = cholesky(sp.diags([2.0, 4.0]).tocsc())
    np.testing.assert_allclose(g(np.array([2.0, 4.0])), [1.0, 1.0])


# ------------------------------------------------ exit status 2: an output path that cannot be written
# (the user's path, found before the work; a write that fails midway is the environment: 1)
def _blocker(tmp_path):
    """A regular file to put the output under: NotADirectoryError for every user, root too
    (chmod does not stop root)."""
    f = tmp_path / "a_file"
    f.write_text("mine\n")
    return f


def _assert_status_2(r, path):
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr, r.stderr
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith("arap-gle: error: ") and str(path) in last, r.stderr
    assert "is a file, not a folder" in last or "does not accept new files" in last, last


def test_run_with_unwritable_out_exits_2_before_solving(tmp_path):
    p = scene_file(tmp_path, MOVE, method='[method]\nname = "arap"\niterations = 3\n')
    f = _blocker(tmp_path)
    r = run_cli(str(p), "--out", str(f / "out"))
    _assert_status_2(r, f / "out")
    assert "frame 1/1" not in r.stderr  # refused before the work
    assert f.read_text() == "mine\n"


def test_run_into_a_folder_that_takes_no_files_exits_2_before_solving(tmp_path):
    """/proc looks writable (os.access says so for root) but takes no new folders: the probe
    finds it before the solve."""
    p = scene_file(tmp_path, MOVE, method='[method]\nname = "arap"\niterations = 3\n')
    r = run_cli(str(p), "--out", "/proc/arap_gle_out")
    _assert_status_2(r, "/proc/arap_gle_out")
    assert "frame 1/1" not in r.stderr


def test_study_truncation_with_unwritable_out_exits_2(tmp_path):
    p = scene_file(tmp_path, MOVE, method='[method]\nname = "arap"\n')
    f = _blocker(tmp_path)
    r = run_command("study", "truncation", str(p), "--r", "5,10", "--out", str(f / "study"))
    _assert_status_2(r, f / "study")
    assert "[study]" not in r.stderr  # nothing was computed


def test_figure_with_unwritable_out_exits_2(tmp_path):
    f = _blocker(tmp_path)
    r = run_command("figure", "fig1", "--out", str(f / "figs"))
    _assert_status_2(r, f / "figs")


def test_bench_with_unwritable_out_exits_2_and_a_failed_write_1(tmp_path, monkeypatch, capsys):
    """In process, with a benchmark that takes no time: refused (2) before it runs when the
    file cannot be written (a file in the way, a folder given as the file, a missing folder,
    /proc); a write that fails after the benchmark (its folder removed meanwhile) is 1."""
    import shutil
    import types

    import arap_gle.bench.gle as bench_gle

    calls, remove = [], []

    def tiny(sizes=None, armadillo=True, repeats=1):
        calls.append(sizes)
        for d in remove:
            shutil.rmtree(d)
        return types.SimpleNamespace(markdown=lambda: "| a |\n|---|\n| 1 |")

    monkeypatch.setattr(bench_gle, "bench_gle", tiny)
    f = _blocker(tmp_path)
    for out in (f / "table.md", tmp_path, tmp_path / "missing" / "table.md", "/proc/arap_gle_table.md"):
        assert cli_main(["bench", "gle", "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert err.startswith("arap-gle: error: ") and str(out) in err and "Traceback" not in err, err
    assert calls == []  # refused before the benchmark ran
    gone = tmp_path / "gone"
    gone.mkdir()
    remove.append(gone)
    assert cli_main(["bench", "gle", "--out", str(gone / "table.md")]) == 1
    assert calls == [None]
    err = capsys.readouterr().err
    assert err.startswith(f"arap-gle: error: {gone / 'table.md'}") and "Traceback" not in err, err
    remove.clear()
    assert cli_main(["bench", "gle", "--out", str(tmp_path / "table.md")]) == 0
    assert (tmp_path / "table.md").read_text() == "| a |\n|---|\n| 1 |\n"
    assert f.read_text() == "mine\n"
