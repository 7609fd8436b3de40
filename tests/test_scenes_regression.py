"""Every shipped scene is a regression test.

Each scene in ``scenes/`` is run with the settings in ``update_expected.CASES`` (fewer frames
for the long ones) and its last frame is compared with ``tests/expected/<scene>.npz``:

- every vertex position within 1e-6 of the bounding-box diagonal,
- the handle residual within 1e-6 of the diagonal,
- the final ARAP energy within a relative 1e-6 (absolute 1e-6·diagonal² near zero).

After an intended change, rewrite the expectations with ``python tests/update_expected.py``
(it prints what changed per scene) and commit the new ``.npz`` files.
"""
from __future__ import annotations

import numpy as np
import pytest

from conftest import SCENES, SHARED_MESHES
from update_expected import CASES, TOLERANCE, compare, load_expected, run_case

UPDATE = "python tests/update_expected.py"


def test_every_shipped_scene_has_a_case_and_an_expectation():
    stems = sorted(p.stem for p in SCENES.glob("*.toml"))
    assert stems == sorted(CASES), f"scenes and update_expected.CASES differ: {stems} vs {sorted(CASES)}"
    missing = [s for s in stems if load_expected(s) is None]
    assert not missing, f"no stored expectation for {missing}: run {UPDATE} {' '.join(missing)}"


@pytest.mark.parametrize("stem", sorted(CASES))
def test_scene_matches_stored_expectation(stem):
    old = load_expected(stem)
    if old is None:
        pytest.fail(f"no tests/expected/{stem}.npz: run {UPDATE} {stem}")
    new = run_case(stem)
    assert new["settings"] == old["settings"], (
        f"{stem}: the settings changed since the expectation was stored "
        f"({old['settings']} -> {new['settings']}); if intended, run {UPDATE} {stem}")
    assert np.all(np.isfinite(new["positions"]))
    d = compare(new, old)
    msg = (f"{stem}: max position change {d['position']:.3g}, residual change {d['residual']:.3g} "
           f"(of the diagonal), relative energy change {d['energy']:.3g}; tolerance {TOLERANCE}; "
           f"if intended, run {UPDATE} {stem}")
    assert d["position"] <= TOLERANCE, msg
    assert d["residual"] <= TOLERANCE, msg
    assert d["energy"] <= TOLERANCE, msg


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
