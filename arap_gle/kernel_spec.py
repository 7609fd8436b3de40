"""Kernels from a scene's ``[method.kernel]`` table (or the same ``dict`` in Python)::

    [method.kernel]
    type = "spectral"        # "spectral" | "exact" | "wavelets"
    r = 100                  # spectral: number of eigenpairs
    dtype = "float64"        # spectral: storage of the eigenbasis, "float64" | "float32"
    penalty = "bilaplacian"  # "gradient" | "bilaplacian" | ["power", k] | [mu_1, ..., mu_r]
                             # (exact: "gradient" | "bilaplacian";
                             #  wavelets: ["alpha", a] | ["beta", b];
                             #  wavelets also: operator = "mesh" | "pointcloud", levels = 0 (all),
                             #  precision = 1e-6, construction = "auto" | "dense" | "sparse")
"""
from __future__ import annotations

import difflib

__all__ = ["make_kernel", "KERNEL_KEYS"]

KERNEL_KEYS = {
    "spectral": {"type": "spectral", "r": 100, "penalty": "bilaplacian", "dtype": "float64"},
    "exact": {"type": "exact", "penalty": "gradient"},
    "wavelets": {"type": "wavelets", "operator": "mesh", "levels": 0, "penalty": ["alpha", 4.0],
                 "precision": 1e-6, "construction": "auto"},
}


def _penalty(v):
    if isinstance(v, list) and len(v) == 2 and isinstance(v[0], str):
        return (v[0], float(v[1]))
    return v


def normalize(table) -> dict:
    """Fill defaults and reject unknown keys (with a suggestion)."""
    if table is None:
        table = {"type": "exact", "penalty": "gradient"}
    if not isinstance(table, dict):
        raise ValueError(f"kernel must be a table, got {table!r}")
    kind = table.get("type", "exact")
    if kind not in KERNEL_KEYS:
        near = difflib.get_close_matches(str(kind), KERNEL_KEYS, n=1)
        hint = f" (did you mean {near[0]!r}?)" if near else ""
        raise ValueError(f"[method.kernel]: unknown type {kind!r}{hint}; expected one of {', '.join(KERNEL_KEYS)}")
    allowed = KERNEL_KEYS[kind]
    for k in table:
        if k not in allowed:
            near = difflib.get_close_matches(k, allowed, n=1)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            raise ValueError(f"[method.kernel]: unknown key {k!r} for a {kind} kernel{hint}; "
                             f"accepted: {', '.join(sorted(allowed))}")
    return {**allowed, **table}


def make_kernel(mesh, table):
    """Build the kernel a ``[method.kernel]`` table describes (see module docstring)."""
    t = normalize(table)
    kind = t["type"]
    if kind == "exact":
        from .kernels import ExactKernel
        return ExactKernel(mesh, t["penalty"])
    if kind == "spectral":
        from .kernels import SpectralKernel
        r = t["r"]
        if isinstance(r, bool) or not isinstance(r, int) or not 1 <= r <= mesh.n:
            raise ValueError(f"[method.kernel]: r must be a whole number between 1 and n = {mesh.n}, got {r!r}")
        if t["dtype"] not in ("float64", "float32"):
            raise ValueError(f"[method.kernel]: dtype must be 'float64' or 'float32', got {t['dtype']!r}")
        return SpectralKernel(mesh, r, _penalty(t["penalty"]), dtype=t["dtype"])
    from .wavelets import WaveletKernel
    levels = t["levels"]
    if isinstance(levels, bool) or not isinstance(levels, int) or not 0 <= levels <= 128:
        raise ValueError(f"[method.kernel]: levels must be a whole number from 0 (until one function "
                         f"per component) to 128, got {levels!r}")
    levels = levels or None
    construction = t["construction"]
    if construction not in ("auto", "dense", "sparse"):
        near = difflib.get_close_matches(str(construction), ("auto", "dense", "sparse"), n=1)
        hint = f" (did you mean {near[0]!r}?)" if near else ""
        raise ValueError(f"[method.kernel]: construction must be 'auto', 'dense' or 'sparse', "
                         f"got {construction!r}{hint}")
    return WaveletKernel(mesh, operator=t["operator"], levels=levels, penalty=_penalty(t["penalty"]),
                         precision=float(t["precision"]), construction=construction)
