"""Regression cases of the shipped scenes, and the command that rewrites their expectations.

    python tests/update_expected.py                  # every case
    python tests/update_expected.py knight bumpy     # these cases
    python tests/update_expected.py 'knight*'        # the knight scene with every method tried on it

A case is a shipped scene run with overrides (``CASES``): the plain scene name runs the scene
as it is (fewer frames where it is long); ``"scene:label"`` runs the same scene with another
``[method]`` table, so that every method (and its kernels and acceleration) has a stored
result. For every case it prints how far the new result is from the stored one (the largest
vertex movement relative to the bounding-box diagonal, the energy, the handle residual and
the iteration count of the last frame) and writes ``tests/expected/<case>.npz`` (a ``:`` in the
name becomes ``__``). Review the printed changes before committing the new files.
"""
from __future__ import annotations

import fnmatch
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from arap_gle.scene.loader import load_scene  # noqa: E402
from arap_gle.scene.runner import run_scene  # noqa: E402

SCENES = REPO / "scenes"
EXPECTED = Path(__file__).resolve().parent / "expected"

#: Per case: the overrides of the scene before the ``:`` (or the whole name): ``frames``
#: (fewer frames where the scene is long) and ``method`` (a complete ``[method]`` table that
#: replaces the scene's). Every scenes/*.toml must have a plain case (its own name).
CASES = {
    "knight": {"frames": 3},
    "max_planck": {},
    "paper_fig1": {},
    "paper_fig2": {},
    "paper_fig3a": {},
    "paper_fig3b": {},
    "bar_twist": {},
    "bar_bend": {},
    "bar_jittered": {},
    "bar_jittered_intrinsic": {},
    "bumpy": {},
    # gradient (Poisson) editing, hard constraints
    "paper_fig2:gradient": {"method": {"name": "gradient"}},
    # GLE, the linear method with any kernel: soft constraints through the exact bi-Laplacian
    # kernel, and a truncated eigenbasis (40 pairs) on a mesh with no repeated eigenvalues
    "paper_fig1:gle-exact": {"method": {
        "name": "gle", "kernel": {"type": "exact", "penalty": "bilaplacian"}, "gamma": 1e-3}},
    "knight:gle-spectral": {"frames": 1, "method": {
        "name": "gle", "kernel": {"type": "spectral", "r": 40, "penalty": "bilaplacian"},
        "gamma": 1e-3}},
    # plain iterations (no acceleration, tol = 0: every frame runs its 100 iterations), as
    # libigl's arap_solve makes them: the iterate-by-iterate references
    "knight:arap-plain": {"frames": 3, "method": {
        "name": "arap", "iterations": 100, "tol": 0.0, "accelerate": "none"}},
    # the editor: with the exact gradient kernel it is classic ARAP (plain, tol = 0: iterate
    # by iterate the same as the "knight:arap-plain" case); a truncated gradient basis with
    # soft handles (step "auto": the subspace step); diffusion wavelets of the mesh operator
    # on the small sphere (also the subspace step by default)
    "knight:arap-gle-exact": {"frames": 3, "method": {
        "name": "arap-gle", "kernel": {"type": "exact", "penalty": "gradient"}, "iterations": 100,
        "tol": 0.0, "accelerate": "none"}},
    "knight:arap-gle-spectral": {"frames": 3, "method": {
        "name": "arap-gle", "kernel": {"type": "spectral", "r": 100, "penalty": "gradient"},
        "gamma": 1e-4, "iterations": 200, "tol": 1e-6}},
    "paper_fig1:arap-gle-wavelets": {"method": {
        "name": "arap-gle", "kernel": {"type": "wavelets", "operator": "mesh-linear", "penalty": ["alpha", 4.0]},
        "iterations": 30, "tol": 1e-6}},
    # the subspace step: r = 100 eigenvectors + lifted + handle functions, energy tolerance
    # (Anderson-accelerated by default: frames 1-3 converge after 10, 50, 130 iterations)
    "knight:arap-gle-subspace": {"frames": 3, "method": {
        "name": "arap-gle", "kernel": {"type": "spectral", "r": 100, "penalty": "gradient"},
        "step": "subspace", "iterations": 200, "tol": 1e-8}},
    # rotation-aware linear editing (issue 22): rotations propagated by the exact bi-Laplacian
    # kernel, one Poisson solve; direct, so every frame is its own edit
    "bar_bend:rotation-gle": {"frames": 3, "method": {
        "name": "rotation-gle", "kernel": {"type": "exact", "penalty": "bilaplacian"}}},
    "knight:libigl-arap": {"frames": 3, "method": {"name": "libigl-arap", "iterations": 100}},
    # Anderson-accelerated classic ARAP until converged (the default of the "arap" method,
    # spelled out): the stored iteration count is the acceleration's (tol = 1e-8 stops
    # frames 1 and 2 at 116 and 63 iterations; the relative changes before the stop stay at
    # least 1.1x above tol, the ones at the stop 0.4x, 0.7x)
    "bar_bend:anderson": {"frames": 3, "method": {
        "name": "arap", "iterations": 300, "tol": 1e-8, "accelerate": "anderson"}},
    "butterfly_global": {},
    "butterfly_roi": {},
    "butterfly_wavelets": {},
    "armadillo_arm": {},
    "icosphere_164k_roi": {},  # ~7 s: the 164k mesh is generated, the edit is on 5k vertices
    # a tet mesh (issue 24): volumetric ARAP with one rotation per tet, frames written as .mesh
    "tet_bar_bend": {},
    # a planar mesh (issue 24): 2 x 2 rotations, z = 0 kept; and the subspace step on it (the
    # coordinate functions that vanish on the plane left out, the x and y columns solved)
    "letter_l_bend": {},
    "letter_l_bend:arap-gle-subspace": {"method": {
        "name": "arap-gle", "kernel": {"type": "spectral", "r": 40, "penalty": "gradient"},
        "step": "subspace", "iterations": 300, "tol": 1e-8}},
    # ARAP dynamics: every frame a time step; and the same with the subspace step (the
    # inertia in its small system); a method override carries the scene's [dynamics] table
    "bar_gravity": {},
    "bar_gravity:arap-gle-subspace": {"method": {
        "name": "arap-gle", "kernel": {"type": "spectral", "r": 40, "penalty": "gradient"},
        "step": "subspace", "iterations": 50, "tol": 1e-6,
        "dynamics": {"h": 0.05, "gravity": [0.0, 0.0, -9.8], "stiffness": 1000.0}}},
}

#: Positions and the handle residual must agree to this fraction of the bounding-box
#: diagonal, the energy to this relative error: ``|ΔE| ≤ TOLERANCE · max(|E|, ENERGY_FLOOR · diag²)``;
#: the iteration count of the last frame exactly.
TOLERANCE = 1e-6

#: Below ``ENERGY_FLOOR · diag²`` an energy is compared absolutely. An ARAP energy is a sum
#: of terms of the size of the squared edges whose near-cancellation leaves an absolute
#: round-off of about ``1e-13 · diag²`` (measured: the energy of the rest pose is 1e-14 to
#: 1.4e-13 · diag² on the icosphere, the knight, bumpy and the bar), so a relative test
#: is meaningless for energies that small; with this floor the absolute allowance,
#: ``TOLERANCE · ENERGY_FLOOR · diag² = 1e-12 · diag²``, stays ten times above that noise.
#: Every stored energy is far above the floor (the smallest is 0.07 · diag²).
ENERGY_FLOOR = 1e-6


def scene_of(case: str) -> str:
    """The scene a case runs: the part of its name before ``:``."""
    return case.split(":", 1)[0]


def expected_path(case: str) -> Path:
    return EXPECTED / f"{case.replace(':', '__')}.npz"


def run_case(case: str) -> dict:
    """Run case ``case`` of CASES; the values the test compares."""
    overrides = CASES[case]
    scene = load_scene(SCENES / f"{scene_of(case)}.toml")
    if "method" in overrides:
        scene.method = dict(overrides["method"])
    t0 = time.perf_counter()
    run = run_scene(scene, progress=False, frames=overrides.get("frames"))
    secs = time.perf_counter() - t0
    last = run.report["frames"][-1]
    energy = last["energy"]
    settings = {"overrides": overrides, "method": run.report["method"]["parameters"],
                "frames": run.report["frame_count"]}
    return {
        "positions": run.frames_U[-1],
        "energy": np.nan if energy is None else float(energy),
        "residual": float(last["handle_residual"]),
        "iterations": int(last["iterations"]),
        "diagonal": float(scene.mesh.bbox_diagonal),
        "settings": json.dumps(settings, sort_keys=True),
        "seconds": secs,
    }


def load_expected(case: str):
    p = expected_path(case)
    if not p.is_file():
        return None
    with np.load(p, allow_pickle=False) as z:
        return {k: (z[k].item() if z[k].ndim == 0 else z[k]) for k in z.files}


def compare(new: dict, old: dict) -> dict:
    """Differences between two results, in the units of the test's tolerances."""
    diag = new["diagonal"]
    if old is None or old["positions"].shape != new["positions"].shape:
        return {"position": np.inf, "energy": np.inf, "residual": np.inf, "iterations": np.inf}
    dpos = float(np.max(np.linalg.norm(new["positions"] - old["positions"], axis=1))) / diag
    e_new, e_old = new["energy"], old["energy"]
    if np.isnan(e_new) and np.isnan(e_old):
        de = 0.0
    else:
        de = abs(e_new - e_old) / max(abs(e_old), ENERGY_FLOOR * diag**2)
        de = np.inf if np.isnan(de) else de  # one of them NaN
    dres = abs(new["residual"] - old["residual"]) / diag
    dit = abs(int(new["iterations"]) - int(old["iterations"]))
    return {"position": dpos, "energy": de, "residual": dres, "iterations": dit}


def save(case: str, result: dict):
    EXPECTED.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(
        expected_path(case), positions=result["positions"], energy=result["energy"],
        residual=result["residual"], iterations=result["iterations"],
        diagonal=result["diagonal"], settings=result["settings"])


def select_cases(patterns) -> list:
    """The cases named by ``patterns`` (names or shell patterns); all cases for none."""
    if not patterns:
        return sorted(CASES)
    out = []
    for pat in patterns:
        hits = sorted(c for c in CASES if fnmatch.fnmatchcase(c, pat))
        if not hits:
            raise KeyError(pat)
        out += [c for c in hits if c not in out]
    return out


def check_cases() -> list:
    """Problems with CASES: a shipped scene with no plain case, a case of no shipped scene."""
    scenes = sorted(p.stem for p in SCENES.glob("*.toml"))
    problems = [f"scene {s}.toml has no case {s!r}" for s in scenes if s not in CASES]
    problems += [f"case {c!r} runs {scene_of(c)}.toml, which is not in scenes/"
                 for c in CASES if scene_of(c) not in scenes]
    return problems


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    dry = "--dry-run" in argv  # print the changes, write nothing
    argv = [a for a in argv if a != "--dry-run"]
    problems = check_cases()
    try:
        cases = select_cases(argv)
    except KeyError as exc:
        problems.append(f"no case matches {exc.args[0]!r}")
    if problems:
        print("; ".join(problems) + " (edit CASES in tests/update_expected.py)")
        return 2
    for case in cases:
        new = run_case(case)
        old = load_expected(case)
        d = compare(new, old)
        if old is None:
            what = "new"
        else:
            what = (f"max position change {d['position']:.3g} of the diagonal, energy "
                    f"{old['energy']:.10g} -> {new['energy']:.10g} (relative {d['energy']:.3g}), "
                    f"residual {old['residual']:.3g} -> {new['residual']:.3g}, iterations "
                    f"{old['iterations']} -> {new['iterations']}")
            if old["settings"] != new["settings"]:
                what += f"; settings changed: {old['settings']} -> {new['settings']}"
        print(f"{case}: {what} ({new['iterations']} iterations in the last frame, "
              f"{new['seconds']:.1f} s)", flush=True)
        if not dry:
            save(case, new)
    return 0


if __name__ == "__main__":
    sys.exit(main())
