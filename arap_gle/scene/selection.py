"""Vertex selections of scene files: ``select = { ids | dmat | where | nearest | box }``."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import SceneError
from ..mesh.io import read_dmat
from ..mesh.mesh import Mesh
from .context import Where, known
from .where import Predicate

__all__ = ["select", "resolve_path", "SELECT_KINDS"]

SELECT_KINDS = ("dmat", "ids", "where", "nearest", "box")
_SELECT_EXTRA = {"dmat": ("group",), "nearest": ("count",)}


def resolve_path(base: Path, rel: str) -> Path:
    p = Path(os.path.expanduser(rel))
    return (p if p.is_absolute() else base / p).resolve()


def _read_dmat(p: Path, ctx: Where) -> np.ndarray:
    """The one column of group ids of a libigl ``.dmat``."""
    try:
        vals = read_dmat(p)
    except ValueError as exc:
        raise ctx.error(str(exc)) from None
    if vals.shape[1] != 1:
        raise ctx.error(f"{p}: has {vals.shape[1]} columns; a selection needs one column of group ids")
    return vals[:, 0]


def select(spec, ctx: Where, mesh: Mesh, base: Path, inputs: list):
    """Vertex ids and a description of a ``select`` table."""
    sctx = ctx.sub("select")
    spec = sctx.table(spec, "select")
    kinds = [k for k in SELECT_KINDS if k in spec]
    allowed = SELECT_KINDS + tuple(x for v in _SELECT_EXTRA.values() for x in v)
    sctx.check_keys(spec, allowed, "select")
    if len(kinds) != 1:
        if not kinds:
            raise sctx.error(f"give one selection kind: {known(SELECT_KINDS)}")
        raise sctx.error(f"give one selection kind, not {' and '.join(repr(k) for k in kinds)}")
    kind = kinds[0]
    extra = set(spec) - {kind} - set(_SELECT_EXTRA.get(kind, ()))
    if extra:
        k = sorted(extra)[0]
        raise sctx.error(f"'{k}' does not go with '{kind}' "
                         f"(with {kind}: {known((kind,) + _SELECT_EXTRA.get(kind, ()))})")
    kctx = sctx.sub(kind, sep=".")
    V, n = mesh.V, mesh.n
    value = spec[kind]
    if kind == "ids":
        if not isinstance(value, list) or not value:
            raise kctx.error(f"must be a non-empty list of vertex ids, got {value!r}")
        ids = [kctx.integer(v, "every id") for v in value]
        bad = [i for i in ids if not 0 <= i < n]
        if bad:
            raise kctx.error(f"vertex id {bad[0]} out of range (the mesh has {n} vertices, ids 0..{n - 1})")
        arr = np.array(ids, dtype=np.int64)
        u, c = np.unique(arr, return_counts=True)
        if (c > 1).any():
            raise kctx.error(f"vertex {int(u[c > 1][0])} is listed more than once")
        return arr, f"ids ({len(ids)})"
    if kind == "dmat":
        rel = kctx.string(value, "dmat")
        if "group" not in spec:
            raise sctx.error("dmat needs group = <value> (the vertices whose dmat entry equals it)")
        group = sctx.sub("group", sep=".").integer(spec["group"], "group")
        p = resolve_path(base, rel)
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
            ids = np.flatnonzero(pred.evaluate(V)).astype(np.int64)
        except SceneError as exc:  # a bad predicate, or one not finite at some vertex
            raise sctx.error(str(exc)) from None
        if ids.size == 0:
            lo, hi = V.min(axis=0), V.max(axis=0)
            raise sctx.error(
                f"empty selection: no vertex satisfies where = \"{value}\" (the rest mesh spans "
                f"x {lo[0]:.4g}..{hi[0]:.4g}, y {lo[1]:.4g}..{hi[1]:.4g}, z {lo[2]:.4g}..{hi[2]:.4g})")
        return ids, f"where {value}"
    if kind == "nearest":
        point = kctx.vec3(value, "nearest")
        count = sctx.sub("count", sep=".").integer(spec.get("count", 1), "count", 1, n)
        from scipy.spatial import cKDTree

        _, idx = cKDTree(V).query(point, k=count)
        ids = np.sort(np.atleast_1d(idx).astype(np.int64))
        return ids, f"nearest {point.tolist()} count {count}"
    # box
    if not isinstance(value, list) or len(value) != 2:
        raise kctx.error(f"must be two corners [[x0, y0, z0], [x1, y1, z1]], got {value!r}")
    lo = kctx.vec3(value[0], "box corner 1")
    hi = kctx.vec3(value[1], "box corner 2")
    if (lo > hi).any():
        raise kctx.error(f"the first corner must be the minimum one: {lo.tolist()} > {hi.tolist()} "
                         "in some coordinate")
    ids = np.flatnonzero(((V >= lo) & (V <= hi)).all(axis=1)).astype(np.int64)
    if ids.size == 0:
        raise sctx.error(f"empty selection: no vertex inside box {lo.tolist()}..{hi.tolist()}")
    return ids, f"box {lo.tolist()}..{hi.tolist()}"
