"""``arap-gle bench arap``: one ARAP iteration and the precompute, ours vs libigl."""
from __future__ import annotations

import igl
import numpy as np

from ..methods.arap import free_factor
from ..methods.arap_energy import ArapEnergy
from ..methods.libigl_arap import libigl_arap_data
from .harness import BenchResult, log, median_time, peak_rss_mb
from .meshes import bench_meshes, sphere_handles

__all__ = ["bench_arap"]

DEFAULT_REPEATS = 5


def bench_arap(sizes=None, repeats=DEFAULT_REPEATS, armadillo=True):
    """One ARAP iteration and the precompute, ours vs libigl (spokes and rims)."""
    rows = []
    for label, m in bench_meshes(sizes, armadillo):
        H, C = sphere_handles(m)
        log(f"{label}: {H.size} handles")
        rep = repeats if m.n < 100_000 else max(3, repeats // 2)

        def pre_ours():
            m.cache.clear()
            E = ArapEnergy(m, "spokes_and_rims")
            free_factor(m, H)
            return E
        t_pre = median_time(pre_ours, max(3, rep // 2))
        E = pre_ours()
        free, fac, AfH = free_factor(m, H)
        fixed = AfH @ C
        U = m.V.copy()
        U[H] = C
        state = {"U": U}

        def it_ours():
            U = state["U"]
            R, S = E.local(U)
            Un = U.copy()
            Un[free] = fac(E.rhs(R)[free] - fixed)
            E.value(Un, R, S)
            state["U"] = Un
        it_ours()
        t_it = median_time(it_ours, rep)

        def pre_igl():
            return libigl_arap_data(m, H, "spokes_and_rims")
        t_pre_igl = median_time(pre_igl, max(3, rep // 2))
        data = pre_igl()
        st = {"U": U.copy()}

        def it_igl():
            st["U"] = igl.arap_solve(C, data, st["U"])
        it_igl()
        t_it_igl = median_time(it_igl, rep)
        rows.append({"mesh": label, "n": m.n, "ours_iter_ms": 1e3 * t_it, "igl_iter_ms": 1e3 * t_it_igl,
                     "iter_ratio": t_it / t_it_igl, "ours_pre_s": t_pre, "igl_pre_s": t_pre_igl,
                     "pre_ratio": t_pre / t_pre_igl, "peak_rss_mb": peak_rss_mb()})
        log(f"  iteration {1e3*t_it:.1f} ms vs libigl {1e3*t_it_igl:.1f} ms; precompute {t_pre:.2f} s vs {t_pre_igl:.2f} s")
        m.cache.clear()
    return BenchResult(
        f"ARAP (spokes and rims): one iteration and the precompute, ours vs libigl; medians of "
        f"{repeats} runs", rows,
        [("mesh", "mesh"), ("ours_iter_ms", "ours: 1 iteration", "{:.1f} ms"),
         ("igl_iter_ms", "libigl: 1 iteration", "{:.1f} ms"), ("iter_ratio", "ratio", "{:.2f}"),
         ("ours_pre_s", "ours: precompute", "{:.2f} s"), ("igl_pre_s", "libigl: precompute", "{:.2f} s"),
         ("pre_ratio", "ratio", "{:.2f}"), ("peak_rss_mb", "peak RSS (process)", "{:.0f} MB")])
