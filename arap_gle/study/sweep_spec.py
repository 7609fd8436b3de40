"""The ``SWEEP.toml`` format of ``arap-gle sweep`` (docs/sweeps.md): parsing, checks, and
the grid of runs it describes.

::

    scenes = ["scenes/knight.toml", "scenes/bumpy.toml"]   # relative to the sweep file
    frames = 5                     # optional: every scene's frame count (default: the scene's
                                   # [frames] count), or a table {knight = 5, bumpy = 1}
    [[method]]                     # one table per method; a list value is swept
    name = "arap-gle"
    gamma = [0.0, 1e-4]
    kernel = { type = "spectral", r = [20, 100], penalty = "gradient" }

A list is a sweep over its elements; a parameter whose value is itself a list (a penalty
``["alpha", 4.0]``) is swept as a list of lists (``penalty = [["alpha", 4.0]]``). Tables
(``kernel``) are swept key by key, and a list of tables is a sweep over tables. Errors name
the sweep file and the key (``[[method]] #2: kernel.r: ...``). Parameter *values* are
checked when a run starts (:func:`arap_gle.methods.registry.make_solver`): a bad value is
a failed run, recorded with its error; so is a parameter the method does not accept (a
warning says so up front).

Examples
--------
>>> expand({"gamma": [0.0, 1e-4], "kernel": {"type": "spectral", "r": [20, 100]}})
... # doctest: +NORMALIZE_WHITESPACE
[{'gamma': 0.0, 'kernel': {'type': 'spectral', 'r': 20}},
 {'gamma': 0.0, 'kernel': {'type': 'spectral', 'r': 100}},
 {'gamma': 0.0001, 'kernel': {'type': 'spectral', 'r': 20}},
 {'gamma': 0.0001, 'kernel': {'type': 'spectral', 'r': 100}}]
>>> flatten({"name": "arap-gle", "kernel": {"type": "exact", "penalty": "gradient"}})
{'name': 'arap-gle', 'kernel.type': 'exact', 'kernel.penalty': 'gradient'}
"""
from __future__ import annotations

import itertools
import json
from dataclasses import dataclass, field
from pathlib import Path

from ..kernels.spec import normalize
from ..methods.registry import METHODS
from ..scene.context import Where, read_toml
from ..validate import suggest

__all__ = ["SweepSpec", "MethodGrid", "load_sweep", "parse_sweep", "expand", "flatten",
           "full_params", "TOP_KEYS"]

#: the keys a sweep file may have at its top level
TOP_KEYS = ("scenes", "frames", "method", "description")
_LITERAL_PENALTIES = ("power", "alpha", "beta")


@dataclass
class MethodGrid:
    """One ``[[method]]`` table: its parameter sets (``params``, each with ``name``, as
    written, defaults not filled) and the flattened keys it sweeps."""

    index: int            # 1-based position among the [[method]] tables
    name: str
    table: dict
    params: list
    swept: list


@dataclass
class SweepSpec:
    """A parsed sweep file.

    Attributes
    ----------
    path : Path                 the sweep file
    scenes : list of (str, Path) each scene as written and resolved against the file's folder
    frames : dict               scene as written -> frame count, or None (the scene's own)
    methods : list of MethodGrid
    warnings : list of str      parameters no method accepts (their runs will fail)
    """

    path: Path
    scenes: list
    frames: dict
    methods: list
    description: str = ""
    warnings: list = field(default_factory=list)

    @property
    def swept(self) -> list:
        """Every flattened parameter key that some ``[[method]]`` sweeps (first seen first)."""
        out = []
        for g in self.methods:
            out += [k for k in g.swept if k not in out]
        return out

    def grid(self):
        """``(scene as written, MethodGrid, params)`` of every run: scene after scene,
        method table after table, parameter sets in the order of :func:`expand`."""
        return [(s, g, p) for s, _ in self.scenes for g in self.methods for p in g.params]


def load_sweep(path) -> SweepSpec:
    """Read and check a sweep file (:class:`~arap_gle.errors.SceneError` naming the key)."""
    return parse_sweep(read_toml(path, what="sweep file"), path)


def parse_sweep(doc: dict, path) -> SweepSpec:
    """Check a parsed sweep file ``doc`` read from ``path`` (scene paths are relative to it)."""
    path = Path(path)
    top = Where(path)
    top.check_keys(doc, TOP_KEYS, "the sweep file")
    if "scenes" not in doc:
        raise top.error("missing 'scenes' (a list of scene files, relative to the sweep file)")
    scenes = doc["scenes"]
    if isinstance(scenes, str):
        scenes = [scenes]
    if not isinstance(scenes, list) or not scenes:
        raise top.sub("scenes").error(f"must be a non-empty list of scene files, got {doc['scenes']!r}")
    resolved = []
    for i, s in enumerate(scenes):
        w = top.sub(f"scenes[{i}]")
        if not isinstance(s, str):
            raise w.error(f"must be a scene file name (a string), got {s!r}")
        p = path.parent / s
        if not p.is_file():
            raise w.error(f"no such scene file {s!r} (resolved: {p.resolve()})")
        if any(s == t for t, _ in resolved):
            raise w.error(f"{s!r} is listed twice")
        resolved.append((s, p))
    frames = _frames(doc.get("frames"), resolved, top.sub("frames"))
    if "method" not in doc:
        raise top.error("missing [[method]] tables (one per method: name = ..., parameters; "
                        "a list value is swept)")
    tables = doc["method"]
    if isinstance(tables, dict):
        tables = [tables]
    if not isinstance(tables, list) or not tables or not all(isinstance(t, dict) for t in tables):
        raise top.sub("method").error("must be [[method]] tables (an array of tables)")
    grids, warnings = [], []
    for i, t in enumerate(tables, start=1):
        g, warn = _method(t, i, top.sub(f"[[method]] #{i}"))
        grids.append(g)
        warnings += warn
    desc = doc.get("description", "")
    if not isinstance(desc, str):
        raise top.sub("description").error(f"must be a string, got {desc!r}")
    return SweepSpec(path, resolved, frames, grids, desc, warnings)


def _frames(v, scenes, w):
    if v is None:
        return {s: None for s, _ in scenes}
    if isinstance(v, dict):
        names = {s: s for s, _ in scenes} | {Path(s).stem: s for s, _ in scenes}
        out = {s: None for s, _ in scenes}
        for k, n in v.items():
            if k not in names:
                raise w.error(f"unknown scene {k!r}{suggest(k, names)} (the scenes: "
                              f"{', '.join(s for s, _ in scenes)}, or their stems)")
            out[names[k]] = w.sub(k).integer(n, "the frame count", lo=1)
        return out
    n = w.integer(v, "the frame count", lo=1)
    return {s: n for s, _ in scenes}


def _method(t, index, w):
    if "name" not in t:
        raise w.error(f"missing 'name' (one of {', '.join(sorted(METHODS))})")
    name = t["name"]
    if not isinstance(name, str):
        raise w.sub("name").error(f"must be one method name (one [[method]] table per method), got {name!r}")
    if name not in METHODS:
        raise w.sub("name").error(f"unknown method {name!r}{suggest(name, METHODS)}; "
                                  f"known methods: {', '.join(sorted(METHODS))}")
    body = {k: v for k, v in t.items() if k != "name"}
    _check_values(body, w)
    accepted = METHODS[name].keys - {"name"}
    warnings = [f"{w.path}: {w.where}: {k!r} is not a parameter of {name!r}{suggest(k, accepted)} "
                f"(accepted: {', '.join(sorted(accepted))}): its runs will be recorded as failed"
                for k in body if k not in accepted]
    params = [{"name": name, **p} for p in expand(body)]
    seen, unique = set(), []
    for p in params:
        k = json.dumps(p, sort_keys=True, default=str)
        if k not in seen:
            seen.add(k)
            unique.append(p)
    flat = [flatten(p) for p in unique]
    keys = list(dict.fromkeys(k for f in flat for k in f))
    swept = [k for k in keys
             if len({json.dumps(f.get(k), sort_keys=True, default=str) for f in flat}) > 1]
    return MethodGrid(index, name, t, unique, swept), warnings


def _check_values(v, w, key=""):
    """Reject what cannot be a parameter or a sweep (naming the key)."""
    here = w.sub(key) if key else w
    if isinstance(v, dict):
        if not v and key:
            raise here.error("an empty table")
        for k, x in v.items():
            _check_values(x, w, f"{key}.{k}" if key else k)
        return
    if isinstance(v, list):
        if not v:
            raise here.error("an empty list sweeps nothing (give one value, or a list of values)")
        if key.split(".")[-1] == "penalty" and _one_penalty(v):
            raise here.error(f"{v!r} is one penalty, not a sweep: write [{v!r}] for this penalty "
                             f"alone, or a list of penalties to sweep them")
        seen = set()
        for i, x in enumerate(v):
            k = json.dumps(x, sort_keys=True, default=str)
            if k in seen:
                raise here.error(f"the value {x!r} is listed twice")
            seen.add(k)
            if isinstance(x, (dict, list)):
                if isinstance(x, dict):
                    _check_values(x, w, f"{key}[{i}]")
                elif not x:
                    raise here.error(f"element {i} is an empty list")
            elif not isinstance(x, (str, int, float, bool)):
                raise here.error(f"element {i} must be a number, string, boolean, list or table, got {x!r}")
        return
    if not isinstance(v, (str, int, float, bool)):
        raise here.error(f"must be a number, string, boolean, list or table, got {v!r}")


def _one_penalty(v) -> bool:
    """``["alpha", 4.0]``-like lists (or a list of numbers, μ per eigenpair): one penalty
    value written where a sweep was meant."""
    if len(v) == 2 and isinstance(v[0], str) and v[0] in _LITERAL_PENALTIES and \
            isinstance(v[1], (int, float)) and not isinstance(v[1], bool):
        return True
    return len(v) > 1 and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)


def expand(value):
    """Every parameter set a ``[[method]]`` body describes (lists swept, tables key by key,
    later keys varying fastest). Returns a list of plain values (dicts for tables)."""
    if isinstance(value, dict):
        keys = list(value)
        choices = [expand(value[k]) for k in keys]
        return [dict(zip(keys, combo)) for combo in itertools.product(*choices)]
    if isinstance(value, list):
        out = []
        for x in value:
            out += expand(x) if isinstance(x, dict) else [x]
        return out
    return [value]


def full_params(params: dict) -> dict:
    """``params`` with the method's defaults filled as :func:`make_solver` fills them (and
    the kernel table's, when it is a valid one), without building anything: what a sweep
    records, and what its run keys hash."""
    spec = METHODS[params["name"]]
    full = {"name": params["name"], **spec.defaults, **{k: v for k, v in params.items() if k != "name"}}
    if isinstance(full.get("kernel"), dict):
        try:
            full["kernel"] = normalize(full["kernel"])
        except ValueError:
            pass  # the run reports it
    return full


def flatten(params: dict, prefix: str = "") -> dict:
    """Nested tables as dotted keys (``kernel.r``); other values as they are."""
    out = {}
    for k, v in params.items():
        if isinstance(v, dict):
            out.update(flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out

