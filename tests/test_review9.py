"""Session 9's review: bugs found where features meet, one test each."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import SCENES

from arap_gle.scene.loader import load_scene
from arap_gle.study import sweep as sw


def test_a_sweep_keeps_the_scenes_intrinsic_laplacian(tmp_path):
    """``[mesh] laplacian = "intrinsic"`` reaches the sweep's runs (the sweep's scene kept V and
    F only, so every run of bar_jittered_intrinsic.toml was the cotan problem, and its row's
    ``laplacian`` said so), the saved scene and the fingerprint (a cotan scene of the same
    mesh is another scene)."""
    path = SCENES / "bar_jittered_intrinsic.toml"
    assert load_scene(path).mesh.laplacian == "intrinsic"
    scene = sw.prepare_scene(str(path), path, 2)
    assert scene.mesh().laplacian == "intrinsic"
    back = sw.load_scene_file(sw.save_scene(tmp_path, scene))
    assert back.mesh().laplacian == "intrinsic" and back.fingerprint == scene.fingerprint
    cot = sw.prepare_scene(str(SCENES / "bar_jittered.toml"), SCENES / "bar_jittered.toml", 2)
    assert cot.mesh().laplacian == "cotan" and np.array_equal(cot.V, scene.V)
    assert cot.fingerprint != scene.fingerprint
