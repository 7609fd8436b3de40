"""TOML scene files: a mesh, handle groups with (key-framed) target transforms, a method.

The format is documented in ``scenes/README.md``. :func:`load_scene` reads and checks a
file completely (mesh, selections, transforms, the method's parameter names) and
raises :class:`~arap_gle.errors.SceneError` whose message names the file and the table
or handle at fault; the method's parameter *values* are checked when the solver is made
(:func:`arap_gle.runner.run_scene`).
"""
from __future__ import annotations

import difflib
import math
import numbers
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import HandleError, MeshError, SceneError
from .expr import Predicate
from .mesh import Mesh, load_mesh

__all__ = ["Scene", "HandleGroup", "Key", "load_scene", "rotation_matrix", "trs_matrix",
           "DEFAULT_METHOD"]

DEFAULT_METHOD = "arap"

_TOP_KEYS = ("description", "mesh", "handle", "method", "frames", "view")
_MESH_KEYS = ("path", "generate")
_HANDLE_KEYS = ("name", "select", "translate", "rotate", "scale", "matrix", "center", "key")
_KEY_KEYS = ("t", "translate", "rotate", "scale", "matrix")
_ROTATE_KEYS = ("axis", "degrees", "center")
_SELECT_KINDS = ("dmat", "ids", "where", "nearest", "box")
_SELECT_EXTRA = {"dmat": ("group",), "nearest": ("count",)}
_FRAMES_KEYS = ("count",)
_VIEW_KEYS = ("eye", "target", "up", "width", "height")
_UP_DIRS = ("x", "y", "z", "-x", "-y", "-z")


# --------------------------------------------------------------------------- helpers
def _suggest(word, choices) -> str:
    close = difflib.get_close_matches(str(word), list(choices), n=1, cutoff=0.5)
    return f"; did you mean '{close[0]}'?" if close else ""


def _known(choices) -> str:
    return ", ".join(choices)


class _Where:
    """Error context: the file and the location inside it."""

    def __init__(self, path, where=""):
        self.path = str(path)
        self.where = where

    def sub(self, part, sep=": ") -> "_Where":
        return _Where(self.path, f"{self.where}{sep if self.where else ''}{part}")

    def error(self, message) -> SceneError:
        loc = f"{self.where}: " if self.where else ""
        return SceneError(f"{self.path}: {loc}{message}")

    def check_keys(self, table: dict, allowed, what):
        for k in table:
            if k not in allowed:
                raise self.error(f"unknown key '{k}' in {what}{_suggest(k, allowed)} "
                                 f"(known: {_known(allowed)})")


def _is_number(v) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool)


def _number(v, ctx: _Where, what, positive=False) -> float:
    if not _is_number(v) or not math.isfinite(v):
        raise ctx.error(f"{what} must be a number, got {v!r}")
    if positive and v <= 0:
        raise ctx.error(f"{what} must be positive, got {v!r}")
    return float(v)


def _integer(v, ctx: _Where, what, lo=None, hi=None) -> int:
    if isinstance(v, bool) or not isinstance(v, numbers.Integral):
        raise ctx.error(f"{what} must be an integer, got {v!r}")
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        rng = (f"between {lo} and {hi}" if hi is not None else f"at least {lo}")
        raise ctx.error(f"{what} must be {rng}, got {v}")
    return int(v)


def _vec3(v, ctx: _Where, what) -> np.ndarray:
    if not isinstance(v, list) or len(v) != 3 or not all(_is_number(c) for c in v) \
            or not all(math.isfinite(c) for c in v):
        raise ctx.error(f"{what} must be three numbers [x, y, z], got {v!r}")
    return np.array(v, dtype=np.float64)


def _table(v, ctx: _Where, what) -> dict:
    if not isinstance(v, dict):
        raise ctx.error(f"{what} must be a table, got {type(v).__name__} {v!r}")
    return v


def _string(v, ctx: _Where, what) -> str:
    if not isinstance(v, str):
        raise ctx.error(f"{what} must be a string, got {v!r}")
    return v


# ------------------------------------------------------------------------ transforms
def rotation_matrix(axis, degrees) -> np.ndarray:
    """3×3 rotation by ``degrees`` about ``axis`` (right-hand rule; Rodrigues' formula)."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    th = math.radians(degrees)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * (K @ K)


def trs_matrix(center, translate=None, rotate=None, scale=None) -> np.ndarray:
    """4×4 affine map ``p ↦ c + R·S·(p − c) + t``: scale, then rotate (both about the
    center ``c``), then translate. ``rotate`` is ``(axis, degrees)`` or a 3×3 matrix."""
    c = np.asarray(center, dtype=np.float64)
    t = np.zeros(3) if translate is None else np.asarray(translate, dtype=np.float64)
    S = np.diag(np.ones(3) if scale is None else np.asarray(scale, dtype=np.float64))
    if rotate is None:
        R = np.eye(3)
    elif isinstance(rotate, np.ndarray) and rotate.shape == (3, 3):
        R = rotate
    else:
        R = rotation_matrix(*rotate)
    T = np.eye(4)
    T[:3, :3] = R @ S
    T[:3, 3] = c - R @ S @ c + t
    return T


def _quat(R):
    """Unit quaternion (w, x, y, z) of a rotation matrix."""
    m = R
    tr = np.trace(m)
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = math.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k]) * 2
        q = [0.0] * 4
        q[0] = (m[k, j] - m[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (m[j, i] + m[i, j]) / s
        q[1 + k] = (m[k, i] + m[i, k]) / s
    q = np.array(q)
    return q / np.linalg.norm(q)


def _quat_matrix(q):
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _slerp(Ra, Rb, s):
    qa, qb = _quat(Ra), _quat(Rb)
    d = float(np.dot(qa, qb))
    if d < 0:
        qb, d = -qb, -d
    if d > 1 - 1e-12:
        q = qa + s * (qb - qa)
    else:
        om = math.acos(min(1.0, d))
        q = (math.sin((1 - s) * om) * qa + math.sin(s * om) * qb) / math.sin(om)
    return _quat_matrix(q / np.linalg.norm(q))


@dataclass
class Key:
    """One key of a handle group's motion: the transform reached at time ``t``.

    ``rotate`` is ``(unit axis, degrees)`` or ``None``; ``matrix`` (4×4) excludes the
    other three.
    """

    t: float
    translate: np.ndarray | None = None
    rotate: tuple | None = None
    scale: np.ndarray | None = None
    matrix: np.ndarray | None = None

    @property
    def is_identity(self) -> bool:
        return self.translate is None and self.rotate is None and self.scale is None \
            and self.matrix is None

    def as_matrix(self, center) -> np.ndarray:
        if self.matrix is not None:
            return self.matrix
        return trs_matrix(center, self.translate, self.rotate, self.scale)


def _interp_rotation(ra, rb, s):
    """Rotation between ``(axis, degrees)`` keys: linear in the angle when the axes agree
    (so 0° → 180° → 360° turns all the way), the shortest arc (slerp) otherwise."""
    if ra is None or ra[1] == 0:
        return None if rb is None else (rb[0], s * rb[1])
    if rb is None or rb[1] == 0:
        return (ra[0], (1 - s) * ra[1])
    d = float(np.dot(ra[0], rb[0]))
    if d > 1 - 1e-12:
        return (ra[0], (1 - s) * ra[1] + s * rb[1])
    if d < -1 + 1e-12:
        return (ra[0], (1 - s) * ra[1] - s * rb[1])
    return _slerp(rotation_matrix(*ra), rotation_matrix(*rb), s)


def interpolate_keys(a: Key, b: Key, s: float, center) -> np.ndarray:
    """4×4 transform a fraction ``s`` ∈ [0, 1] of the way from key ``a`` to key ``b``."""
    if a.matrix is not None or b.matrix is not None:
        return (1 - s) * a.as_matrix(center) + s * b.as_matrix(center)
    ta = np.zeros(3) if a.translate is None else a.translate
    tb = np.zeros(3) if b.translate is None else b.translate
    sa = np.ones(3) if a.scale is None else a.scale
    sb = np.ones(3) if b.scale is None else b.scale
    rot = _interp_rotation(a.rotate, b.rotate, s)
    return trs_matrix(center, (1 - s) * ta + s * tb, rot, (1 - s) * sa + s * sb)


# ---------------------------------------------------------------------- handle groups
@dataclass
class HandleGroup:
    """A ``[[handle]]`` table: a named set of vertices and the motion of its targets.

    ``keys`` is sorted by ``t``; empty means the group stays fixed. A transform given
    without keys is stored as one key at ``t = 1``. Before the first key the motion
    starts from the identity at ``t = 0`` (unless that key is at ``t = 0``); after the
    last key it holds.
    """

    name: str
    index: int                       # 1-based position among the [[handle]] tables
    ids: np.ndarray                  # int64 vertex ids
    center: np.ndarray               # rotation / scale center (resolved point)
    keys: list = field(default_factory=list)
    selection: str = ""              # human description of the selection, for reports

    @property
    def moving(self) -> bool:
        return any(not k.is_identity for k in self.keys)

    @property
    def label(self) -> str:
        return f"[[handle]] '{self.name}' (#{self.index})"

    def transform(self, t: float) -> np.ndarray:
        """The 4×4 affine target transform at time ``t`` ∈ [0, 1]."""
        keys = self.keys
        if not keys or not self.moving:
            return np.eye(4)
        if keys[0].t > 0:
            keys = [Key(0.0)] + keys
        if t <= keys[0].t:  # keys[0].t == 0 now
            return keys[0].as_matrix(self.center)
        for a, b in zip(keys[:-1], keys[1:]):
            if t <= b.t:
                s = (t - a.t) / (b.t - a.t)
                return interpolate_keys(a, b, s, self.center)
        return keys[-1].as_matrix(self.center)

    def targets(self, rest: np.ndarray, t: float) -> np.ndarray:
        """Target positions (len(ids)×3) at time ``t`` given the group's rest positions."""
        T = self.transform(t)
        return rest @ T[:3, :3].T + T[:3, 3]


# ---------------------------------------------------------------------------- scene
@dataclass
class Scene:
    """A loaded scene (see ``scenes/README.md``).

    Attributes
    ----------
    path : Path          the scene file, as given
    mesh : Mesh          rest mesh
    mesh_source : dict   ``{"path": resolved path}`` or ``{"generate": name, ...params}``
    groups : list of HandleGroup
    method : dict        the ``[method]`` table (with ``name``), parameter values unchecked
    frames : int         ``[frames] count``
    camera : dict|None   the ``[view]`` table (eye, target, up, width, height) if given
    input_paths : list of Path   every file the scene reads (resolved), never overwritten
    """

    path: Path
    mesh: Mesh
    mesh_source: dict
    groups: list
    method: dict
    frames: int = 1
    camera: dict | None = None
    input_paths: list = field(default_factory=list)
    description: str = ""

    def handles(self) -> np.ndarray:
        """All handle vertex ids, group after group (int64)."""
        return np.concatenate([g.ids for g in self.groups]).astype(np.int64)

    @property
    def group_of(self) -> np.ndarray:
        """(l,) index into :attr:`groups` of every entry of :meth:`handles`."""
        return np.concatenate([np.full(g.ids.size, i, dtype=np.int64)
                               for i, g in enumerate(self.groups)])

    def targets(self, t: float) -> np.ndarray:
        """(l×3) handle targets at time ``t`` ∈ [0, 1], in the order of :meth:`handles`."""
        if not _is_number(t) or not 0.0 <= t <= 1.0:
            raise HandleError(f"{self.path}: time t must be in [0, 1], got {t!r}")
        V = self.mesh.V
        return np.vstack([g.targets(V[g.ids], float(t)) for g in self.groups])

    def frame_times(self, count: int | None = None) -> list:
        """Times of the frames: ``[1.0]`` for one frame, else ``k / (count − 1)``."""
        n = self.frames if count is None else int(count)
        if n < 1:
            raise SceneError(f"{self.path}: the number of frames must be at least 1, got {n}")
        if n == 1:
            return [1.0]
        return [k / (n - 1) for k in range(n)]

    @property
    def method_name(self) -> str:
        return self.method["name"]

    def __repr__(self):
        return (f"Scene({str(self.path)!r}, mesh={self.mesh!r}, groups={[g.name for g in self.groups]},"
                f" method={self.method_name!r}, frames={self.frames})")


def _methods_registry():
    from . import methods

    return methods.METHODS


def _resolve(base: Path, rel: str) -> Path:
    p = Path(os.path.expanduser(rel))
    return (p if p.is_absolute() else base / p).resolve()


def _load_mesh_table(doc, ctx: _Where, base: Path, inputs: list):
    if "mesh" not in doc:
        raise ctx.error("missing [mesh] table (give path = \"...\" or generate = \"...\")")
    from .shapes import GENERATORS

    mctx = ctx.sub("[mesh]")
    tab = _table(doc["mesh"], mctx, "[mesh]")
    has_path, has_gen = "path" in tab, "generate" in tab
    if not has_path and not has_gen:
        mctx.check_keys(tab, _MESH_KEYS, "[mesh]")
    if has_path == has_gen:
        raise mctx.error("give exactly one of path = \"file\" or generate = "
                         f"\"{' | '.join(GENERATORS)}\"")
    if has_path:
        mctx.check_keys(tab, ("path",), "[mesh] with path")
        rel = _string(tab["path"], mctx, "path")
        p = _resolve(base, rel)
        if not p.is_file():
            raise mctx.error(f"mesh file not found: {p} (path = \"{rel}\", relative to the scene file)")
        try:
            mesh = load_mesh(p)
        except MeshError as exc:
            raise mctx.error(str(exc)) from exc
        inputs.append(p)
        return mesh, {"path": str(p)}
    gen = _string(tab["generate"], mctx, "generate")
    if gen not in GENERATORS:
        raise mctx.error(f"unknown generator generate = \"{gen}\"{_suggest(gen, GENERATORS)} "
                         f"(known: {_known(GENERATORS)})")
    fn, params = GENERATORS[gen]
    mctx.check_keys(tab, ("generate",) + params, f"[mesh] with generate = \"{gen}\"")
    kwargs = {k: v for k, v in tab.items() if k != "generate"}
    try:
        mesh = fn(**kwargs)
    except MeshError as exc:
        raise mctx.error(str(exc)) from exc
    return mesh, {"generate": gen, **kwargs}


def _select(spec, ctx: _Where, mesh: Mesh, base: Path, inputs: list):
    """Vertex ids and a description of a ``select`` table."""
    sctx = ctx.sub("select")
    spec = _table(spec, sctx, "select")
    kinds = [k for k in _SELECT_KINDS if k in spec]
    allowed = _SELECT_KINDS + tuple(x for v in _SELECT_EXTRA.values() for x in v)
    sctx.check_keys(spec, allowed, "select")
    if len(kinds) != 1:
        if not kinds:
            raise sctx.error(f"give one selection kind: {_known(_SELECT_KINDS)}")
        raise sctx.error(f"give one selection kind, not {' and '.join(repr(k) for k in kinds)}")
    kind = kinds[0]
    extra = set(spec) - {kind} - set(_SELECT_EXTRA.get(kind, ()))
    if extra:
        k = sorted(extra)[0]
        raise sctx.error(f"'{k}' does not go with '{kind}' "
                         f"(with {kind}: {_known((kind,) + _SELECT_EXTRA.get(kind, ()))})")
    kctx = sctx.sub(kind, sep=".")
    V, n = mesh.V, mesh.n
    value = spec[kind]
    if kind == "ids":
        if not isinstance(value, list) or not value:
            raise kctx.error(f"must be a non-empty list of vertex ids, got {value!r}")
        ids = [_integer(v, kctx, "every id") for v in value]
        bad = [i for i in ids if not 0 <= i < n]
        if bad:
            raise kctx.error(f"vertex id {bad[0]} out of range (the mesh has {n} vertices, ids 0..{n - 1})")
        arr = np.array(ids, dtype=np.int64)
        u, c = np.unique(arr, return_counts=True)
        if (c > 1).any():
            raise kctx.error(f"vertex {int(u[c > 1][0])} is listed more than once")
        return arr, f"ids ({len(ids)})"
    if kind == "dmat":
        rel = _string(value, kctx, "dmat")
        if "group" not in spec:
            raise sctx.error("dmat needs group = <value> (the vertices whose dmat entry equals it)")
        group = _integer(spec["group"], sctx.sub("group", sep="."), "group")
        p = _resolve(base, rel)
        if not p.is_file():
            raise kctx.error(f"file not found: {p} (dmat = \"{rel}\", relative to the scene file)")
        vals = _read_dmat(p, kctx)
        if vals.shape[0] != n:
            raise kctx.error(f"{p.name} has {vals.shape[0]} rows but the mesh has {n} vertices")
        inputs.append(p)
        ids = np.flatnonzero(np.round(vals) == group).astype(np.int64)
        if ids.size == 0:
            present = sorted(set(np.round(vals).astype(int).tolist()))
            raise sctx.error(f"empty selection: no vertex has group {group} in {p.name} "
                             f"(values present: {', '.join(map(str, present[:20]))})")
        return ids, f"dmat {p.name} group {group}"
    if kind == "where":
        try:
            pred = Predicate(value)
        except SceneError as exc:
            raise sctx.error(str(exc)) from None
        ids = np.flatnonzero(pred.evaluate(V)).astype(np.int64)
        if ids.size == 0:
            lo, hi = V.min(axis=0), V.max(axis=0)
            raise sctx.error(
                f"empty selection: no vertex satisfies where = \"{value}\" (the rest mesh spans "
                f"x {lo[0]:.4g}..{hi[0]:.4g}, y {lo[1]:.4g}..{hi[1]:.4g}, z {lo[2]:.4g}..{hi[2]:.4g})")
        return ids, f"where {value}"
    if kind == "nearest":
        point = _vec3(value, kctx, "nearest")
        count = _integer(spec.get("count", 1), sctx.sub("count", sep="."), "count", 1, n)
        from scipy.spatial import cKDTree

        _, idx = cKDTree(V).query(point, k=count)
        ids = np.sort(np.atleast_1d(idx).astype(np.int64))
        return ids, f"nearest {point.tolist()} count {count}"
    # box
    if not isinstance(value, list) or len(value) != 2:
        raise kctx.error(f"must be two corners [[x0, y0, z0], [x1, y1, z1]], got {value!r}")
    lo = _vec3(value[0], kctx, "box corner 1")
    hi = _vec3(value[1], kctx, "box corner 2")
    if (lo > hi).any():
        raise kctx.error(f"the first corner must be the minimum one: {lo.tolist()} > {hi.tolist()} "
                         "in some coordinate")
    ids = np.flatnonzero(((V >= lo) & (V <= hi)).all(axis=1)).astype(np.int64)
    if ids.size == 0:
        raise sctx.error(f"empty selection: no vertex inside box {lo.tolist()}..{hi.tolist()}")
    return ids, f"box {lo.tolist()}..{hi.tolist()}"


def _read_dmat(p: Path, ctx: _Where) -> np.ndarray:
    """One column of a libigl ``.dmat`` (text: ``cols rows`` then column-major values)."""
    try:
        with open(p, "r", encoding="ascii") as fh:
            tokens = fh.read().split()
        cols, rows = int(tokens[0]), int(tokens[1])
        vals = np.array([float(v) for v in tokens[2:]], dtype=np.float64)
    except (OSError, ValueError, IndexError) as exc:
        raise ctx.error(f"{p}: not a text .dmat file (header 'cols rows', then values): {exc}") from None
    if cols == 0 and rows == 0:
        raise ctx.error(f"{p}: binary .dmat files are not supported; write it as text")
    if vals.size != cols * rows:
        raise ctx.error(f"{p}: header says {cols}x{rows} = {cols * rows} values, found {vals.size}")
    if cols != 1:
        raise ctx.error(f"{p}: has {cols} columns; a selection needs one column of group ids")
    return vals.reshape(cols, rows).T[:, 0]


def _rotate(value, ctx: _Where):
    rctx = ctx.sub("rotate")
    tab = _table(value, rctx, "rotate")
    rctx.check_keys(tab, _ROTATE_KEYS, "rotate")
    if "axis" not in tab or "degrees" not in tab:
        raise rctx.error("needs axis = [x, y, z] and degrees = <number>")
    axis = _vec3(tab["axis"], rctx, "axis")
    norm = float(np.linalg.norm(axis))
    if norm == 0:
        raise rctx.error("axis must not be [0, 0, 0]")
    degrees = _number(tab["degrees"], rctx, "degrees")
    return (axis / norm, degrees), tab.get("center")


def _transform(tab: dict, ctx: _Where, t: float):
    """A Key from a table holding translate / rotate / scale or matrix; plus any center."""
    key = Key(t)
    center = None
    if "matrix" in tab:
        both = [k for k in ("translate", "rotate", "scale") if k in tab]
        if both:
            raise ctx.error(f"give either matrix or translate/rotate/scale, not matrix and {both[0]}")
        m = tab["matrix"]
        mctx = ctx.sub("matrix")
        ok = isinstance(m, list) and len(m) in (3, 4) and all(
            isinstance(r, list) and len(r) == 4 and all(_is_number(x) and math.isfinite(x) for x in r)
            for r in m)
        if not ok:
            raise mctx.error("must be a 4x4 (or 3x4) array of numbers, rows of [a, b, c, d]")
        M = np.eye(4)
        M[:len(m)] = np.array(m, dtype=np.float64)
        if len(m) == 4 and not np.allclose(M[3], [0, 0, 0, 1]):
            raise mctx.error(f"the last row must be [0, 0, 0, 1] (an affine map), got {m[3]}")
        key.matrix = M
    if "translate" in tab:
        key.translate = _vec3(tab["translate"], ctx, "translate")
    if "scale" in tab:
        s = tab["scale"]
        if _is_number(s):
            key.scale = np.full(3, _number(s, ctx, "scale"))
        else:
            key.scale = _vec3(s, ctx, "scale (three numbers, or one for a uniform scale)")
    if "rotate" in tab:
        key.rotate, center = _rotate(tab["rotate"], ctx)
    return key, center


def _center_value(value, ctx: _Where, what):
    if value == "centroid":
        return "centroid"
    if isinstance(value, str):
        raise ctx.error(f"{what} must be \"centroid\" or a point [x, y, z], got \"{value}\""
                        f"{_suggest(value, ['centroid'])}")
    return tuple(_vec3(value, ctx, what).tolist())


def _handle(tab, k: int, ctx: _Where, mesh: Mesh, base: Path, inputs: list) -> HandleGroup:
    raw_name = tab.get("name") if isinstance(tab, dict) else None
    label = f"'{raw_name}' (#{k})" if isinstance(raw_name, str) else f"#{k}"
    hctx = ctx.sub(f"[[handle]] {label}")
    tab = _table(tab, hctx, "[[handle]]")
    hctx.check_keys(tab, _HANDLE_KEYS, "[[handle]]")
    name = _string(tab.get("name", f"#{k}"), hctx, "name")
    if "select" not in tab:
        raise hctx.error("missing select = { ... } (one of: " + _known(_SELECT_KINDS) + ")")
    ids, desc = _select(tab["select"], hctx, mesh, base, inputs)

    centers = []
    if "center" in tab:
        centers.append(("center", tab["center"], hctx))
    keys = []
    has_transform = any(x in tab for x in ("translate", "rotate", "scale", "matrix"))
    if "key" in tab:
        if has_transform:
            first = next(x for x in ("translate", "rotate", "scale", "matrix") if x in tab)
            raise hctx.error(f"give the motion either as {first} = ... or as [[handle.key]] "
                             "tables, not both")
        key_tabs = tab["key"]
        if not isinstance(key_tabs, list) or not key_tabs:
            raise hctx.error("key must be an array of tables: [[handle.key]]")
        last_t = -1.0
        for j, kt in enumerate(key_tabs, start=1):
            kctx = hctx.sub(f"[[handle.key]] #{j}")
            kt = _table(kt, kctx, "[[handle.key]]")
            kctx.check_keys(kt, _KEY_KEYS, "[[handle.key]]")
            if "t" not in kt:
                raise kctx.error("missing t = <time in [0, 1]>")
            t = _number(kt["t"], kctx, "t")
            if not 0.0 <= t <= 1.0:
                raise kctx.error(f"t must be in [0, 1], got {t}")
            if t <= last_t:
                raise kctx.error(f"keys must have increasing t: t = {t} after t = {last_t}")
            last_t = t
            key, c = _transform(kt, kctx, t)
            if c is not None:
                centers.append((f"[[handle.key]] #{j} rotate.center", c, kctx))
            keys.append(key)
    elif has_transform:
        key, c = _transform(tab, hctx, 1.0)
        if c is not None:
            centers.append(("rotate.center", c, hctx))
        keys.append(key)

    center_spec = "centroid"
    if centers:
        values = [(what, _center_value(v, c, what)) for what, v, c in centers]
        center_spec = values[0][1]
        for what, v in values[1:]:
            if v != center_spec:
                raise hctx.error(f"{what} = {v!r} differs from {values[0][0]} = {center_spec!r}; "
                                 "a group has one center")
    center = mesh.V[ids].mean(axis=0) if center_spec == "centroid" else np.array(center_spec)
    return HandleGroup(name=name, index=k, ids=ids, center=center, keys=keys, selection=desc)


def _method_table(doc, ctx: _Where) -> dict:
    mctx = ctx.sub("[method]")
    tab = dict(_table(doc.get("method", {}), mctx, "[method]"))
    name = _string(tab.get("name", DEFAULT_METHOD), mctx, "name")
    tab["name"] = name
    registry = _methods_registry()
    if name not in registry:
        raise mctx.error(f"unknown method name = \"{name}\"{_suggest(name, registry)} "
                         f"(known: {_known(registry)})")
    allowed = ("name",) + tuple(sorted(registry[name].keys))
    mctx.check_keys(tab, allowed, f"[method] for \"{name}\"")
    return tab


def _view_table(doc, ctx: _Where):
    if "view" not in doc:
        return None
    vctx = ctx.sub("[view]")
    tab = _table(doc["view"], vctx, "[view]")
    vctx.check_keys(tab, _VIEW_KEYS, "[view]")
    cam = {}
    if "eye" in tab:
        cam["eye"] = _vec3(tab["eye"], vctx, "eye").tolist()
    if "target" in tab:
        cam["target"] = _vec3(tab["target"], vctx, "target").tolist()
    if "up" in tab:
        up = _string(tab["up"], vctx, "up")
        if up not in _UP_DIRS:
            raise vctx.error(f"up must be one of {_known(_UP_DIRS)}, got \"{up}\"")
        cam["up"] = up
    for k in ("width", "height"):
        if k in tab:
            cam[k] = _integer(tab[k], vctx, k, 16, 8192)
    return cam


def load_scene(path) -> Scene:
    """Read and check a TOML scene file.

    Parameters
    ----------
    path : str or os.PathLike
        The scene file; relative paths inside it are relative to its directory.

    Raises
    ------
    SceneError
        Any problem with the file: TOML syntax (with the line), unknown keys (with the
        nearest known one), bad values, a missing mesh or ``.dmat`` (the path as
        resolved), an empty selection, a vertex in two groups. The message starts with
        the file and names the table or handle.
    """
    path = Path(path)
    ctx = _Where(path)
    if not path.is_file():
        raise SceneError(f"{path}: no such scene file (resolved: {path.resolve()})")
    try:
        with open(path, "rb") as fh:
            doc = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"{path}: TOML syntax error: {exc}") from None
    except UnicodeDecodeError as exc:
        raise SceneError(f"{path}: not UTF-8 text: {exc}") from None
    base = path.resolve().parent
    inputs = [path.resolve()]
    ctx.check_keys(doc, _TOP_KEYS, "the scene (top level)")
    description = doc.get("description", "")
    _string(description, ctx, "description")

    mesh, mesh_source = _load_mesh_table(doc, ctx, base, inputs)

    handles = doc.get("handle")
    if handles is None:
        raise ctx.error("no [[handle]] tables: a scene needs at least one handle group")
    if not isinstance(handles, list):
        raise ctx.error("handle must be an array of tables: write [[handle]], not [handle]")
    groups = [_handle(h, k, ctx, mesh, base, inputs) for k, h in enumerate(handles, start=1)]
    names = {}
    for g in groups:
        if g.name in names:
            raise ctx.error(f"{g.label}: the name '{g.name}' is already used by "
                            f"{names[g.name].label}")
        names[g.name] = g
    owner = np.full(mesh.n, -1, dtype=np.int64)
    for i, g in enumerate(groups):
        taken = owner[g.ids] >= 0
        if taken.any():
            v = int(g.ids[np.flatnonzero(taken)[0]])
            other = groups[owner[v]]
            raise ctx.error(f"vertex {v} is in two handle groups: {other.label} and {g.label} "
                            f"({int(taken.sum())} shared vertices)")
        owner[g.ids] = i

    method = _method_table(doc, ctx)

    frames = 1
    if "frames" in doc:
        fctx = ctx.sub("[frames]")
        ftab = _table(doc["frames"], fctx, "[frames]")
        fctx.check_keys(ftab, _FRAMES_KEYS, "[frames]")
        frames = _integer(ftab.get("count", 1), fctx, "count", 1, 100000)
    camera = _view_table(doc, ctx)
    return Scene(path=path, mesh=mesh, mesh_source=mesh_source, groups=groups, method=method,
                 frames=frames, camera=camera, input_paths=inputs, description=description)
