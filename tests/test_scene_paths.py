"""One way from a scene to a solve (issue 19, step 4) and frames decided by their ``stop``
(contract 4): an ROI scene through ``run``, ``view --script``, ``study compare``, ``sweep``
and ``report`` gives the same energies and positions; failed frames are not written
(exit 1, ``--keep-going`` writes the rest), frames out of iterations are written (exit 1),
runs without a tolerance are fine (exit 0)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from conftest import SCENES

from arap_gle.cli import main as cli_main
from arap_gle.mesh.io import load_mesh
from arap_gle.result import EditResult

# a cap moved, the opposite cap fixed (the ROI's boundary), and a [roi] that leaves out a band
ROI_SCENE = """\
[mesh]
generate = "icosphere"
subdivisions = 3
[[handle]]
name = "base"
select = { where = "z < -0.9" }
[[handle]]
name = "cap"
select = { where = "z > 0.9" }
translate = [0.1, 0.0, 0.25]
rotate = { axis = [1, 0, 0], degrees = 20 }
[roi]
distance = 1.6
[method]
name = "arap"
iterations = 40
tol = 0.0
"""
METHOD = {"name": "arap", "iterations": 40, "tol": 0.0}


@pytest.fixture(scope="module")
def roi_scene(tmp_path_factory):
    d = tmp_path_factory.mktemp("roi_scene")
    p = d / "roi.toml"
    p.write_text(ROI_SCENE)
    return p


def _energy(mesh, U):
    from arap_gle.study.metrics import energy_of

    return energy_of(mesh)(U)


def test_an_roi_scene_gives_the_same_numbers_on_every_path(roi_scene, tmp_path, monkeypatch):
    import pandas as pd

    from arap_gle.scene.loader import load_scene
    from arap_gle.study.compare import compare_scene
    from arap_gle.study.metrics import scene_reference, vertex_distance

    sc = load_scene(roi_scene)
    mesh, diag = sc.mesh, sc.mesh.bbox_diagonal
    assert sc.roi is not None and 0 < sc.roi.vertices.size < mesh.n
    monkeypatch.setenv("ARAP_GLE_QUIET", "1")

    # run
    assert cli_main(["--quiet", "run", str(roi_scene), "--frames", "1", "--out", str(tmp_path / "run")]) == 0
    U_run = load_mesh(tmp_path / "run" / "frame_0000.ply").V
    E_run = _energy(mesh, U_run)
    assert np.array_equal(U_run[sc.roi.fixed], mesh.V[sc.roi.fixed])  # outside the ROI: at rest
    # the ROI matters: without it the same method gives another shape (so this test can fail)
    from arap_gle.methods.registry import make_solver
    free = make_solver(mesh, METHOD).solve(sc.handles(), sc.targets(1.0))
    assert np.abs(free.U - U_run).max() > 1e-4 * diag

    # view --script (to the method's end)
    script = tmp_path / "steps.toml"
    script.write_text('[[action]]\ndo = "step"\n')
    assert cli_main(["view", str(roi_scene), "--script", str(script), "--out", str(tmp_path / "view")]) == 0
    U_view = load_mesh(tmp_path / "view" / "frame_0000.ply").V
    assert np.abs(U_view - U_run).max() <= 1e-9 * diag

    # study compare (its table with --out) and the function behind it (positions)
    assert cli_main(["study", "compare", str(roi_scene), "--out", str(tmp_path / "cmp")]) == 0
    rows = json.loads((tmp_path / "cmp" / "compare.json").read_text())["rows"]
    arap_row = next(r for r in rows if r["method"] == "classic ARAP")
    assert (tmp_path / "cmp" / "compare.png").is_file() and (tmp_path / "cmp" / "compare.md").is_file()
    _, runs, ref = compare_scene(sc, [("m", METHOD)], progress=False)
    U_cmp = runs[0][2].U
    assert np.abs(U_cmp - U_run).max() <= 1e-9 * diag
    assert arap_row["laplacian"] == "cotan" and arap_row["stop"] is not None

    # report (its table is compare's; its distances are from the same reference)
    assert cli_main(["report", str(roi_scene), "--methods", "arap:iterations=40,tol=0.0", "--out",
                     str(tmp_path / "rep")]) == 0
    data = json.loads((tmp_path / "rep" / "data.json").read_text())
    (scene_doc,) = data["scenes"]
    (row,) = scene_doc["table"]["rows"]
    assert abs(row["energy"] - E_run) <= 1e-9 * max(1.0, abs(E_run))
    (m,) = scene_doc["methods"]
    ref_U = scene_reference(sc)[0][0].U
    assert np.abs(np.asarray(m["distance"]) - vertex_distance(mesh, U_run, ref_U)).max() <= 1e-9
    assert abs(row["dist_arap"] - m["max_distance"]) <= 1e-12  # table and images: one reference
    from arap_gle.study.metrics import REFERENCE_LABEL
    assert REFERENCE_LABEL in (tmp_path / "rep" / "index.html").read_text()  # the page says which
    assert np.abs(ref.U - ref_U).max() <= 1e-12 * diag

    # sweep (one frame, one worker)
    pytest.importorskip("distributed")
    sweep = tmp_path / "SWEEP.toml"
    sweep.write_text(f'scenes = ["{roi_scene}"]\nframes = 1\n[[method]]\nname = "arap"\niterations = 40\n'
                     f'tol = 0.0\n')
    assert cli_main(["sweep", str(sweep), "--out", str(tmp_path / "sw"), "--workers", "1", "--no-plots"]) == 0
    df = pd.read_parquet(tmp_path / "sw" / "results.parquet")
    (E_sweep,) = df["arap_energy"].tolist()
    assert abs(E_sweep - E_run) <= 1e-9 * max(1.0, abs(E_run))
    assert df["laplacian"].tolist() == ["cotan"]
    (run_file,) = (tmp_path / "sw" / "runs").glob("*.npz")
    with np.load(run_file) as z:
        U_sweep = z["U"]
    assert np.abs(U_sweep - U_run).max() <= 1e-9 * diag


# ------------------------------------------------ frames decided by their stop (contract 4)
SCENE = """\
[mesh]
generate = "icosphere"
subdivisions = 1
[[handle]]
name = "top"
select = { where = "z > 0.9" }
translate = [0, 0, 0.5]
[method]
name = "stops"
[frames]
count = 3
"""


@pytest.fixture
def stops(monkeypatch):
    """A method "stops" whose k-th solve returns a hand-made EditResult with ``stops[k]``
    (a failed one far away, as a diverged solve would be before editor returns its best
    iterate)."""
    from arap_gle.methods import registry

    plan = []

    def build(mesh, params, roi=None):
        calls = []  # one solver per run: its k-th solve has plan[k]

        def begin(H, C, init=None):
            k = len(calls)
            calls.append(k)
            stop = plan[k]
            U = np.array(mesh.V if init is None else init, dtype=float, copy=True)
            U[H] = C
            if stop in ("diverging", "non-finite"):
                U = U * 26.0
            res = EditResult(U=U, energies=[1.0], iterations=3, converged=stop in ("energy", "moves", "direct"),
                             reason=f"made up: {stop}", stop=stop)
            return _Run(res, init if init is not None else mesh.V)
        return begin

    monkeypatch.setitem(registry.METHODS, "stops", registry.MethodSpec("stops", build, {}, "test"))
    return plan


class _Run:
    """A run (as :mod:`arap_gle.methods.runs` steps them) that ends with ``res`` at its first step."""

    def __init__(self, res, start):
        self.res, self.U, self.done, self.iterations = res, np.array(start, dtype=float), False, 0

    def step(self, iterations=None, seconds=None, **kw):
        self.U, self.done, self.iterations = self.res.U, True, self.res.iterations
        return self.res.iterations

    def result(self):
        return self.res

    def run(self):
        self.step()
        return self.res


def _scene(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(SCENE)
    return p


def _report(out):
    return json.loads((Path(out) / "report.json").read_text())


def test_a_failed_frame_is_not_written_and_ends_the_run(tmp_path, stops, capsys):
    stops[:] = ["energy", "diverging", "energy"]
    out = tmp_path / "o"
    assert cli_main(["run", str(_scene(tmp_path)), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "frame 2/3 (t = 0.5) failed (diverging: made up: diverging); it was not written" in err
    assert "frames 3..3 were not solved (--keep-going" in err and "Traceback" not in err
    assert sorted(p.name for p in out.glob("frame_*")) == ["frame_0000.ply"]
    rep = _report(out)
    assert rep["failed_frames"] == [1] and rep["frames_solved"] == 2
    assert [f["stop"] for f in rep["frames"]] == ["energy", "diverging"]
    assert rep["frames"][1]["failed"] and "file" not in rep["frames"][1]
    assert rep["frames"][0]["laplacian"] == rep["mesh"]["laplacian"] == "cotan"


def test_keep_going_writes_the_frames_after_a_failed_one(tmp_path, stops, capsys):
    stops[:] = ["energy", "non-finite", "energy"]
    out = tmp_path / "o"
    (out).mkdir()
    assert cli_main(["run", str(_scene(tmp_path)), "--out", str(out), "--keep-going"]) == 1
    assert "frame 2/3 (t = 0.5) failed (non-finite" in capsys.readouterr().err
    assert sorted(p.name for p in out.glob("frame_*")) == ["frame_0000.ply", "frame_0002.ply"]
    rep = _report(out)
    assert rep["failed_frames"] == [1] and rep["frames_solved"] == 3 and rep["keep_going"]
    # a stale frame of an earlier run is not left where the failed frame would be
    stops[:] = ["energy", "energy", "energy"]
    assert cli_main(["run", str(_scene(tmp_path)), "--out", str(out)]) == 0
    stops[:] = ["energy", "diverging", "energy"]
    assert cli_main(["run", str(_scene(tmp_path)), "--out", str(out), "--keep-going"]) == 1
    assert not (out / "frame_0001.ply").exists()


def test_a_frame_out_of_iterations_is_written_and_exits_1(tmp_path, stops, capsys):
    stops[:] = ["energy", "iterations", "iterations"]
    out = tmp_path / "o"
    assert cli_main(["run", str(_scene(tmp_path)), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "2 of 3 frame(s) did not converge within the iteration budget" in err
    assert len(list(out.glob("frame_*.ply"))) == 3
    assert _report(out)["not_converged_frames"] == [1, 2]


@pytest.mark.parametrize("stop", ["no-tolerance", "energy", "moves", "direct", "none"])
def test_frames_that_did_what_was_asked_exit_0(tmp_path, stops, stop, capsys):
    stops[:] = [stop] * 3
    out = tmp_path / "o"
    assert cli_main(["run", str(_scene(tmp_path)), "--out", str(out)]) == 0
    assert capsys.readouterr().out.startswith(f"wrote 3 of 3 frame(s) and report.json to {out}")
    assert [f["stop"] for f in _report(out)["frames"]] == [stop] * 3


def test_a_failed_view_script_writes_no_positions(tmp_path, stops, capsys):
    stops[:] = ["diverging"]
    script = tmp_path / "steps.toml"
    script.write_text('[[action]]\ndo = "step"\n')
    out = tmp_path / "o"
    assert cli_main(["view", str(_scene(tmp_path)), "--script", str(script), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "the solve failed (diverging: made up: diverging); its positions were not written" in err
    assert not (out / "frame_0000.ply").exists() and _report(out)["frames"][0]["failed"]


def test_quiet_is_global_and_reaches_the_frame_lines(tmp_path, stops, capsys):
    stops[:] = ["energy"] * 6
    p = _scene(tmp_path)
    for argv in (["--quiet", "run", str(p), "--out", str(tmp_path / "a")],
                 ["run", str(p), "--out", str(tmp_path / "b"), "--quiet"]):
        assert cli_main(argv) == 0
        assert "frame 1/3" not in capsys.readouterr().err, argv
    assert cli_main(["run", str(p), "--out", str(tmp_path / "c")]) == 0  # not quiet again
    assert "frame 1/3" in capsys.readouterr().err


def _knight_zero_edit(tmp_path, r, step="", accelerate=""):
    """Tutorial 405's knight, its 73 selection handles left at their rest positions, the
    editor with a truncated spectral gradient kernel of ``r`` pairs, γ = 0."""
    knight = Path(__file__).resolve().parent.parent / "arap_gle" / "scene" / "data" / "meshes"
    dmat = knight / "decimated-knight-selection.dmat"
    groups = "".join(f'[[handle]]\nname = "g{g}"\nselect = {{ dmat = "{dmat}", group = {g} }}\n' for g in range(3))
    p = tmp_path / f"zero_{r}{step}.toml"
    p.write_text(f'[mesh]\npath = "{knight / "decimated-knight.off"}"\n{groups}'
                 '[method]\nname = "arap-gle"\niterations = 200\ngamma = 0.0\n'
                 + (f'step = "{step}"\n' if step else "")
                 + (f'accelerate = "{accelerate}"\n' if accelerate else "")
                 + f'kernel = {{ type = "spectral", r = {r}, penalty = "gradient" }}\n')
    return p, load_mesh(knight / "decimated-knight.off")


@pytest.mark.parametrize("r", [20, 100])
def test_the_knight_zero_edit_is_the_rest_pose(tmp_path, r):
    """The editor's default step minimises with a truncated basis (step="auto": subspace):
    the shape is the rest pose and ``run`` exits 0 with it. Before (the correction step by
    default) r = 100 diverged by 26 diagonals and was written with exit 0."""
    p, mesh = _knight_zero_edit(tmp_path, r)
    out = tmp_path / "o"
    status = cli_main(["--quiet", "run", str(p), "--out", str(out), "--frames", "1"])
    rep = _report(out)
    assert status == 0, rep["frames"]
    U = load_mesh(out / "frame_0000.off").V  # the input's format (issue 23)
    assert np.abs(U - mesh.V).max() <= 1e-9 * mesh.bbox_diagonal
    assert rep["frames"][0]["stop"] in ("energy", "moves")


def test_a_forced_divergence_is_not_written_and_exits_1(tmp_path, capsys):
    """The correction step with γ = 0 and r = 100, plain iterations, diverges on the knight's
    zero edit (the safeguarded Anderson default does not): the frame is failed (exit 1), its
    file not written, report.json records the stop."""
    p, mesh = _knight_zero_edit(tmp_path, 100, step="correction", accelerate="none")
    out = tmp_path / "o"
    status = cli_main(["--quiet", "run", str(p), "--out", str(out), "--frames", "1"])
    rep = _report(out)
    assert status == 1, rep["frames"]
    assert not (out / "frame_0000.ply").exists()
    assert rep["failed_frames"] == [0] and rep["frames"][0]["stop"] == "diverging"
    assert "frame 1/1 (t = 1) failed (diverging" in capsys.readouterr().err


def test_scene_errors_list_known_keys_once(tmp_path):
    from arap_gle.errors import SceneError
    from arap_gle.scene.loader import load_scene

    p = tmp_path / "s.toml"
    p.write_text(SCENE.replace('name = "stops"', 'name = "arap"\nitreations = 3'))
    with pytest.raises(SceneError, match="did you mean 'iterations'") as e:
        load_scene(p)
    known = str(e.value).split("(known: ")[1].rstrip(")").split(", ")
    assert len(known) == len(set(known)) and known.count("name") == 1


@pytest.mark.parametrize("kind", ["arrays", "tables"])
def test_deep_toml_is_an_error_naming_the_file(tmp_path, kind, capsys):
    deep = "[" * 2000 + "]" * 2000 if kind == "arrays" else "{a = " * 2000 + "1" + "}" * 2000
    p = tmp_path / "deep.toml"
    p.write_text(f"x = {deep}\n")
    for cmd in (["run", str(p), "--out", str(tmp_path / "o")],
                ["view", str(SCENES / "knight.toml"), "--script", str(p)],
                ["sweep", str(p), "--out", str(tmp_path / "s")]):
        assert cli_main(cmd) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"arap-gle: error: {p}: TOML nested") and "recursion" not in err, err
    moderate = tmp_path / "moderate.toml"
    moderate.write_text("x = " + "[" * 100 + "]" * 100 + "\n")
    assert cli_main(["run", str(moderate), "--out", str(tmp_path / "o")]) == 2
    assert "nested more than 64 levels" in capsys.readouterr().err


def test_a_python_warning_is_one_line_without_a_source_path(monkeypatch, capsys):
    import warnings

    import arap_gle.cli.run as run_cmd

    def main(args):
        warnings.warn("GLE system is singular; using least squares", RuntimeWarning)
        return 0

    monkeypatch.setattr(run_cmd, "main", main)
    assert cli_main(["run"]) == 0
    assert capsys.readouterr().err == "arap-gle: warning: GLE system is singular; using least squares\n"
