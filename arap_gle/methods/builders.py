"""The built-in methods of the registry (:mod:`arap_gle.methods.registry`): for each, a
``build(mesh, params, roi=None)`` that validates ``params`` in place (defaults already
filled) and returns ``begin(handles, targets, init=None)``, which starts an edit and returns
a run (:mod:`arap_gle.methods.runs`: ``step``, ``run``, ``result``, ``U``, ``done``). With a
region of interest every method keeps the vertices outside it at rest."""
from __future__ import annotations

import numpy as np

from ..gle import GLEProblem
from ..handles import check_handles
from ..kernels.spec import make_kernel, normalize
from ..mesh.roi import resolve_roi
from ..result import HARD_TOL, EditResult
from ..validate import check_accelerate, check_bool, check_choice, check_number
from .arap import ARAP_ITERATIONS, ARAP_TOL, arap_run, check_init
from .arap_energy import ENERGIES, arap_energy, default_energy
from .editor import ENRICH_ROUNDS, ENRICH_TOL, STEPS, Editor
from .subspace import HANDLE_FUNCTIONS
from .libigl_arap import libigl_arap_run
from .linear import dirichlet_displacement, dirichlet_kind, eliminates, gradient_editing, naive_laplacian
from .roi_energy import roi_arap_energy
from .runs import DirectRun

__all__ = ["BUILTIN"]


def _number(p, key, lo=0.0, integer=False):
    p[key] = check_number(p[key], f"method parameter {key!r}", lo=lo, integer=integer)
    return p[key]


def _iterative(p):
    """Validate the parameters shared by the ARAP methods (in place)."""
    _number(p, "iterations", 0, integer=True)
    _number(p, "tol", 0.0)
    check_choice(p["energy"], ENERGIES, "method parameter 'energy'")
    if "accelerate" in p:
        check_accelerate(p["accelerate"], "method parameter 'accelerate'")


def _accelerate(p):
    return check_accelerate(p.get("accelerate"))


def _residual(U, H, C):
    # a planar mesh given as n x 2 has n x 2 results and (padded) n x 3 targets
    return float(np.linalg.norm(U[H] - C[:, :U.shape[1]], axis=1).max())


def _direct(mesh, U, H, C, reason="direct solve", roi=None, start=None, hard=False):
    """The result of a direct solve (``stop = "direct"``), with the (spokes-and-rims) ARAP
    energy of ``U`` (of the whole mesh, also with an ROI, where only the ROI's terms are
    evaluated); the spokes energy on a mesh with the intrinsic Laplacian, which has no rims
    (:func:`~arap_gle.methods.arap_energy.check_rims`). A solve whose ``U`` is not finite is
    not handed back: the result is then ``start`` (the warm start or the rest pose) with
    ``stop = "non-finite"``. With ``hard`` handles (γ = 0), a result with a handle farther than
    :data:`~arap_gle.result.HARD_TOL` of the diagonal from its target (a singular system
    solved in least squares) is ``stop = "handles-missed"``: failed, not converged."""
    if not np.all(np.isfinite(U)):
        U0 = mesh.V.copy() if start is None else np.array(start, dtype=np.float64)
        bad = int(np.flatnonzero(~np.isfinite(U).all(axis=1))[0])
        U0 = mesh.output(U0)  # n x 2 on a mesh given as n x 2, as every method's result
        return EditResult(U=U0, energies=[], handle_residual=_residual(U0, H, C), iterations=1,
                          converged=False, stop="non-finite",
                          reason=f"{reason}: the solution is not finite (vertex {bad} first); "
                                 "the result is the start")
    energy = default_energy(mesh)  # spokes and rims; spokes (intrinsic L); elements (tets)
    E = arap_energy(mesh, energy)(U) if roi is None else \
        roi_arap_energy(roi, energy)(U[roi.vertices])
    U = mesh.output(U)  # n x 2 on a mesh given as n x 2 (the gle method's solve is n x 3)
    res = _residual(U, H, C)
    if hard and not res <= HARD_TOL * mesh.bbox_diagonal:
        return EditResult(U=U, energies=[E], handle_residual=res, iterations=1, converged=False,
                          reason=f"{reason}: hard handles missed: the farthest is {res:.3g} from its "
                                 f"target ({res / mesh.bbox_diagonal:.2g} of the diagonal, more than "
                                 f"{HARD_TOL:g})", stop="handles-missed", residuals=[res])
    return EditResult(U=U, energies=[E], handle_residual=res, iterations=1, converged=True,
                      reason=f"{reason} (energy: {energy.replace('_', '-')} ARAP energy of the result)",
                      stop="direct", residuals=[res])


def _targets_when_every_vertex_is_hard(mesh, gamma, begin):
    """``begin(H, C, init)`` on validated handles, except that with hard constraints (γ = 0)
    on every vertex nothing is free and the result is the targets, exactly (the GLE system
    would be n×n and dense for nothing)."""
    def checked(handles, targets, init=None):
        H, C = check_handles(mesh, handles, targets)
        if gamma != 0 or H.size != mesh.n:
            return begin(H, C, init)
        U = np.empty_like(mesh.V)
        U[H] = C
        return DirectRun(lambda: _direct(mesh, U, H, C, "every vertex is a handle with a hard "
                                         "constraint: the result is the targets, nothing to solve"),
                         check_init(mesh, init))
    return checked


def _linear(kind):
    fn = naive_laplacian if kind == "bilaplacian" else gradient_editing

    def build(mesh, p, roi=None):
        _number(p, "gamma", 0.0)
        roi = resolve_roi(mesh, roi)

        def begin(handles, targets, init=None):
            H, C = check_handles(mesh, handles, targets)
            U0 = check_init(mesh, init)
            return DirectRun(lambda: _direct(mesh, fn(mesh, H, C, gamma=p["gamma"], roi=roi), H, C,
                                             roi=roi, start=U0, hard=p["gamma"] == 0), U0)
        return begin
    return build


def _dynamics(p):
    """The method parameter ``dynamics`` (a scene's ``[dynamics]`` table: ``h``, ``gravity``,
    ``stiffness``, ``mass``) as a :class:`~arap_gle.methods.dynamics.Dynamics` of this solver
    (its state is the frames' time: each solve one time step), or None."""
    d = p.get("dynamics")
    if d is None:
        return None
    from .dynamics import Dynamics
    if isinstance(d, Dynamics):
        return d
    if not isinstance(d, dict):
        raise ValueError(f"method parameter 'dynamics' must be a table (h, gravity, stiffness, mass), got {d!r}")
    unknown = set(d) - {"h", "gravity", "stiffness", "mass"}
    if unknown or "h" not in d:
        raise ValueError(f"method parameter 'dynamics' takes h (required), gravity, stiffness, mass; "
                         f"got {sorted(d)}")
    return Dynamics(**d)


def _arap(mesh, p, roi=None):
    _iterative(p)
    roi = resolve_roi(mesh, roi)

    start = _start(p)
    dyn = _dynamics(p)
    sw = p.get("smooth_weight", 0.0)

    def begin(handles, targets, init=None):
        return arap_run(mesh, handles, targets, energy=p["energy"], iterations=p["iterations"],
                        tol=p["tol"], init=init if start is None else start,
                        accelerate=_accelerate(p), roi=roi, dynamics=dyn, smooth_weight=sw)
    return begin


def _libigl_arap(mesh, p, roi=None):
    _iterative(p)
    roi = resolve_roi(mesh, roi)

    def begin(handles, targets, init=None):
        return libigl_arap_run(mesh, handles, targets, energy=p["energy"], iterations=p["iterations"],
                               tol=p["tol"], init=init, roi=roi)
    return begin


def _gle(mesh, p, roi=None):
    p["kernel"] = normalize(p["kernel"])
    _number(p, "gamma", 0.0)
    check_bool(p["null_space"], "method parameter 'null_space'")
    roi = resolve_roi(mesh, roi)
    kernel = make_kernel(mesh, p["kernel"], roi=roi)
    state = {}

    # many hard handles with an exact kernel: the Dirichlet problem GLE solves, the handles
    # eliminated (one factorisation of Q_ff) instead of the dense K[H, H] system
    dirichlet = dirichlet_kind(kernel, roi) if p["gamma"] == 0 and p["null_space"] else None

    def compute(H, C, U0):
        if dirichlet is not None and eliminates(H.size):
            U = mesh.V + dirichlet_displacement(mesh, dirichlet, H, C, roi)
            if roi is not None:
                U[roi.fixed] = mesh.V[roi.fixed]
            return _direct(mesh, U, H, C, roi=roi, start=U0, hard=True)
        key = H.tobytes()
        if state.get("key") != key:  # frames with the same handles reuse the factored system
            state["prob"], state["key"] = GLEProblem(kernel, H, p["gamma"], None, p["null_space"]), key
        U = mesh.V + state["prob"].solve(C - mesh.V[H])
        if roi is not None:
            U[roi.fixed] = mesh.V[roi.fixed]
        return _direct(mesh, U, H, C, roi=roi, start=U0, hard=p["gamma"] == 0)

    def begin(H, C, init=None):
        U0 = check_init(mesh, init)
        return DirectRun(lambda: compute(H, C, U0), U0)
    begin = _targets_when_every_vertex_is_hard(mesh, p["gamma"], begin)
    begin.state = {"kernel": kernel}
    return begin


def _arap_gle(mesh, p, roi=None):
    _iterative(p)
    p["kernel"] = normalize(p["kernel"])
    _number(p, "gamma", 0.0)
    roi = resolve_roi(mesh, roi)
    check_choice(p["step"], STEPS, "method parameter 'step'")
    _number(p, "lifted", 0, integer=True)
    _number(p, "enrich", 0, integer=True)
    _number(p, "enrich_tol", 0.0)
    hf = p["handle_functions"]
    if isinstance(hf, str):
        hf = [hf]
    if hf is not None and not isinstance(hf, (list, tuple)):
        raise ValueError(f"method parameter 'handle_functions' must be a list, a subset of "
                         f"{list(HANDLE_FUNCTIONS)}, got {hf!r}")
    for f in hf or ():
        check_choice(f, HANDLE_FUNCTIONS, "method parameter 'handle_functions' entry")
    p["handle_functions"] = list(hf)
    lifted = p["lifted"]
    if p["kernel"]["type"] == "local-wavelets" and lifted == 30 and list(hf) == list(HANDLE_FUNCTIONS):
        # the defaults are global functions that would spread a local frame's edit: a
        # local-wavelets kernel's defaults are none (scenes/README.md)
        lifted, hf = 0, ()
    dyn = _dynamics(p)
    # with dynamics the editor takes its default kernel (the exact gradient one), made by it
    kernel = None if dyn is not None and p["kernel"] == normalize(None) else \
        make_kernel(mesh, p["kernel"], roi=roi)
    editor = Editor(mesh, kernel, energy=p["energy"], gamma=p["gamma"],
                    accelerate=_accelerate(p), roi=roi, step=p["step"], lifted=int(lifted),
                    handle_functions=tuple(hf), dynamics=dyn, smooth_weight=p.get("smooth_weight", 0.0),
                    enrich=int(p["enrich"]), enrich_tol=float(p["enrich_tol"]))
    if editor.subspace is not None:
        # what the subspace step was built with (the report shows the parameters used)
        p["lifted"] = int(lifted)
        p["handle_functions"] = list(editor.subspace.handle_functions)

    start = _start(p)

    def begin(H, C, init=None):
        return editor.begin(H, C, iterations=p["iterations"], tol=p["tol"], init=init if start is None else start)
    begin = _targets_when_every_vertex_is_hard(mesh, p["gamma"], begin)
    begin.state = {"editor": editor, "kernel": editor.kernel}
    return begin


def _start(p):
    """The method parameter ``init`` (``"rest"`` or ``"rotations"``, optional): a named start
    that replaces the warm start of every solve (a frame loop's previous frame), or None."""
    if "init" not in p:
        return None
    from .arap import STARTS
    check_choice(p["init"], STARTS, "method parameter 'init'")
    return p["init"]


_ITER = {"energy": "spokes_and_rims", "iterations": 100, "tol": 0.0}

#: parameters the built-in methods accept without a default
OPTIONAL = {"arap": ("init", "dynamics", "smooth_weight"),
            "arap-gle": ("init", "dynamics", "smooth_weight")}

#: name → (build, defaults, description)
BUILTIN = {
    "naive-laplacian": (_linear("bilaplacian"), {"gamma": 0.0},
                        "bi-Laplacian editing of the displacement (hard constraints when gamma = 0)"),
    "gradient": (_linear("gradient"), {"gamma": 0.0}, "gradient (Poisson) editing of the displacement"),
    "arap": (_arap, {**_ITER, "iterations": ARAP_ITERATIONS, "tol": ARAP_TOL, "accelerate": "anderson"},
             "classic ARAP, hard constraints (Anderson-accelerated to tol by default)"),
    "libigl-arap": (_libigl_arap, dict(_ITER), "libigl's arap_solve (reference)"),
    "gle": (_gle, {"kernel": {"type": "exact", "penalty": "bilaplacian"}, "gamma": 0.0, "null_space": True},
            "Generalized Linear Editing with any kernel (paper §5-6)"),
    "arap-gle": (_arap_gle, {"kernel": {"type": "exact", "penalty": "gradient"}, "gamma": 0.0,
                             **_ITER, "accelerate": "anderson", "tol": 1e-6, "step": "auto",
                             "lifted": 30, "handle_functions": list(HANDLE_FUNCTIONS),
                             "enrich": ENRICH_ROUNDS, "enrich_tol": ENRICH_TOL},
                 "ARAP whose global step is GLE (the editor)"),
}
