"""The editing methods by name, as scenes and the command line use them.

``make_solver(mesh, {"name": ..., parameters...})`` returns an object whose
``solve(handles, targets, init=None)`` gives an :class:`~arap_gle.result.EditResult`.
Each method declares the parameters it accepts (``METHODS[name].keys``) and their
defaults; later methods register themselves with :func:`register`.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .arap_energy import arap_energy
from .result import EditResult

__all__ = ["METHODS", "MethodSpec", "make_solver", "register"]


@dataclass
class MethodSpec:
    name: str
    build: object  # callable(mesh, params) -> solve(handles, targets, init) -> EditResult
    defaults: dict = field(default_factory=dict)
    doc: str = ""

    @property
    def keys(self) -> set:
        return set(self.defaults) | {"name"}


METHODS: dict[str, MethodSpec] = {}


def register(name, build, defaults, doc=""):
    METHODS[name] = MethodSpec(name, build, dict(defaults), doc)


class Solver:
    """A method bound to a mesh and parameters; keeps what it precomputes between solves."""

    def __init__(self, mesh, spec: MethodSpec, params: dict):
        self.mesh, self.spec, self.params = mesh, spec, params
        self._solve = spec.build(mesh, params)

    @property
    def name(self):
        return self.spec.name

    def solve(self, handles, targets, init=None) -> EditResult:
        return self._solve(handles, targets, init)


def make_solver(mesh, params: dict) -> Solver:
    """Bind the method ``params["name"]`` with its parameters (defaults filled) to ``mesh``.

    Raises
    ------
    ValueError
        Unknown method name, unknown parameter, or a bad value.
    """
    params = dict(params)
    name = params.pop("name", None)
    if name not in METHODS:
        import difflib
        near = difflib.get_close_matches(str(name), METHODS, n=1)
        hint = f" (did you mean {near[0]!r}?)" if near else ""
        raise ValueError(f"unknown method {name!r}{hint}; known methods: {', '.join(sorted(METHODS))}")
    spec = METHODS[name]
    unknown = set(params) - spec.keys
    if unknown:
        import difflib
        k = sorted(unknown)[0]
        near = difflib.get_close_matches(k, spec.keys, n=1)
        hint = f" (did you mean {near[0]!r}?)" if near else ""
        raise ValueError(f"unknown parameter {k!r} for method {name!r}{hint}; "
                         f"accepted: {', '.join(sorted(spec.keys - {'name'}))}")
    full = dict(spec.defaults)
    full.update(params)
    full = {"name": name, **full}
    return Solver(mesh, spec, full)


def _number(p, key, lo=0.0, integer=False):
    v = p[key]
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise ValueError(f"method parameter {key!r} must be a number, got {v!r}")
    if not np.isfinite(float(v)):
        raise ValueError(f"method parameter {key!r} must be finite, got {v!r}")
    if integer and float(v) != int(v):
        raise ValueError(f"method parameter {key!r} must be a whole number, got {v!r}")
    v = int(v) if integer else float(v)
    if not np.isfinite(v) or v < lo:
        raise ValueError(f"method parameter {key!r} must be finite and >= {lo:g}, got {v!r}")
    return v


def _choice(p, key, choices):
    v = p[key]
    if v not in choices:
        raise ValueError(f"method parameter {key!r} must be one of {', '.join(map(repr, choices))}, got {v!r}")
    return v


def _iterative(p):
    """Validate the parameters shared by the ARAP methods (in place)."""
    from .arap_energy import ENERGIES
    p["iterations"] = _number(p, "iterations", 0, integer=True)
    p["tol"] = _number(p, "tol", 0.0)
    _choice(p, "energy", ENERGIES)
    if "accelerate" in p:
        _choice(p, "accelerate", ("", "none", "anderson"))


def _residual(U, H, C):
    return float(np.linalg.norm(U[H] - C, axis=1).max())


def _linear(kind):
    def build(mesh, p):
        from .handles import check_handles
        from .linear import gradient_editing, naive_laplacian
        fn = naive_laplacian if kind == "bilaplacian" else gradient_editing
        p["gamma"] = _number(p, "gamma", 0.0)

        def solve(handles, targets, init=None):
            H, C = check_handles(mesh, handles, targets)
            U = fn(mesh, H, C, gamma=p["gamma"])
            return EditResult(U=U, energies=[arap_energy(mesh, "spokes_and_rims")(U)],
                              handle_residual=_residual(U, H, C), iterations=1, converged=True,
                              reason="direct solve (energy: spokes-and-rims ARAP energy of the result)")
        return solve
    return build


def _arap(mesh, p):
    from .arap import arap
    _iterative(p)

    def solve(handles, targets, init=None):
        return arap(mesh, handles, targets, energy=p["energy"], iterations=int(p["iterations"]),
                    tol=float(p["tol"]), init=init,
                    accelerate=None if p["accelerate"] in ("", "none") else p["accelerate"])
    return solve


def _libigl_arap(mesh, p):
    from .libigl_arap import libigl_arap
    _iterative(p)

    def solve(handles, targets, init=None):
        return libigl_arap(mesh, handles, targets, energy=p["energy"],
                           iterations=int(p["iterations"]), tol=float(p["tol"]), init=init)
    return solve


register("naive-laplacian", _linear("bilaplacian"), {"gamma": 0.0},
         "bi-Laplacian editing of the displacement (hard constraints when gamma = 0)")
register("gradient", _linear("gradient"), {"gamma": 0.0},
         "gradient (Poisson) editing of the displacement")
register("arap", _arap, {"energy": "spokes_and_rims", "iterations": 100, "tol": 0.0, "accelerate": ""},
         "classic ARAP, hard constraints")
register("libigl-arap", _libigl_arap, {"energy": "spokes_and_rims", "iterations": 100, "tol": 0.0},
         "libigl's arap_solve (reference)")


def _gle(mesh, p):
    from .gle import GLEProblem
    from .handles import check_handles
    from .kernel_spec import make_kernel, normalize

    p["kernel"] = normalize(p["kernel"])
    p["gamma"] = _number(p, "gamma", 0.0)
    if not isinstance(p["null_space"], bool):
        raise ValueError(f"method parameter 'null_space' must be true or false, got {p['null_space']!r}")
    kernel = make_kernel(mesh, p["kernel"])
    state = {}

    def solve(handles, targets, init=None):
        H, C = check_handles(mesh, handles, targets)
        key = H.tobytes()
        if state.get("key") != key:  # frames with the same handles reuse the factored system
            state["prob"], state["key"] = GLEProblem(kernel, H, p["gamma"], None, p["null_space"]), key
        U = mesh.V + state["prob"].solve(C - mesh.V[H])
        return EditResult(U=U, energies=[arap_energy(mesh, "spokes_and_rims")(U)],
                          handle_residual=_residual(U, H, C), iterations=1, converged=True,
                          reason="direct solve (energy: spokes-and-rims ARAP energy of the result)")
    return solve


def _arap_gle(mesh, p):
    from .editor import Editor
    from .kernel_spec import make_kernel, normalize

    _iterative(p)
    p["kernel"] = normalize(p["kernel"])
    p["gamma"] = _number(p, "gamma", 0.0)
    editor = Editor(mesh, make_kernel(mesh, p["kernel"]), energy=p["energy"], gamma=p["gamma"],
                    accelerate=None if p["accelerate"] in ("", "none") else p["accelerate"])

    def solve(handles, targets, init=None):
        return editor.solve(handles, targets, iterations=p["iterations"], tol=p["tol"], init=init)
    solve.editor = editor
    return solve


register("gle", _gle, {"kernel": {"type": "exact", "penalty": "bilaplacian"}, "gamma": 0.0, "null_space": True},
         "Generalized Linear Editing with any kernel (paper §5-6)")
register("arap-gle", _arap_gle, {"kernel": {"type": "exact", "penalty": "gradient"}, "gamma": 0.0,
                                 "energy": "spokes_and_rims", "accelerate": "", "iterations": 100, "tol": 1e-6},
         "ARAP whose global step is GLE (the editor)")
