"""Kernels from a scene's ``[method.kernel]`` table (or the same ``dict`` in Python)::

    [method.kernel]
    type = "spectral"        # "spectral" | "exact" | "wavelets" | "local-wavelets"
    r = 100                  # spectral: number of eigenpairs
    dtype = "float64"        # spectral: storage of the eigenbasis, "float64" | "float32"
    penalty = "bilaplacian"  # "gradient" | "bilaplacian" | ["power", k] | [mu_1, ..., mu_r]
                             # (exact: "gradient" | "bilaplacian" | "bilaplacian_mesh";
                             #  wavelets: ["alpha", a] | ["beta", b];
                             #  wavelets also: operator = "mesh" | "mesh-linear" | "pointcloud",
                             #  levels = 0 (all; "mesh": its default, 18),
                             #  precision = 1e-6, construction = "auto" | "dense" | "sparse";
                             #  local-wavelets: ["alpha", a] | ["beta", b], spacing = 2.0,
                             #  reach = 0.5, precision = 1e-6: the localised heat frame of
                             #  each handle set, arap_gle.kernels.localized; no [roi])
"""
from __future__ import annotations

from ..validate import check_choice, check_number, suggest

__all__ = ["make_kernel", "normalize", "KERNEL_KEYS"]

KERNEL_KEYS = {
    "spectral": {"type": "spectral", "r": 100, "penalty": "bilaplacian", "dtype": "float64"},
    "exact": {"type": "exact", "penalty": "gradient"},
    "wavelets": {"type": "wavelets", "operator": "mesh", "levels": 0, "penalty": ["alpha", 4.0],
                 "precision": 1e-6, "construction": "auto"},
    "local-wavelets": {"type": "local-wavelets", "penalty": ["alpha", 4.0], "spacing": 2.0,
                       "reach": 0.5, "precision": 1e-6},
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
        raise ValueError(f"[method.kernel]: unknown type {kind!r}{suggest(kind, KERNEL_KEYS)}; "
                         f"expected one of {', '.join(KERNEL_KEYS)}")
    allowed = KERNEL_KEYS[kind]
    for k in table:
        if k not in allowed:
            raise ValueError(f"[method.kernel]: unknown key {k!r} for a {kind} kernel{suggest(k, allowed)}; "
                             f"accepted: {', '.join(sorted(allowed))}")
    return {**allowed, **table}


def make_kernel(mesh, table, roi=None):
    """Build the kernel a ``[method.kernel]`` table describes (see module docstring), on a
    region of interest when ``roi`` is given (:mod:`arap_gle.kernels.roi`)."""
    t = normalize(table)
    kind = t["type"]
    if kind == "exact":
        from .exact import KINDS, ExactKernel
        check_choice(t["penalty"], KINDS, "[method.kernel]: an exact kernel's penalty")
        return ExactKernel(mesh, t["penalty"], roi=roi)
    if kind == "spectral":
        from .spectral import SpectralKernel
        n = mesh.n if roi is None or roi.is_full else roi.n
        try:
            r = check_number(t["r"], "r", lo=1, hi=n, integer=True)
        except ValueError:
            where = "n" if roi is None else "the ROI's size"
            raise ValueError(f"[method.kernel]: r must be a whole number between 1 and {where} = {n}, "
                             f"got {t['r']!r}") from None
        check_choice(t["dtype"], ("float64", "float32"), "[method.kernel]: dtype")
        return SpectralKernel(mesh, r, _penalty(t["penalty"]), dtype=t["dtype"], roi=roi)
    if kind == "local-wavelets":
        from .localized import LocalWaveletKernel
        if roi is not None and not roi.is_full:
            raise ValueError("[method.kernel]: a local-wavelets kernel is local by construction "
                             "and takes no [roi]; remove the scene's [roi] or choose another kernel")
        spacing = check_number(t["spacing"], "[method.kernel]: spacing", lo=0.0)
        reach = check_number(t["reach"], "[method.kernel]: reach", lo=0.0)
        return LocalWaveletKernel(mesh, penalty=_penalty(t["penalty"]), spacing=float(spacing),
                                  reach=float(reach), precision=float(t["precision"]))
    from .wavelets import CONSTRUCTIONS, WaveletKernel
    try:
        levels = check_number(t["levels"], "levels", lo=0, hi=128, integer=True)
    except ValueError:
        raise ValueError(f"[method.kernel]: levels must be a whole number from 0 (until one function "
                         f"per component) to 128, got {t['levels']!r}") from None
    check_choice(t["construction"], CONSTRUCTIONS, "[method.kernel]: construction")
    return WaveletKernel(mesh, operator=t["operator"], levels=levels or None,
                         penalty=_penalty(t["penalty"]), precision=float(t["precision"]),
                         construction=t["construction"], roi=roi)
