"""``arap-gle bench``: timings side by side with the peers, in one process.

Machines are noisy: every number is the median of several runs, and the ratio
ours/peer is computed from the medians of the same run. No test asserts a timing.
"""
from __future__ import annotations

import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"


def _median_time(fn, repeats):
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts)


def _log(msg):
    sys.stderr.write(f"[bench] {msg}\n")
    sys.stderr.flush()


def machine() -> str:
    import os
    try:
        cpu = next(l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name"))
    except Exception:
        cpu = platform.processor() or "unknown CPU"
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, numpy {np.__version__}"


def bench_meshes(sizes=None, armadillo=True):
    """(label, Mesh) pairs: icospheres (subdivisions 4..7: 2.5k, 10k, 41k, 164k vertices)
    and the armadillo."""
    from . import shapes
    from .mesh import load_mesh
    subs = sizes or (4, 5, 6, 7)
    out = [(f"icosphere {m.n}", m) for m in map(shapes.icosphere, subs)]
    if armadillo and (SHARED / "armadillo.obj").exists():
        out.append(("armadillo 43243", load_mesh(SHARED / "armadillo.obj")))
    return out


def sphere_handles(mesh):
    """A benchmark edit: the top cap (z > 0.8 of the extent) lifted and twisted, the bottom cap fixed."""
    z = mesh.V[:, 2]
    lo, hi = z.min(), z.max()
    top = np.flatnonzero(z > hi - 0.1 * (hi - lo))
    bot = np.flatnonzero(z < lo + 0.1 * (hi - lo))
    H = np.concatenate([bot, top])
    C = mesh.V[H].copy()
    c, s = np.cos(0.6), np.sin(0.6)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    ctr = mesh.V[top].mean(0)
    C[bot.size:] = (mesh.V[top] - ctr) @ Rz.T + ctr + [0, 0, 0.3 * (hi - lo)]
    return H, C


def bench_arap(sizes=None, repeats=5, armadillo=True):
    """One ARAP iteration and the precompute, ours vs libigl (spokes and rims)."""
    import igl

    from .arap import _free_factor
    from .arap_energy import ArapEnergy
    from .libigl_arap import libigl_arap_data
    from solvers.cholesky import available_backends

    rows = []
    for label, m in bench_meshes(sizes, armadillo):
        H, C = sphere_handles(m)
        _log(f"{label}: {H.size} handles")
        rep = repeats if m.n < 100_000 else max(3, repeats // 2)

        def pre_ours():
            m.cache.clear()
            E = ArapEnergy(m, "spokes_and_rims")
            _free_factor(m, H)
            return E
        t_pre = _median_time(pre_ours, max(3, rep // 2))
        E = pre_ours()
        free, fac, AfH = _free_factor(m, H)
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
        t_it = _median_time(it_ours, rep)

        def pre_igl():
            return libigl_arap_data(m, H, "spokes_and_rims")
        t_pre_igl = _median_time(pre_igl, max(3, rep // 2))
        data = pre_igl()
        st = {"U": U.copy()}

        def it_igl():
            st["U"] = igl.arap_solve(C, data, st["U"])
        it_igl()
        t_it_igl = _median_time(it_igl, rep)
        rows.append({"mesh": label, "n": m.n, "ours_iter_ms": 1e3 * t_it, "igl_iter_ms": 1e3 * t_it_igl,
                     "iter_ratio": t_it / t_it_igl, "ours_pre_s": t_pre, "igl_pre_s": t_pre_igl,
                     "pre_ratio": t_pre / t_pre_igl})
        _log(f"  iteration {1e3*t_it:.1f} ms vs libigl {1e3*t_it_igl:.1f} ms; precompute {t_pre:.2f} s vs {t_pre_igl:.2f} s")
        m.cache.clear()
    header = (f"ARAP (spokes and rims), medians of {repeats} runs; Cholesky backend "
              f"{available_backends()[0]}; {machine()}")
    table = ["| mesh | ours: 1 iteration | libigl: 1 iteration | ratio | ours: precompute | libigl: precompute | ratio |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        table.append(f"| {r['mesh']} | {r['ours_iter_ms']:.1f} ms | {r['igl_iter_ms']:.1f} ms | {r['iter_ratio']:.2f} "
                     f"| {r['ours_pre_s']:.2f} s | {r['igl_pre_s']:.2f} s | {r['pre_ratio']:.2f} |")
    return header, table, rows


def cli_bench(args) -> int:
    sizes = tuple(int(s) for s in args.sizes.split(",")) if args.sizes else None
    if args.what == "arap":
        header, table, _ = bench_arap(sizes, args.repeats, not args.no_armadillo)
    else:
        from . import bench_more
        fn = getattr(bench_more, "bench_" + args.what.replace("-", "_"))
        header, table, _ = fn(sizes, args.repeats, not args.no_armadillo)
    print(header)
    print()
    print("\n".join(table))
    return 0
