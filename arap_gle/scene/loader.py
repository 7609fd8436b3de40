"""TOML scene files: a mesh, handle groups with (key-framed) target transforms, a method.

The format is documented in ``scenes/README.md``. :func:`load_scene` reads and checks a
file completely (mesh, selections, transforms, the method's parameter names) and
raises :class:`~arap_gle.errors.SceneError` whose message names the file and the table
or handle at fault; the method's parameter *values* are checked when the solver is made
(:func:`arap_gle.scene.runner.run_scene`).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..errors import MeshError, SceneError
from ..mesh.io import load_mesh
from ..mesh.mesh import LAPLACIANS, Mesh
from ..mesh.shapes import GENERATORS
from ..methods.registry import METHODS
from ..validate import check_bool, check_choice, is_number, suggest
from .context import Where, known, read_toml
from .model import HandleGroup, Scene
from .roi import scene_roi
from .selection import SELECT_KINDS, resolve_path, select
from .transforms import Key

__all__ = ["load_scene", "DEFAULT_METHOD", "check_matrix", "check_method_table"]

DEFAULT_METHOD = "arap"

_TOP_KEYS = ("description", "mesh", "handle", "roi", "method", "frames", "view", "dynamics")
#: the keys of a ``[dynamics]`` table (ARAP dynamics: the frames are time steps)
DYNAMICS_KEYS = ("h", "gravity", "stiffness", "mass")
_MESH_OPTIONS = ("strict", "laplacian")
_MESH_KEYS = ("path", "generate") + _MESH_OPTIONS
_HANDLE_KEYS = ("name", "select", "translate", "rotate", "scale", "matrix", "center", "key")
_KEY_KEYS = ("t", "translate", "rotate", "scale", "matrix")
_ROTATE_KEYS = ("axis", "degrees", "center")
_FRAMES_KEYS = ("count",)
_VIEW_KEYS = ("eye", "target", "up", "width", "height")
_UP_DIRS = ("x", "y", "z", "-x", "-y", "-z")


def _mesh_options(tab, mctx: Where) -> dict:
    """``strict`` and ``laplacian`` of a [mesh] table, checked (only the keys given)."""
    opts = {}
    if "strict" in tab:
        opts["strict"] = check_bool(tab["strict"], "strict", error=mctx.error)
    if "laplacian" in tab:
        opts["laplacian"] = check_choice(tab["laplacian"], LAPLACIANS, "laplacian", error=mctx.error)
    return opts


def _load_mesh_table(doc, ctx: Where, base: Path, inputs: list):
    if "mesh" not in doc:
        raise ctx.error("missing [mesh] table (give path = \"...\" or generate = \"...\")")
    mctx = ctx.sub("[mesh]")
    tab = mctx.table(doc["mesh"], "[mesh]")
    has_path, has_gen = "path" in tab, "generate" in tab
    if not has_path and not has_gen:
        mctx.check_keys(tab, _MESH_KEYS, "[mesh]")
    if has_path == has_gen:
        raise mctx.error("give exactly one of path = \"file\" or generate = "
                         f"\"{' | '.join(GENERATORS)}\"")
    opts = _mesh_options(tab, mctx)
    if has_path:
        mctx.check_keys(tab, ("path",) + _MESH_OPTIONS, "[mesh] with path")
        rel = mctx.string(tab["path"], "path")
        p = resolve_path(base, rel)
        if not p.is_file():
            raise mctx.error(f"mesh file not found: {p} (path = \"{rel}\", relative to the scene file)")
        try:
            mesh = load_mesh(p, **opts)
        except MeshError as exc:
            raise mctx.error(str(exc)) from exc
        inputs.append(p)
        return mesh, {"path": str(p), **opts}
    gen = mctx.string(tab["generate"], "generate")
    if gen not in GENERATORS:
        raise mctx.error(f"unknown generator generate = \"{gen}\"{suggest(gen, GENERATORS)} "
                         f"(known: {known(GENERATORS)})")
    fn, params = GENERATORS[gen]
    mctx.check_keys(tab, ("generate",) + params + _MESH_OPTIONS, f"[mesh] with generate = \"{gen}\"")
    kwargs = {k: v for k, v in tab.items() if k not in ("generate",) + _MESH_OPTIONS}
    try:
        mesh = fn(**kwargs)
        if opts:  # generated meshes are clean: only an explicit Laplacian changes anything
            mesh = Mesh(mesh.V, mesh.F, mesh.name, **opts)
    except MeshError as exc:
        raise mctx.error(str(exc)) from exc
    return mesh, {"generate": gen, **kwargs, **opts}


def _rotate(value, ctx: Where):
    rctx = ctx.sub("rotate")
    tab = rctx.table(value, "rotate")
    rctx.check_keys(tab, _ROTATE_KEYS, "rotate")
    if "axis" not in tab or "degrees" not in tab:
        raise rctx.error("needs axis = [x, y, z] and degrees = <number>")
    axis = rctx.vec3(tab["axis"], "axis")
    top = float(np.abs(axis).max())  # scaled first: the norm of [1e300, 1e300, 0] overflows
    if top == 0:
        raise rctx.error("axis must not be [0, 0, 0]")
    axis = axis / top
    degrees = rctx.number(tab["degrees"], "degrees")
    return (axis / np.linalg.norm(axis), degrees), tab.get("center")


def check_matrix(m, ctx: Where) -> np.ndarray:
    """A ``matrix = ...`` value: a 4×4 (or 3×4) list of rows of finite numbers whose last
    row (when given) is ``[0, 0, 0, 1]``; returns the 4×4 float64 matrix, or raises the
    :class:`SceneError` of ``ctx``."""
    ok = isinstance(m, list) and len(m) in (3, 4) and all(
        isinstance(r, list) and len(r) == 4 and all(is_number(x) for x in r) for r in m)
    if not ok:
        raise ctx.error("must be a 4x4 (or 3x4) array of numbers, rows of [a, b, c, d]")
    for i, row in enumerate(m, start=1):
        for j, x in enumerate(row, start=1):
            if not math.isfinite(x):
                raise ctx.error(f"row {i}, entry {j} is {x}: every entry must be a finite number")
    M = np.eye(4)
    M[:len(m)] = np.array(m, dtype=np.float64)
    if len(m) == 4 and not np.allclose(M[3], [0, 0, 0, 1]):
        raise ctx.error(f"the last row must be [0, 0, 0, 1] (an affine map), got {m[3]}")
    return M


def _transform(tab: dict, ctx: Where, t: float):
    """A Key from a table holding translate / rotate / scale or matrix; plus any center."""
    key = Key(t)
    center = None
    if "matrix" in tab:
        both = [k for k in ("translate", "rotate", "scale") if k in tab]
        if both:
            raise ctx.error(f"give either matrix or translate/rotate/scale, not matrix and {both[0]}")
        key.matrix = check_matrix(tab["matrix"], ctx.sub("matrix"))
    if "translate" in tab:
        key.translate = ctx.vec3(tab["translate"], "translate")
    if "scale" in tab:
        s = tab["scale"]
        if is_number(s):
            key.scale = np.full(3, ctx.number(s, "scale"))
        else:
            key.scale = ctx.vec3(s, "scale (three numbers, or one for a uniform scale)")
    if "rotate" in tab:
        key.rotate, center = _rotate(tab["rotate"], ctx)
    return key, center


def _center_value(value, ctx: Where, what):
    if value == "centroid":
        return "centroid"
    if isinstance(value, str):
        raise ctx.error(f"{what} must be \"centroid\" or a point [x, y, z], got \"{value}\""
                        f"{suggest(value, ['centroid'])}")
    return tuple(ctx.vec3(value, what).tolist())


def _handle(tab, k: int, ctx: Where, mesh: Mesh, base: Path, inputs: list) -> HandleGroup:
    raw_name = tab.get("name") if isinstance(tab, dict) else None
    label = f"'{raw_name}' (#{k})" if isinstance(raw_name, str) else f"#{k}"
    hctx = ctx.sub(f"[[handle]] {label}")
    tab = hctx.table(tab, "[[handle]]")
    hctx.check_keys(tab, _HANDLE_KEYS, "[[handle]]")
    name = hctx.string(tab.get("name", f"#{k}"), "name")
    if "select" not in tab:
        raise hctx.error("missing select = { ... } (one of: " + known(SELECT_KINDS) + ")")
    ids, desc = select(tab["select"], hctx, mesh, base, inputs)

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
            kt = kctx.table(kt, "[[handle.key]]")
            kctx.check_keys(kt, _KEY_KEYS, "[[handle.key]]")
            if "t" not in kt:
                raise kctx.error("missing t = <time in [0, 1]>")
            t = kctx.number(kt["t"], "t")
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
    group = HandleGroup(name=name, index=k, ids=ids, center=center, keys=keys, selection=desc)
    # finite numbers can still overflow (scale = 1e308 on a coordinate of 2); between keys
    # the motion interpolates finite maps, so finite targets at the keys are enough
    for j, key in enumerate(keys, start=1):
        with np.errstate(over="ignore", invalid="ignore"):
            P = group.targets(mesh.V[ids], key.t)
        bad = np.flatnonzero(~np.isfinite(P).all(axis=1))
        if bad.size:
            where = f"[[handle.key]] #{j} (t = {key.t:g})" if "key" in tab else "the transform"
            raise hctx.error(f"{where} moves vertex {int(ids[bad[0]])} to {P[bad[0]].tolist()}: "
                             "the targets must be finite (the transform overflows)")
    return group


def _method_table(doc, ctx: Where) -> dict:
    return check_method_table(doc.get("method", {}), ctx.sub("[method]"))


def check_method_table(table, mctx: Where) -> dict:
    """A ``[method]`` table: a known ``name`` (default :data:`DEFAULT_METHOD`) and only the
    parameter names that method accepts; returns a copy with ``name`` set. The values are
    checked when the solver is made (``make_solver``)."""
    tab = dict(mctx.table(table, "[method]"))
    name = mctx.string(tab.get("name", DEFAULT_METHOD), "name")
    tab["name"] = name
    registry = METHODS
    if name not in registry:
        raise mctx.error(f"unknown method name = \"{name}\"{suggest(name, registry)} "
                         f"(known: {known(registry)})")
    allowed = ("name",) + tuple(sorted(registry[name].keys))
    mctx.check_keys(tab, allowed, f"[method] for \"{name}\"")
    return tab


def _dynamics_table(doc, ctx: Where, method: dict, roi):
    """The ``[dynamics]`` table (``h`` > 0 the time step, ``gravity`` a 3-vector, ``stiffness``
    > 0, ``mass`` "voronoi" or "barycentric"), checked, or None: ARAP dynamics for the methods
    ``arap`` and ``arap-gle``, the frames being its time steps."""
    if "dynamics" not in doc:
        return None
    dctx = ctx.sub("[dynamics]")
    tab = dict(dctx.table(doc["dynamics"], "[dynamics]"))
    dctx.check_keys(tab, DYNAMICS_KEYS, "[dynamics]")
    if "h" not in tab:
        raise dctx.error("missing key 'h' (the time step)")
    out = {"h": dctx.number(tab["h"], "h", positive=True)}
    if "gravity" in tab:
        out["gravity"] = [float(x) for x in dctx.vec3(tab["gravity"], "gravity")]
    if "stiffness" in tab:
        out["stiffness"] = dctx.number(tab["stiffness"], "stiffness", positive=True)
    if "mass" in tab:
        from ..methods.dynamics import MASSES
        m = dctx.string(tab["mass"], "mass")
        if m not in MASSES:
            raise dctx.error(f"mass must be one of {', '.join(map(repr, MASSES))}, got {m!r}")
        out["mass"] = m
    if method["name"] not in ("arap", "arap-gle"):
        raise dctx.error(f"dynamics run with the methods \"arap\" and \"arap-gle\", not \"{method['name']}\"")
    if roi is not None:
        raise dctx.error("dynamics run on the whole mesh: a scene with [dynamics] has no region of "
                         "interest (give [roi] fixed_groups = \"handles\" and no region)")
    return out


def _view_table(doc, ctx: Where):
    if "view" not in doc:
        return None
    vctx = ctx.sub("[view]")
    tab = vctx.table(doc["view"], "[view]")
    vctx.check_keys(tab, _VIEW_KEYS, "[view]")
    cam = {}
    if "eye" in tab:
        cam["eye"] = vctx.vec3(tab["eye"], "eye").tolist()
    if "target" in tab:
        cam["target"] = vctx.vec3(tab["target"], "target").tolist()
    if "up" in tab:
        up = vctx.string(tab["up"], "up")
        if up not in _UP_DIRS:
            raise vctx.error(f"up must be one of {known(_UP_DIRS)}, got \"{up}\"")
        cam["up"] = up
    for k in ("width", "height"):
        if k in tab:
            cam[k] = vctx.integer(tab[k], k, 16, 8192)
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
        resolved), an empty selection, a vertex in two groups, an empty region of interest
        or a moving handle outside it. The message starts with the file and names the table
        or handle.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> text = '''
    ... [mesh]
    ... generate = "icosphere"
    ... subdivisions = 1
    ...
    ... [[handle]]
    ... name = "south"
    ... select = { nearest = [0, 0, -1] }
    ...
    ... [[handle]]
    ... name = "north"
    ... select = { nearest = [0, 0, 1] }
    ... translate = [0, 0, 0.5]
    ...
    ... [method]
    ... name = "arap"
    ... iterations = 10
    ... '''
    >>> from arap_gle.scene import load_scene
    >>> with tempfile.TemporaryDirectory() as d:
    ...     _ = (Path(d) / "lift.toml").write_text(text)
    ...     scene = load_scene(Path(d) / "lift.toml")
    >>> scene.mesh.n, [g.name for g in scene.groups], scene.method
    (42, ['south', 'north'], {'name': 'arap', 'iterations': 10})
    >>> (scene.targets(1.0) - scene.mesh.V[scene.handles()]).tolist()
    [[0.0, 0.0, 0.0], [0.0, 0.0, 0.5]]
    """
    path = Path(path)
    ctx = Where(path)
    doc = read_toml(path, "scene file")
    base = path.resolve().parent
    inputs = [path.resolve()]
    ctx.check_keys(doc, _TOP_KEYS, "the scene (top level)")
    description = doc.get("description", "")
    ctx.string(description, "description")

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
    if "dynamics" in doc and "roi" not in doc:
        # dynamics run on the whole mesh: unmoving groups stay handles (no ROI)
        doc = {**doc, "roi": {"fixed_groups": "handles"}}
    roi, roi_source, fixed_groups, roi_spec = scene_roi(doc, ctx, mesh, groups, base, inputs)

    method = _method_table(doc, ctx)
    dynamics = _dynamics_table(doc, ctx, method, roi)
    if dynamics is not None:
        method = {**method, "dynamics": dynamics}

    frames = 1
    if "frames" in doc:
        fctx = ctx.sub("[frames]")
        ftab = fctx.table(doc["frames"], "[frames]")
        fctx.check_keys(ftab, _FRAMES_KEYS, "[frames]")
        frames = fctx.integer(ftab.get("count", 1), "count", 1, 100000)
    camera = _view_table(doc, ctx)
    return Scene(path=path, mesh=mesh, mesh_source=mesh_source, groups=groups, method=method,
                 frames=frames, camera=camera, input_paths=inputs, description=description,
                 roi=roi, roi_source=roi_source, fixed_groups=fixed_groups, roi_spec=roi_spec,
                 dynamics=dynamics)
