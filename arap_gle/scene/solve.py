"""One way from a scene to a solve: the solver of a scene (its region of interest, its
method and every option) and the frame loop. ``arap-gle run`` (:func:`arap_gle.scene.run_scene`),
the viewer's session, ``study compare``, reports and sweeps all call these, so a scene's
``[roi]`` and method reach every one of them alike.

What a frame's outcome is comes from the result's structured stop
(:attr:`arap_gle.result.EditResult.stop`), never from its ``reason`` text:
:func:`frame_status` is ``"failed"`` (diverging / non-finite: its shape is not a result),
``"not-converged"`` (the iteration budget ran out before the tolerance) or ``"ok"``.

Examples
--------
>>> from arap_gle.scene.data import shipped_scene
>>> from arap_gle.scene.loader import load_scene
>>> sc = load_scene(shipped_scene("knight"))
>>> solver = scene_solver(sc, {"name": "arap", "iterations": 3, "tol": 0.0})
>>> frames = solve_frames(solver, sc.solver_handles(), [sc.solver_targets(1.0)])
>>> [(res.iterations, bool(res.handle_residual < 1e-12)) for res, _ in frames]
[(3, True)]
>>> from arap_gle.result import EditResult
>>> [frame_status(EditResult(U=sc.mesh.V, stop=s)) for s in ("energy", "no-tolerance", "iterations", "diverging")]
['ok', 'ok', 'not-converged', 'failed']
"""
from __future__ import annotations

import time
import warnings

import numpy as np

from ..errors import HandleError, MeshError, RoiError, SceneError
from ..methods import registry
from .roi import method_on_roi

__all__ = ["solver_for", "scene_solver", "solve_frames", "frame_status", "FRAME_STATUSES", "laplacian_of"]

#: what :func:`frame_status` says of a frame's result
FRAME_STATUSES = ("ok", "not-converged", "failed")


def solver_for(mesh, params: dict, roi=None):
    """The solver of the method ``params`` (a ``[method]`` table with ``name``) on ``mesh``,
    bound to the region of interest ``roi`` (an :class:`~arap_gle.mesh.roi.ROI` or ``None``)
    as scenes define it (:func:`arap_gle.scene.roi.method_on_roi`).

    Raises
    ------
    ValueError
        From :func:`arap_gle.methods.registry.make_solver` (unknown method or parameter, bad value).
    """
    if roi is None:
        return registry.make_solver(mesh, dict(params))
    return registry.make_solver(mesh, method_on_roi(dict(params), roi), roi=roi)


#: the methods that run ARAP dynamics (a scene's ``[dynamics]`` table)
DYNAMICS_METHODS = ("arap", "arap-gle")


def with_dynamics(params: dict, dynamics, where: str = "") -> dict:
    """``params`` (a ``[method]`` table with ``name``) with a scene's ``[dynamics]`` table as
    its ``dynamics`` parameter, unless it has its own: every path from a scene to a solve
    (run, study, report, sweep, the viewer; the reference ARAP too) runs the scene's time
    steps, never a static edit in their place.

    Raises
    ------
    SceneError
        ``dynamics`` given and the method runs no dynamics (``where`` names the scene).
    """
    if dynamics is None or "dynamics" in params:
        return params
    name = params.get("name")
    if name not in DYNAMICS_METHODS:
        raise SceneError(f"{where}the scene has [dynamics] (its frames are time steps), which method "
                         f"\"{name}\" does not run: use one of {', '.join(DYNAMICS_METHODS)}")
    return {**params, "dynamics": dict(dynamics)}


def scene_solver(scene, params: dict | None = None):
    """The solver of ``scene`` for the method ``params`` (default: the scene's ``[method]``),
    on the scene's mesh and region of interest. Its handles and targets are
    ``scene.solver_handles()`` and ``scene.solver_targets(t)``.

    Raises
    ------
    SceneError (or the MeshError / HandleError / RoiError raised), naming the scene file and
    the method.
    """
    params = dict(scene.method if params is None else params)
    params = with_dynamics(params, getattr(scene, "dynamics", None), f"{scene.path}: ")
    try:
        return solver_for(scene.mesh, params, scene.roi)
    except ValueError as exc:
        raise prefixed(exc, f"{scene.path}: [method] \"{params.get('name')}\": ") from exc


def prefixed(exc: ValueError, prefix: str) -> ValueError:
    """``exc`` again with ``prefix`` in front of its message (unless it starts with it), of its
    own type when it is one of arap-gle's, else a SceneError."""
    cls = type(exc) if isinstance(exc, (SceneError, MeshError, HandleError, RoiError)) else SceneError
    msg = str(exc)
    return cls(msg if msg.startswith(prefix) else f"{prefix}{msg}")


def frame_status(res) -> str:
    """``"failed"`` when the solve diverged or went non-finite (``res.failed``),
    ``"not-converged"`` when it stopped at its iteration budget (``res.stop ==
    "iterations"``), else ``"ok"`` (converged, a direct solve, a run without a tolerance)."""
    if bool(getattr(res, "failed", False)):
        return "failed"
    if getattr(res, "stop", "") == "iterations":
        return "not-converged"
    return "ok"


def solve_frames(solver, handles, targets, on_frame=None, stop_on_failure=False):
    """Solve a sequence of frames, each warm-started from the previous result (frame 0 from
    the rest pose): what ``run_scene``, reports and sweeps run.

    Parameters
    ----------
    solver : Solver (:func:`scene_solver`, :func:`solver_for`)
    handles : (l,) int array
    targets : list of (l, 3) arrays, one per frame
    on_frame : callable ``(k, result, seconds)``, optional, called after every frame
    stop_on_failure : bool
        End the sequence after the first frame whose result failed (:func:`frame_status`);
        otherwise the next frame starts from the failed frame's result (its best iterate).

    Returns
    -------
    list of ``(EditResult, seconds)``; a frame that raises ends the sequence (the
    exception propagates after ``on_frame`` was called for the frames before it).

    Numerical warnings of the solve (numpy's, Anderson's) are not printed: the result's
    ``stop`` says what happened.
    """
    out, U = [], None
    for k, C in enumerate(targets):
        t = time.perf_counter()
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore", RuntimeWarning)
            res = solver.solve(handles, C, init=None if U is None else U.copy())
        secs = time.perf_counter() - t
        out.append((res, secs))
        if on_frame is not None:
            on_frame(k, res, secs)
        if stop_on_failure and frame_status(res) == "failed":
            break
        U = np.asarray(res.U, dtype=np.float64)
    return out


def laplacian_of(mesh) -> str:
    """The Laplacian the mesh's operators use (``"cotan"`` or ``"intrinsic"``)."""
    return str(getattr(mesh, "laplacian", "cotan"))
