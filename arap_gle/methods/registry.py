"""The editing methods by name, as scenes, studies, sweeps and the viewer use them.

``make_solver(mesh, {"name": ..., parameters...})`` returns a :class:`Solver` whose
``solve(handles, targets, init=None)`` gives an :class:`~arap_gle.result.EditResult`;
``make_solver(mesh, params, roi=roi)`` binds it to a region of interest
(:class:`~arap_gle.mesh.roi.ROI`; every built-in method takes one, a registered method
whose ``build`` has no ``roi`` parameter refuses it).
Each method declares the parameters it accepts (``METHODS[name].keys``) and their
defaults; new methods register themselves with :func:`register`. The built-in methods
are defined in :mod:`arap_gle.methods.builders`.

Examples
--------
>>> from arap_gle import shapes
>>> from arap_gle.methods.registry import METHODS, make_solver
>>> sorted(METHODS)[:3]
['arap', 'arap-gle', 'gle']
>>> mesh = shapes.icosphere(2)
>>> s = make_solver(mesh, {"name": "arap", "iterations": 5})
>>> s.params["iterations"], s.params["accelerate"]
(5, 'anderson')
"""
from __future__ import annotations

from dataclasses import dataclass, field

from ..validate import suggest
from . import builders

__all__ = ["METHODS", "MethodSpec", "Solver", "make_solver", "register"]


@dataclass
class MethodSpec:
    """A registered method: ``build(mesh, params) -> begin(handles, targets, init)`` (which
    returns a run, :mod:`arap_gle.methods.runs`), its parameters' defaults and a one-line
    description. A ``build`` with a keyword ``roi`` accepts a region of interest."""

    name: str
    build: object
    defaults: dict = field(default_factory=dict)
    doc: str = ""
    #: parameters accepted without a default (absent from ``params`` unless given)
    optional: tuple = ()

    @property
    def keys(self) -> set:
        return set(self.defaults) | set(self.optional) | {"name"}

    @property
    def takes_roi(self) -> bool:
        """Whether ``build`` accepts ``roi=``."""
        import inspect
        try:
            return "roi" in inspect.signature(self.build).parameters
        except (TypeError, ValueError):
            return False


METHODS: dict[str, MethodSpec] = {}


def register(name, build, defaults, doc="", optional=()):
    """Register (or replace) the method ``name`` (``optional``: parameters it accepts that
    have no default)."""
    METHODS[name] = MethodSpec(name, build, dict(defaults), doc, tuple(optional))


class Solver:
    """A method bound to a mesh and parameters; keeps what it precomputes between solves.

    ``params`` holds the validated parameters with every default filled (what reports
    show); ``state`` anything the method exposes (e.g. ``state["editor"]``)."""

    def __init__(self, mesh, spec: MethodSpec, params: dict, roi=None):
        self.mesh, self.spec, self.params = mesh, spec, params
        self.roi = roi
        self._begin = spec.build(mesh, params) if roi is None else spec.build(mesh, params, roi=roi)
        self.state = dict(getattr(self._begin, "state", {}))

    @property
    def name(self):
        return self.spec.name

    def begin(self, handles, targets, init=None):
        """Start an edit: a run (``step``, ``run``, ``result``, ``U``, ``done``) that an
        interactive caller advances by time budgets."""
        return self._begin(handles, targets, init)

    def solve(self, handles, targets, init=None):
        """The edit run to the method's iteration limit or convergence (an EditResult)."""
        return self.begin(handles, targets, init).run()


def make_solver(mesh, params: dict, roi=None) -> Solver:
    """Bind the method ``params["name"]`` with its parameters (defaults filled) to ``mesh``
    (and to a region of interest ``roi``, when given: the vertices outside it stay at rest).

    Raises
    ------
    ValueError
        Unknown method name, unknown parameter (both with the nearest known one), a bad
        value, or an ROI for a method that takes none.
    """
    params = dict(params)
    name = params.pop("name", None)
    if name not in METHODS:
        raise ValueError(f"unknown method {name!r}{suggest(name, METHODS)}; "
                         f"known methods: {', '.join(sorted(METHODS))}")
    spec = METHODS[name]
    unknown = set(params) - spec.keys
    if unknown:
        k = sorted(unknown)[0]
        raise ValueError(f"unknown parameter {k!r} for method {name!r}{suggest(k, spec.keys)}; "
                         f"accepted: {', '.join(sorted(spec.keys - {'name'}))}")
    full = {"name": name, **spec.defaults, **params}
    if "energy" in spec.defaults and "energy" not in params:
        # not named: the energy the mesh's Laplacian supports (spokes on the intrinsic one)
        from .arap_energy import default_energy
        full["energy"] = default_energy(mesh) if spec.defaults["energy"] == "spokes_and_rims" \
            else spec.defaults["energy"]
    if roi is not None and not spec.takes_roi:
        raise ValueError(f"method {name!r} does not take a region of interest (roi)")
    return Solver(mesh, spec, full, roi)


for _name, (_build, _defaults, _doc) in builders.BUILTIN.items():
    register(_name, _build, _defaults, _doc, builders.OPTIONAL.get(_name, ()))

from .rotation_editing import ROTATION_GLE  # noqa: E402  (issue 22)
register("rotation-gle", *ROTATION_GLE)
