"""The subspace step's enrichment is a method parameter (``enrich``, ``enrich_tol`` of
``arap-gle``), so a scene, a study or a sweep can set it; before it was an ``Editor``
argument only, so every scene ran with the defaults whatever it wrote."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import SCENES

from arap_gle.methods.editor import ENRICH_ROUNDS, ENRICH_TOL
from arap_gle.scene.loader import load_scene
from arap_gle.scene.solve import scene_solver
from arap_gle.study.sweep_spec import full_params

SUB = {"name": "arap-gle", "kernel": {"type": "spectral", "r": 30, "penalty": "gradient"},
       "step": "subspace", "iterations": 200, "tol": 1e-7}


def _solve(params):
    sc = load_scene(SCENES / "bumpy.toml")
    solver = scene_solver(sc, dict(params))
    res = solver.solve(sc.solver_handles(), sc.solver_targets(1.0))
    return solver, res


def test_the_defaults_are_the_editors():
    full = full_params({"name": "arap-gle"})
    assert full["enrich"] == ENRICH_ROUNDS and full["enrich_tol"] == ENRICH_TOL


def test_enrich_reaches_the_editor_and_changes_the_run():
    s0, r0 = _solve({**SUB, "enrich": 0})
    s1, r1 = _solve({**SUB, "enrich": 5, "enrich_tol": 1e-3})
    e0, e1 = s0.state["editor"], s1.state["editor"]
    assert (e0.enrich, e1.enrich, e1.enrich_tol) == (0, 5, 1e-3)
    # without enrichment the span stalls higher (bumpy's bend, session 8's review)
    assert r1.energy < r0.energy * (1 - 1e-4), (r0.energy, r1.energy)
    assert r0.handle_residual < 1e-10 and r1.handle_residual < 1e-10


@pytest.mark.parametrize("bad, key", [({"enrich": -1}, "enrich"), ({"enrich": 1.5}, "enrich"),
                                      ({"enrich_tol": -1e-3}, "enrich_tol")])
def test_bad_values_name_the_parameter(bad, key):
    sc = load_scene(SCENES / "bumpy.toml")
    with pytest.raises(ValueError, match=f"'{key}'"):
        scene_solver(sc, {**SUB, **bad})
