"""``arap-gle bench editor|gle|eigen|wavelets`` (``bench arap`` is in :mod:`arap_gle.bench`)."""
from __future__ import annotations

import numpy as np

from .bench import _log, _median_time, machine, sphere_handles


def _sparse_handles(mesh, l=50):
    """``l`` handles: half spread over the bottom cap (fixed), half over the top cap (moved)."""
    H, C = sphere_handles(mesh)
    z = mesh.V[H, 2]
    bot = np.flatnonzero(z < np.median(mesh.V[:, 2]))
    top = np.flatnonzero(z >= np.median(mesh.V[:, 2]))
    pick = np.concatenate([bot[np.linspace(0, bot.size - 1, l // 2).astype(int)],
                           top[np.linspace(0, top.size - 1, l - l // 2).astype(int)]])
    return H[pick], C[pick]


def bench_editor(sizes=None, repeats=5, armadillo=False):
    """Editor iteration and handle-set change vs libigl; Anderson vs plain iteration counts."""
    import igl

    from . import shapes
    from .editor import Editor
    from .libigl_arap import libigl_arap_data

    rows = []
    for s in sizes or (6, 7):
        m = shapes.icosphere(s)
        H, C = _sparse_handles(m, 50)
        _log(f"editor on icosphere {m.n}, l = {H.size}")
        ed = Editor(m)
        ed.solve(H, C, iterations=1)
        # past l/3 iterations the editor keeps K[:, H] (steady state: one solve per iteration)
        U = ed.solve(H, C, iterations=H.size // 3 + 2).U
        t1 = _median_time(lambda: ed.solve(H, C, iterations=1, init=U), repeats)
        t6 = _median_time(lambda: ed.solve(H, C, iterations=6, init=U), repeats)
        it_ours = (t6 - t1) / 5
        data = libigl_arap_data(m, H)
        st = {"U": U.copy()}

        def it_igl():
            st["U"] = igl.arap_solve(C, data, st["U"])
        it_igl()
        it_lib = _median_time(it_igl, repeats)
        # a new handle set: the other 50 of a shifted selection
        H2, C2 = _sparse_handles(m, 52)
        H2, C2 = H2[1:-1], C2[1:-1]

        def change_ours():
            ed.kernel._cols.clear()  # cold: no column of the new set is cached
            ed._key = None
            ed.solve(H2, C2, iterations=1, init=U)
        t_change = _median_time(change_ours, max(3, repeats // 2))

        def change_igl():
            d = libigl_arap_data(m, H2)
            igl.arap_solve(C2, d, U)
        t_change_igl = _median_time(change_igl, max(3, repeats // 2))
        rows.append((f"icosphere {m.n}", it_ours, it_lib, t_change, t_change_igl))
        _log(f"  iteration {1e3*it_ours:.1f} ms vs {1e3*it_lib:.1f} ms; new handles + first solve "
             f"{t_change:.2f} s vs {t_change_igl:.2f} s")
        m.cache.clear()
    table = ["| mesh | editor: 1 iteration | libigl: 1 iteration | ratio | new handle set + first solve | libigl: precompute + 1 iteration | speed-up |",
             "|---|---|---|---|---|---|---|"]
    for lab, a, b, c, d in rows:
        table.append(f"| {lab} | {1e3*a:.1f} ms | {1e3*b:.1f} ms | {a/b:.2f} | {c:.2f} s | {d:.2f} s | {d/c:.1f}× |")
    table += ["", *_anderson_table()]
    return (f"Editor (exact gradient kernel, gamma = 0, 50 handles) vs libigl arap_solve, medians of "
            f"{repeats}; {machine()}"), table, rows


def _anderson_table(tol=1e-5):
    """Iterations to a relative energy change below ``tol``, plain vs Anderson, from rest:
    the 90° bend (bar_bend at t = 1) and a 90° twist (bar_twist at t = 0.5; the full 180°
    twist in one step can turn either way and is decided by round-off), plus the energy
    each reaches there and after 3000 iterations."""
    from pathlib import Path

    from .editor import Editor
    from .scene import load_scene

    scenes = Path(__file__).resolve().parents[1] / "scenes"
    out = [f"| edit (from rest) | iterations to rel. change < {tol:g}: plain / Anderson | ratio "
           "| energy there: plain / Anderson | iterations to E ≤ E*(1 + 1e-5): plain / Anderson | ratio "
           "| after 3000 iterations: plain / Anderson |",
           "|---|---|---|---|---|---|---|"]
    for name, t, label in (("bar_twist", 0.5, "bar_twist, 90° twist"), ("bar_bend", 1.0, "bar_bend, 90° bend")):
        sc = load_scene(scenes / f"{name}.toml")
        H, C = sc.handles(), sc.targets(t)
        res = {}
        for acc in (None, "anderson"):
            r = Editor(sc.mesh, accelerate=acc).solve(H, C, iterations=3000, tol=0.0)
            e = np.array(r.energies)
            rel = np.abs(np.diff(e)) / np.abs(e[:-1])
            k = int(np.argmax(rel < tol)) + 1 if np.any(rel < tol) else None
            res[acc] = (k, e[k] if k else float("nan"), e[-1], e)
        (pk, pe, pf, pt), (ak, ae, af, at) = res[None], res["anderson"]
        estar = min(pf, af)  # E*: the lowest energy either reached

        def reach(e):
            hit = np.flatnonzero(e <= estar * (1 + 1e-5))
            return int(hit[0]) + 1 if hit.size else None
        pr, ar = reach(pt), reach(at)
        ratio = f"{pk / ak:.1f}×" if pk and ak else "-"
        ratio2 = f"{pr / ar:.1f}×" if pr and ar else "-"
        out.append(f"| {label} | {pk} / {ak} | {ratio} | {pe:.8g} / {ae:.8g} | {pr} / {ar} | {ratio2} "
                   f"| {pf:.10g} / {af:.10g} |")
        _log(f"  {label}: plain {pk}, Anderson {ak}")
    return out


def bench_gle(sizes=None, repeats=7, armadillo=False):
    """Interactive re-solve: new penalties or new targets for a fixed handle set (r = 300, l = 50)."""
    from . import shapes
    from .eigenbasis import eigenbasis
    from .gle import GLEProblem
    from .kernels import SpectralKernel

    rows = []
    for s in sizes or (6, 7):
        m = shapes.icosphere(s)
        H, C = _sparse_handles(m, 50)
        D = C - m.V[H]
        lam, Phi = eigenbasis(m, 300)
        K = SpectralKernel(m, 300, "bilaplacian", eig=(lam, Phi))
        prob = GLEProblem(K, H, gamma=1e-4)
        t_first = _median_time(lambda: GLEProblem(K, H, gamma=1e-4).solve(1.1 * D), repeats)
        prob.solve(D)
        prob.solve(D)  # from the second solve on, K[:, H] is kept
        t_targets = _median_time(lambda: prob.solve(1.1 * D), repeats)

        def new_penalty():
            K2 = K.with_penalty(("power", 1.5))
            GLEProblem(K2, H, gamma=1e-4).solve(D)
        t_pen = _median_time(new_penalty, repeats)
        K32 = SpectralKernel(m, 300, "bilaplacian", eig=(lam, Phi), dtype=np.float32)
        err32 = np.abs(GLEProblem(K32, H, gamma=1e-4).solve(D) - prob.solve(D)).max() / m.bbox_diagonal

        def new_penalty32():
            K2 = K32.with_penalty(("power", 1.5))
            GLEProblem(K2, H, gamma=1e-4).solve(D)
        t_pen32 = _median_time(new_penalty32, repeats)
        # the floor: one pass over Φ (n×r float64), which any re-solve of all n vertices reads
        c = np.ones((Phi.shape[1], 3))
        t_floor = _median_time(lambda: Phi @ c, repeats)
        # the machine's read bandwidth on the same array (a sum reads Φ once, nothing else):
        # no exact re-solve with new penalties can beat Φ.nbytes / bandwidth
        t_read = _median_time(lambda: Phi.sum(), repeats)
        rows.append((f"icosphere {m.n}", t_targets, t_first, t_pen, t_pen32, err32, t_floor,
                     Phi.nbytes / 1e9, Phi.nbytes / t_read / 1e9))
        _log(f"  {m.n}: new targets {1e3*t_targets:.1f} ms, new penalties {1e3*t_pen:.1f} ms "
             f"(float32 Φ: {1e3*t_pen32:.1f} ms, {err32:.1e} of the diagonal from float64)")
        del K32
        m.cache.clear()
    table = ["| mesh | new targets (K[:, H] kept) | first solve of a handle set | new penalties | new penalties, Φ in float32 | float32 − float64 (of diagonal) | numpy Φ @ c | Φ (n×300) size | read bandwidth (Φ.sum()) | floor: size / bandwidth |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for lab, a, a1, b, b32, e32, f, gb, bw in rows:
        table.append(f"| {lab} | {1e3*a:.1f} ms | {1e3*a1:.1f} ms | {1e3*b:.1f} ms | {1e3*b32:.1f} ms | "
                     f"{e32:.1e} | {1e3*f:.1f} ms | {gb:.2f} GB | {bw:.1f} GB/s | {1e3*gb/bw:.1f} ms |")
    return f"GLE re-solve, r = 300, l = 50, medians of {repeats}; {machine()}", table, rows


def _dict_table(rows):
    """A markdown table of a list of dicts with the same keys (floats to 3 digits)."""
    keys = list(rows[0]) if rows else []
    table = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    for r in rows:
        table.append("| " + " | ".join(f"{v:.3g}" if isinstance(v, float) else str(v) for v in r.values()) + " |")
    return table


def bench_eigen(sizes=None, repeats=1, armadillo=False):
    from solvers.bench_eigen import bench_eigen as run
    sizes = sizes or (10242, 40962)
    rows = run(n_targets=tuple(sizes), r=300, repeats=repeats)
    table = _dict_table(rows)
    return f"300 smallest eigenpairs of A φ = λ M φ; {machine()}", table, rows


def bench_wavelets(sizes=None, repeats=3, armadillo=False):
    from solvers.bench_wavelets import bench_wavelets as run
    rows = run(sizes=tuple(sizes or (482, 964, 2000)), repeats=repeats)
    table = _dict_table(rows)
    return f"Diffusion wavelet construction, ours vs vitali; {machine()}", table, rows


def bench_wavelets_sparse(sizes=None, repeats=3, armadillo=False):
    """The sparse wavelet construction (solvers.diffusion_wavelets_sparse) on the kNN and
    mesh operators of Fibonacci spheres, each size in its own process (peak memory is that
    run's), beside the dense construction (n ≤ 10k) and vitali (n ≤ 2000)."""
    from solvers.bench_wavelets import bench_sparse
    rows = bench_sparse(tuple(sizes or (964, 2000, 10000, 40000, 100000)), repeats=repeats,
                        dense_max=10000, vitali_max=2000)
    table = ["| n | operator | sparse build | K[:, H] (10 columns) | peak RSS | levels | dims = dense | "
             "kernel error α=2 / α=4 | dense build (s) | vitali (s) |",
             "|---|---|---|---|---|---|---|---|---|---|"]

    def f(v, fmt):
        return "–" if v is None else format(v, fmt)
    for r in rows:
        if "error" in r:
            table.append(f"| {r['n']} | {r['operator']} | failed: {r['error']} |||||||")
            continue
        table.append(
            f"| {r['n']} | {r['operator']} | {r['sparse_s']:.2f} s | {r['kernel_cols_s']:.2f} s | "
            f"{r['peak_rss_mb']:.0f} MB | {r['levels']} | {r.get('same_dims', '–')} | "
            f"{f(r.get('kernel_rel_err_a2'), '.1e')} / {f(r.get('kernel_rel_err_a4'), '.1e')} | "
            f"{f(r.get('dense_s'), '.1f')} | {f(r.get('vitali_s'), '.2f')} |")
    return (f"Diffusion wavelets, sparse construction (medians of {repeats} up to 20k, one run above); "
            f"{machine()}"), table, rows
