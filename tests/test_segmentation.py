"""Kernel segmentation (issue 22, step 4; paper §8)."""
import numpy as np
import pytest

import arap_gle as ag
from arap_gle.cli import main as cli_main
from arap_gle.kernels.segmentation import parse_kernel, rand_index, weighted_kmeans
from arap_gle.mesh.io import read_dmat

# wavelets: the τ-stepped operator this test was measured with, and the heat default (issue 21)
# with α = 16 (with its default α = 4 the heat wavelets' 2-segmentation is 503 / 147 vertices,
# not the two halves: its 18 levels spread the penalty α^j more thinly than the 12 of old)
KERNELS = ["gradient", "bilaplacian", {"type": "spectral", "r": 40, "penalty": "gradient"},
           {"type": "wavelets", "operator": "mesh-linear"},
           {"type": "wavelets", "penalty": ["alpha", 16.0]}]


@pytest.fixture(scope="module")
def neck():
    """Two blobs joined by a thin neck: a bar whose cross-section shrinks to 8% at x = 0."""
    bar = ag.shapes.bar((4.0, 1.0, 1.0), (24, 6, 6))
    x = bar.V[:, 0]
    V = bar.V.copy()
    V[:, 1:] *= (0.08 + 0.92 * np.clip(np.abs(x) / 0.5, 0, 1))[:, None]
    return ag.Mesh(V, bar.F, "neck")


@pytest.mark.parametrize("kernel", KERNELS, ids=lambda k: k if isinstance(k, str) else "-".join(str(v) for v in k.values()))
def test_the_neck_splits_the_two_halves(neck, kernel):
    lab = ag.segment(neck, kernel, 2)
    x = neck.V[:, 0]
    left, right = np.unique(lab[x < -0.6]), np.unique(lab[x > 0.6])
    assert left.size == 1 and right.size == 1 and left[0] != right[0]


def test_deterministic_and_k_respected(neck):
    a = ag.segment(neck, "bilaplacian", 5, seed=3)
    b = ag.segment(neck, "bilaplacian", 5, seed=3)
    assert np.array_equal(a, b)
    assert sorted(np.unique(a).tolist()) == [0, 1, 2, 3, 4]
    assert a.dtype == np.int64 and a.shape == (neck.n,)
    # numbered by first vertex
    _, first = np.unique(a, return_index=True)
    assert np.all(np.diff(first) > 0)


def test_roi_labels_only_roi_vertices(neck):
    roi = ag.ROI.complement(neck, np.flatnonzero(neck.V[:, 0] < -1.0))
    for kernel in ("gradient", {"type": "spectral", "r": 30}):
        lab = ag.segment(neck, kernel, 3, roi=roi)
        assert np.all(lab[roi.fixed] == -1)
        assert sorted(np.unique(lab[roi.vertices]).tolist()) == [0, 1, 2]
    K = ag.ExactKernel(neck, "gradient", roi=roi)
    assert np.array_equal(ag.segment(neck, K, 3, roi=roi), ag.segment(neck, "gradient", 3, roi=roi))
    with pytest.raises(ag.RoiError):
        ag.segment(neck, ag.ExactKernel(neck, "gradient"), 3, roi=roi)


def test_bad_input(neck):
    with pytest.raises(ValueError, match="k must be a whole number from 1 to"):
        ag.segment(neck, "gradient", 0)
    with pytest.raises(ValueError, match=f"from 1 to {neck.n}"):
        ag.segment(neck, "gradient", neck.n + 1)
    with pytest.raises(ValueError, match="k must be"):
        ag.segment(neck, "gradient", 2.5)
    with pytest.raises(ValueError, match="unknown kernel 'spectrall'.*did you mean 'spectral'"):
        ag.segment(neck, "spectrall", 2)
    with pytest.raises(ValueError, match="unknown type"):
        ag.segment(neck, {"type": "eigen"}, 2)
    with pytest.raises(ValueError, match="a number was expected"):
        parse_kernel("spectral:many")


def test_kmeans_and_rand_index_exact_cases():
    X = np.r_[np.zeros((5, 2)), np.ones((4, 2)) * 10]
    lab, inertia = weighted_kmeans(X, 2, seed=1)
    assert lab.tolist() == [0] * 5 + [1] * 4 and inertia == 0.0
    assert rand_index([0, 0, 1, 1], [1, 1, 0, 0]) == 1.0
    # pairs: (01 same/same) (02 diff/diff) (03 diff/same) (12 diff/diff) (13 diff/same) (23 same/diff)
    assert rand_index([0, 0, 1, 1], [0, 0, 1, 0]) == pytest.approx(3 / 6)


def test_cli_writes_labels_ply_and_picture(tmp_path, neck, capsys):
    from arap_gle.mesh.io import write_ply
    mesh_path = tmp_path / "neck.ply"
    write_ply(mesh_path, neck.V, neck.F)
    out = tmp_path / "seg"
    rc = cli_main(["segment", str(mesh_path), "--kernel", "bilaplacian", "--k", "2",
                   "--out", str(out), "--no-picture"])
    assert rc == 0
    lab = read_dmat(out / "labels.dmat").ravel()
    assert np.array_equal(lab, ag.segment(neck, "bilaplacian", 2))
    text = (out / "segmentation.ply").read_text()
    assert "property uchar red" in text and f"element vertex {neck.n}" in text
    assert cli_main(["segment", str(mesh_path), "--k", "0", "--out", str(out)]) == 2
    assert cli_main(["segment", str(mesh_path), "--k", "2", "--kernel", "eigen", "--out", str(out)]) == 2
    assert cli_main(["segment", str(tmp_path / "missing.off"), "--k", "2", "--out", str(out)]) == 2
    assert cli_main(["segment", str(mesh_path), "--k", "2", "--roi", "--out", str(out)]) == 2
    from pathlib import Path
    knight = Path(__file__).resolve().parents[1] / "scenes" / "knight.toml"  # no ROI
    assert cli_main(["segment", str(knight), "--k", "2", "--roi", "--out", str(out)]) == 2
    bumpy = Path(__file__).resolve().parents[1] / "scenes" / "bumpy.toml"  # an ROI
    capsys.readouterr()
    assert cli_main(["segment", str(bumpy), "--k", "3", "--roi", "--no-picture", "--out", str(out)]) == 0
    lab = read_dmat(out / "labels.dmat").ravel()
    assert (lab == -1).any() and sorted(np.unique(lab[lab >= 0]).tolist()) == [0, 1, 2]
    # what was segmented: the ROI's vertices, not the mesh's
    assert capsys.readouterr().out.startswith(
        f"the {int((lab >= 0).sum())} vertices of the region of interest (of {lab.size}; the others -1) into 3 parts")


def test_cli_picture_headless(tmp_path, neck):
    pytest.importorskip("polyscope")
    from arap_gle.mesh.io import write_ply
    mesh_path = tmp_path / "neck.ply"
    write_ply(mesh_path, neck.V, neck.F)
    try:
        rc = cli_main(["segment", str(mesh_path), "--k", "3", "--out", str(tmp_path / "p")])
    except Exception as exc:  # pragma: no cover
        pytest.fail(f"segment raised {exc!r}")
    if rc == 1:
        pytest.skip("no EGL on this machine")
    assert rc == 0 and (tmp_path / "p" / "segmentation.png").stat().st_size > 1000


def test_study_segmentation_command(tmp_path, capsys):
    """``arap-gle study segmentation``: the §8 table for every kernel of the study, its
    Spearman correlation, and the files written into a marked output folder; a bad --k is
    the user's error (exit 2) before any work."""
    import json

    from arap_gle.cli import main as cli_main

    out = tmp_path / "seg"
    assert cli_main(["--quiet", "study", "segmentation", "knight", "--k", "3", "--iterations", "5",
                     "--out", str(out)]) == 0
    data = json.loads((out / "segmentation.json").read_text())
    assert len(data["rows"]) == 6 and {r["scene"] for r in data["rows"]} == {"knight"}
    assert all(0.0 <= r["rand"] <= 1.0 and r["energy_ratio"] >= 1.0 - 1e-9 for r in data["rows"])
    assert (out / "segmentation.md").is_file() and (out / ".arap-gle.json").is_file()
    assert "wrote" in capsys.readouterr().out
    assert cli_main(["--quiet", "study", "segmentation", "knight", "--k", "1", "--out",
                     str(tmp_path / "bad")]) == 2
    assert not (tmp_path / "bad").exists()


# ---------------------------------------------------------------- the viewer's colour mode
def _knight_session(method):
    from arap_gle.scene.data import shipped_scene
    from arap_gle.viewer import Session
    return Session(shipped_scene("knight"), method=method)


def test_session_segmentation_is_segment_of_its_kernel():
    s = _knight_session({"name": "arap-gle", "kernel": {"type": "spectral", "r": 30, "penalty": "gradient"},
                         "iterations": 3})
    lab = s.segmentation(4, seed=1)
    assert np.array_equal(lab, ag.segment(s.mesh, s.kernel(), 4, seed=1))
    assert sorted(np.unique(lab).tolist()) == [0, 1, 2, 3]
    # classic ARAP has no kernel object: the exact gradient kernel it is equivalent to
    c = _knight_session({"name": "arap", "iterations": 3})
    assert np.array_equal(c.segmentation(3), ag.segment(c.mesh, "gradient", 3))
    lab[:] = 7  # a copy: the kept labels are not the caller's
    assert np.array_equal(s.segmentation(4, seed=1), ag.segment(s.mesh, s.kernel(), 4, seed=1))


def test_session_segmentation_on_the_kernels_roi():
    from pathlib import Path
    from arap_gle.viewer import Session
    s = Session(Path(__file__).resolve().parents[1] / "scenes" / "bumpy.toml",
                method={"name": "arap-gle", "iterations": 2})
    assert s.roi is not None
    lab = s.segmentation(3)
    inside = np.zeros(s.mesh.n, bool)
    inside[s.roi] = True
    assert (lab[~inside] == -1).all() and sorted(np.unique(lab[inside]).tolist()) == [0, 1, 2]


def test_session_segmentation_bad_input_and_script(tmp_path):
    from arap_gle.errors import SceneError
    from arap_gle.viewer.script import load_script, replay
    s = _knight_session({"name": "arap", "iterations": 3})
    for k, words in ((0, "k must be a whole number from 1"), (10 ** 6, "from 1 to 502"), (2.5, "whole number"),
                     (True, "whole number")):
        with pytest.raises(SceneError, match=words) as e:
            s.segmentation(k)
        assert "knight.toml: segmentation" in str(e.value)
    with pytest.raises(SceneError, match="seed"):
        s.segmentation(3, seed=-1)
    lse = _knight_session({"name": "libigl-arap", "iterations": 3})
    assert lse.segmentation(2).max() == 1  # equivalent kernel: gradient
    p = tmp_path / "a.toml"
    p.write_text('[[action]]\ndo = "segment"\nk = 3\nseed = 2\n[[action]]\ndo = "segment"\nk = 0\n')
    with pytest.raises(SceneError, match=r"a.toml: \[\[action\]\] #2 \(do = \"segment\"\).*k must be"):
        replay(s, load_script(p), p)
    p.write_text('[[action]]\ndo = "segment"\nkk = 3\n')
    with pytest.raises(SceneError, match="kk"):
        load_script(p)


def test_viewer_segmentation_colour_mode():
    ps = pytest.importorskip("polyscope")
    from arap_gle.cli.segment import label_colors
    from arap_gle.render.frames import RenderError
    from arap_gle.viewer.app import App, open_polyscope
    from arap_gle.viewer.panel import COLOR_MODES
    from arap_gle.viewer.segmentation import QUANTITY, show_segmentation
    try:
        open_polyscope(True, 640, 480)
    except (RenderError, RuntimeError) as exc:
        pytest.skip(f"headless polyscope (openGL3_egl) could not start: {exc}")
    app = App(_knight_session({"name": "arap", "iterations": 3}), budget=0.02).register()
    try:
        assert "segmentation" in COLOR_MODES
        lab = show_segmentation(app, 5)
        assert app.color_mode == "segmentation" and app.segmentation["parts"] == 5
        kind, rgb, kw = app.view.quantities[QUANTITY]
        assert kind == "color" and kw["enabled"] is True
        np.testing.assert_array_equal(rgb, label_colors(lab))
        assert len({tuple(c) for c in rgb.round(6)}) == 5  # one colour per part
        ps.frame_tick()
        app.set_color_mode("plain")
        assert app.view.quantities[QUANTITY][2]["enabled"] is False
        app.set_color_mode("segmentation")
        assert app.view.quantities[QUANTITY][2]["enabled"] is True
        ps.frame_tick()
    finally:
        app.unregister()


def test_study_segments_a_scenes_roi():
    """On a scene with a region of interest the study's Rand index is over the ROI's vertices,
    of the ROI kernel's segmentations of the rest mesh and of the pose."""
    from pathlib import Path
    from arap_gle.mesh.roi import ROI
    from arap_gle.methods.editor import Editor
    from arap_gle.scene.loader import load_scene
    from arap_gle.study.segmentation import segmentation_study
    scene = Path(__file__).resolve().parents[1] / "scenes" / "bumpy.toml"
    table = {"type": "exact", "penalty": "gradient"}
    (row,) = segmentation_study([scene], kernels={"g": table}, k=3, iterations=5, progress=False)
    sc = load_scene(scene)
    ref = Editor(sc.mesh, roi=sc.roi).solve(sc.solver_handles(), sc.solver_targets(1.0), iterations=3000, tol=1e-9)
    posed = ag.Mesh(ref.U, sc.mesh.F)
    a = ag.segment(sc.mesh, table, 3, roi=sc.roi)[sc.roi.vertices]
    b = ag.segment(posed, table, 3, roi=ROI(posed, sc.roi.vertices))[sc.roi.vertices]
    assert row["n"] == sc.roi.n < sc.mesh.n and row["rand"] == rand_index(a, b)
    assert row["stop"] and row["iterations"] == 5
