"""Every shipped scene is a regression test, and so is every method on one of them.

Each case of ``update_expected.CASES`` (a shipped scene in ``scenes/``, with fewer frames for
the long ones or, for ``"scene:label"`` cases, another ``[method]`` table: GLE, the editor with
exact, spectral and wavelet kernels, libigl's ARAP, Anderson acceleration) is run and its last
frame is compared with ``tests/expected/<case>.npz``:

- every vertex position within 1e-6 of the bounding-box diagonal,
- the handle residual within 1e-6 of the diagonal,
- the final ARAP energy within a relative 1e-6 (absolute 1e-12·diagonal² below 1e-6·diagonal²,
  see ``update_expected.ENERGY_FLOOR``),
- the number of iterations of the last frame exactly.

Beside the snapshots, independent references where one exists: libigl's harmonic solve for
the paper's figures, libigl's ARAP for the ARAP scenes, the linear methods for GLE, classic
ARAP for the editor with the exact gradient kernel.

After an intended change, rewrite the expectations with ``python tests/update_expected.py``
(it prints what changed per case) and commit the new ``.npz`` files.
"""
from __future__ import annotations

import igl
import numpy as np
import pytest

from conftest import SCENES, SHARED_MESHES
from update_expected import CASES, TOLERANCE, check_cases, compare, load_expected, run_case, scene_of

UPDATE = "python tests/update_expected.py"


def test_every_shipped_scene_has_a_case_and_every_case_an_expectation():
    assert not check_cases(), check_cases()
    stems = sorted(p.stem for p in SCENES.glob("*.toml"))
    assert sorted({scene_of(c) for c in CASES}) == stems
    missing = [c for c in sorted(CASES) if load_expected(c) is None]
    assert not missing, f"no stored expectation for {missing}: run {UPDATE} {' '.join(missing)}"


@pytest.mark.parametrize("case", sorted(CASES))
def test_case_matches_stored_expectation(case):
    old = load_expected(case)
    if old is None:
        pytest.fail(f"no stored expectation for {case}: run {UPDATE} '{case}'")
    new = run_case(case)
    assert new["settings"] == old["settings"], (
        f"{case}: the settings changed since the expectation was stored "
        f"({old['settings']} -> {new['settings']}); if intended, run {UPDATE} '{case}'")
    assert np.all(np.isfinite(new["positions"]))
    d = compare(new, old)
    msg = (f"{case}: max position change {d['position']:.3g}, residual change {d['residual']:.3g} "
           f"(of the diagonal), relative energy change {d['energy']:.3g}, iterations "
           f"{old['iterations']} -> {new['iterations']}; tolerance {TOLERANCE}; "
           f"if intended, run {UPDATE} '{case}'")
    assert d["position"] <= TOLERANCE, msg
    assert d["residual"] <= TOLERANCE, msg
    assert d["energy"] <= TOLERANCE, msg
    assert d["iterations"] == 0, msg


def test_energy_tolerance_is_relative():
    """A change of 2e-6 of the energy fails whatever the energy's size next to diagonal²
    (the knight's energy is 0.07·diagonal²: an absolute test would let it pass)."""
    old = load_expected("knight")
    for scale in (1.0, 1e-3, 1e3):
        a = {**old, "energy": old["energy"] * scale}
        b = {**a, "energy": a["energy"] * (1 + 2e-6)}
        assert compare(b, a)["energy"] == pytest.approx(2e-6, rel=1e-6)
        c = {**a, "energy": a["energy"] * (1 + 5e-7)}
        assert compare(c, a)["energy"] <= TOLERANCE
    # near zero (rest-pose round-off, ~1e-13·diagonal²) it is absolute
    tiny = {**old, "energy": 1e-13 * old["diagonal"] ** 2}
    assert compare({**tiny, "energy": -tiny["energy"]}, tiny)["energy"] <= TOLERANCE
    assert compare({**old, "iterations": old["iterations"] + 1}, old)["iterations"] == 1
    assert compare({**old, "energy": np.nan}, old)["energy"] == np.inf


# ------------------------------------------- independent references beside the snapshots
def _scene(stem):
    from arap_gle.scene import load_scene
    return load_scene(SCENES / f"{stem}.toml")


def test_every_method_has_a_case():
    from arap_gle.methods.registry import METHODS

    def method(case):
        return CASES[case].get("method", _scene(scene_of(case)).method)["name"]

    missing = set(METHODS) - {method(c) for c in CASES}
    assert not missing, f"methods with no regression case: {sorted(missing)}"
    kernels = {CASES[c]["method"]["kernel"]["type"] for c in CASES
               if "method" in CASES[c] and method(c) == "arap-gle"}
    assert kernels == {"exact", "spectral", "wavelets"}
    assert any(CASES[c].get("method", {}).get("accelerate") == "anderson" for c in CASES)


@pytest.mark.parametrize("stem", ["paper_fig1", "paper_fig2", "paper_fig3a", "paper_fig3b"])
def test_paper_figures_are_libigl_harmonic_deformation_fields(stem):
    """Naive Laplacian editing with hard constraints is V + igl.harmonic(V, F, b, bc − V_b, 2)
    (NOTES.md §2); the stored expectation is that (and the snapshot test holds the code to it)."""
    s = _scene(stem)
    assert s.method == {"name": "naive-laplacian"}
    V, F, b, bc = s.mesh.V, s.mesh.F, s.handles(), s.targets(1.0)
    ref = V + igl.harmonic(V, F, b.astype(np.int64), bc - V[b], 2)
    stored = load_expected(stem)["positions"]
    assert np.linalg.norm(stored - ref, axis=1).max() <= 1e-9 * s.mesh.bbox_diagonal  # 1.9e-13 measured


def test_gradient_case_is_libigl_harmonic_k1():
    """Gradient editing with hard constraints is V + igl.harmonic(V, F, b, bc − V_b, 1)."""
    s = _scene("paper_fig2")
    V, F, b, bc = s.mesh.V, s.mesh.F, s.handles(), s.targets(1.0)
    ref = V + igl.harmonic(V, F, b.astype(np.int64), bc - V[b], 1)
    stored = load_expected("paper_fig2:gradient")["positions"]
    assert np.linalg.norm(stored - ref, axis=1).max() <= 1e-9 * s.mesh.bbox_diagonal


@pytest.mark.parametrize("stem", ["bar_bend", "bumpy"])
def test_arap_scenes_agree_with_libigl_arap(stem):
    """libigl's arap_solve and this project's plain iterations (``accelerate = "none"``,
    ``tol = 0``), same frames, iterations and warm starts: near 1e-3 of the diagonal and the
    energies within 0.5% (NOTES.md §4; measured 4.4e-5 / 1.5e-5 on bar_bend, 5.9e-6 / 1.9e-8
    on bumpy with 50 and 100 iterations); the scene's own (converged, Anderson-accelerated)
    result, stored, is at or below both energies."""
    from arap_gle.scene.runner import run_scene

    s = _scene(stem)
    assert s.method["name"] == "arap"
    old = load_expected(stem)
    its = 50 if stem == "bar_bend" else 100
    frames = CASES[stem].get("frames")
    s.method = {"name": "arap", "iterations": its, "tol": 0.0, "accelerate": "none"}
    plain = run_scene(s, frames=frames, progress=False)
    s.method = {"name": "libigl-arap", "iterations": its}
    run = run_scene(s, frames=frames, progress=False)
    last, mine = run.report["frames"][-1], plain.report["frames"][-1]
    assert last["iterations"] == mine["iterations"] == its and last["handle_residual"] == 0.0
    d = np.linalg.norm(run.frames_U[-1] - plain.frames_U[-1], axis=1).max() / old["diagonal"]
    assert d <= 1e-3
    assert last["energy"] == pytest.approx(mine["energy"], rel=5e-3)
    assert old["energy"] <= min(last["energy"], mine["energy"]) * (1 + 1e-9)


def test_knight_libigl_case_agrees_with_the_plain_arap_case():
    a, b = load_expected("knight:libigl-arap"), load_expected("knight:arap-plain")
    assert a["iterations"] == b["iterations"] == 100
    assert np.linalg.norm(a["positions"] - b["positions"], axis=1).max() <= 1e-3 * a["diagonal"]  # 4.7e-5
    assert a["energy"] == pytest.approx(b["energy"], rel=5e-3)
    # the scene's default (Anderson, to tol) goes further down than 100 plain iterations
    assert load_expected("knight")["energy"] < b["energy"]


def test_editor_with_exact_gradient_kernel_case_is_the_arap_case():
    """NOTES.md §4: with the exact gradient kernel and γ = 0 the editor is classic ARAP."""
    a, b = load_expected("knight:arap-gle-exact"), load_expected("knight:arap-plain")
    assert np.abs(a["positions"] - b["positions"]).max() <= 1e-9 * a["diagonal"]  # 1.3e-13 measured
    assert a["energy"] == pytest.approx(b["energy"], rel=1e-9)
    assert a["iterations"] == b["iterations"]


def test_gle_exact_case_is_soft_naive_laplacian_editing():
    """NOTES.md §2: GLE with the exact bi-Laplacian kernel is naive Laplacian editing, here
    with soft constraints (γ = 1e-3) on the moving pole; the fixed pole is the ROI's
    boundary (scenes: unmoving groups fix their vertices through the ROI)."""
    import arap_gle as ag

    s = _scene("paper_fig1")
    assert s.roi is not None and s.roi.fixed.size == 1
    gamma = CASES["paper_fig1:gle-exact"]["method"]["gamma"]
    U = ag.naive_laplacian(s.mesh, s.solver_handles(), s.solver_targets(1.0), gamma=gamma, roi=s.roi)
    stored = load_expected("paper_fig1:gle-exact")
    assert np.abs(U - stored["positions"]).max() <= 1e-9 * s.mesh.bbox_diagonal  # 5.4e-14 measured
    assert stored["residual"] > 1e-4 * s.mesh.bbox_diagonal  # soft: the handles are not met


def test_anderson_case_converged_below_plain_energy():
    """Anderson run to tol = 1e-8 ends at or below the energy of plain iterations (50 per
    frame, ``accelerate = "none"``) over the same 3 frames, with the handles exact."""
    from arap_gle.scene.runner import run_scene

    acc = load_expected("bar_bend:anderson")
    s = _scene("bar_bend")
    s.method = {"name": "arap", "iterations": 50, "tol": 0.0, "accelerate": "none"}
    plain = run_scene(s, frames=CASES["bar_bend:anderson"]["frames"], progress=False)
    assert acc["iterations"] < CASES["bar_bend:anderson"]["method"]["iterations"]  # converged
    assert acc["energy"] <= plain.report["frames"][-1]["energy"]
    assert acc["residual"] == 0.0


# ------------------------------------------- the scenes encode what they claim to
def test_knight_keys_are_libigl_tutorial_405():
    """Frame k (t = k/29) has the tutorial's targets at anim_t = 0.03 k."""
    import igl

    from arap_gle.scene import load_scene

    s = load_scene(SCENES / "knight.toml")
    V = s.mesh.V
    S = igl.readDMAT(str(SCENES / "meshes" / "decimated-knight-selection.dmat")).ravel()
    mid = 0.5 * (V.max(axis=0) + V.min(axis=0))
    b = np.concatenate([np.flatnonzero(S == g) for g in range(3)])
    np.testing.assert_array_equal(s.handles(), b)
    assert s.frames == 30
    for k in (0, 1, 7, 29):
        a = 0.03 * k
        bc = V[b].copy()
        for i, v in enumerate(b):  # the tutorial's loop
            if S[v] == 0:
                r = 0.25 * mid[0]
                bc[i, 0] += r * np.sin(0.5 * a * 2 * np.pi)
                bc[i, 1] -= r + r * np.cos(np.pi + 0.5 * a * 2 * np.pi)
            elif S[v] == 1:
                r = 0.15 * mid[1]
                bc[i, 1] += r + r * np.cos(np.pi + 0.15 * a * 2 * np.pi)
                bc[i, 2] -= r * np.sin(0.15 * a * 2 * np.pi)
            else:
                r = 0.15 * mid[1]
                bc[i, 2] += r + r * np.cos(np.pi + 0.35 * a * 2 * np.pi)
                bc[i, 0] += r * np.sin(0.35 * a * 2 * np.pi)
        np.testing.assert_allclose(s.targets(k / 29), bc, rtol=0, atol=1e-15)


def test_max_planck_is_libigl_tutorial_401_deformation_field():
    """The scene's result is V + igl.harmonic(V, F, b, bc - V[b], 2) (NOTES.md section 2)."""
    import igl

    from arap_gle.scene.runner import run_scene
    from arap_gle.scene import load_scene

    s = load_scene(SCENES / "max_planck.toml")
    V, F = s.mesh.V, s.mesh.F
    S = igl.readDMAT(str(SHARED_MESHES / "decimated-max-selection.dmat")).ravel()
    b = np.flatnonzero(S >= 0)
    bc = V[b].copy()
    bc[S[b] == 1] += [0, -50, 0]
    bc[S[b] == 2] += [0, 0, -25]
    ref = V + igl.harmonic(V, F, b.astype(np.int64), bc - V[b], 2)
    U = run_scene(s, progress=False).frames_U[-1]
    assert np.max(np.linalg.norm(U - ref, axis=1)) <= 1e-9 * s.mesh.bbox_diagonal
