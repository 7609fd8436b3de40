"""Regression settings for the shipped scenes, and the command that rewrites their expectations.

    python tests/update_expected.py            # every scene in scenes/
    python tests/update_expected.py knight bumpy

For every scene it runs the settings in ``CASES``, prints how far the new result is from
the stored one (the largest vertex movement relative to the bounding-box diagonal, the
energy and the handle residual) and writes ``tests/expected/<scene>.npz``. Review the
printed changes before committing the new files.
"""
from __future__ import annotations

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

#: Per scene: run_scene overrides used by the regression test (fewer frames where the
#: scene is long). Every scenes/*.toml must have an entry.
CASES = {
    "knight": {"frames": 3},
    "max_planck": {},
    "paper_fig1": {},
    "paper_fig2": {},
    "paper_fig3a": {},
    "paper_fig3b": {},
    "bar_twist": {},
    "bar_bend": {},
    "bumpy": {},
    "butterfly_global": {},
    "butterfly_roi": {},
    "butterfly_wavelets": {},
    "armadillo_arm": {},
    "icosphere_164k_roi": {},  # ~7 s: the 164k mesh is generated, the edit is on 5k vertices
}

#: Positions and the handle residual must agree to this fraction of the bounding-box
#: diagonal; the energy to this relative error (or this times diagonal² near zero).
TOLERANCE = 1e-6


def run_case(stem: str) -> dict:
    """Run scene ``stem`` with its CASES settings; the values the test compares."""
    scene = load_scene(SCENES / f"{stem}.toml")
    t0 = time.perf_counter()
    run = run_scene(scene, progress=False, **CASES[stem])
    secs = time.perf_counter() - t0
    last = run.report["frames"][-1]
    energy = last["energy"]
    settings = {"overrides": CASES[stem], "method": run.report["method"]["parameters"],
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


def load_expected(stem: str):
    p = EXPECTED / f"{stem}.npz"
    if not p.is_file():
        return None
    with np.load(p, allow_pickle=False) as z:
        return {k: (z[k].item() if z[k].ndim == 0 else z[k]) for k in z.files}


def compare(new: dict, old: dict) -> dict:
    """Differences between two results, in the units of the test's tolerances."""
    diag = new["diagonal"]
    if old is None or old["positions"].shape != new["positions"].shape:
        return {"position": np.inf, "energy": np.inf, "residual": np.inf}
    dpos = float(np.max(np.linalg.norm(new["positions"] - old["positions"], axis=1))) / diag
    e_new, e_old = new["energy"], old["energy"]
    if np.isnan(e_new) and np.isnan(e_old):
        de = 0.0
    else:
        de = abs(e_new - e_old) / max(abs(e_old), diag**2)
    dres = abs(new["residual"] - old["residual"]) / diag
    return {"position": dpos, "energy": de, "residual": dres}


def save(stem: str, result: dict):
    EXPECTED.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(
        EXPECTED / f"{stem}.npz", positions=result["positions"], energy=result["energy"],
        residual=result["residual"], iterations=result["iterations"],
        diagonal=result["diagonal"], settings=result["settings"])


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    stems = argv or sorted(CASES)
    unknown = [s for s in stems if s not in CASES]
    missing = sorted(p.stem for p in SCENES.glob("*.toml") if p.stem not in CASES)
    if unknown or missing:
        print(f"not in CASES: {', '.join(unknown + missing)} (add them to tests/update_expected.py)")
        return 2
    for stem in stems:
        new = run_case(stem)
        old = load_expected(stem)
        d = compare(new, old)
        if old is None:
            what = "new"
        else:
            what = (f"max position change {d['position']:.3g} of the diagonal, energy "
                    f"{old['energy']:.10g} -> {new['energy']:.10g}, residual "
                    f"{old['residual']:.3g} -> {new['residual']:.3g}")
            if old["settings"] != new["settings"]:
                what += f"; settings changed: {old['settings']} -> {new['settings']}"
        print(f"{stem}: {what} ({new['iterations']} iterations in the last frame, "
              f"{new['seconds']:.1f} s)")
        save(stem, new)
    return 0


if __name__ == "__main__":
    sys.exit(main())
