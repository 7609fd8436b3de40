"""``arap-gle bench arap``: one ARAP iteration and the precompute, ours vs libigl."""
from __future__ import annotations

import igl
import numpy as np

from ..methods.arap import free_factor
from solvers.rotations import closest_rotations

from ..methods.arap_energy import ArapEnergy
from ..methods.libigl_arap import libigl_arap_data
from .harness import BenchResult, log, markdown_table, median_time, peak_rss_mb
from .meshes import bench_meshes, sphere_handles

__all__ = ["bench_arap", "bench_tets", "planar_row", "PLANAR_DIVISIONS"]

DEFAULT_REPEATS = 5


def _sides(m, energy, H, C):
    """``(pre_ours, it_ours, pre_igl, it_igl, state, E)``: this project's precompute (energy and the
    hard-handle factor, the mesh's cache cleared first) and one local/global iteration, and
    libigl's precompute and one ``arap_solve`` iteration, each from the handles at ``C``;
    ``state["U"]`` / ``state["igl"]`` are the two sides' iterates, ``E`` ours's energy."""
    def pre_ours():
        m.cache.clear()
        E = ArapEnergy(m, energy)
        free_factor(m, H)
        return E
    E = pre_ours()
    free, fac, AfH = free_factor(m, H)
    fixed = AfH @ C
    U = m.V.copy()
    U[H] = C
    state = {"U": U, "igl": U.copy()}

    def it_ours():
        U = state["U"]
        R, S = E.local(U)
        Un = U.copy()
        Un[free] = fac(E.rhs(R)[free] - fixed)
        E.value(Un, R, S)
        state["U"] = Un

    def pre_igl():
        return libigl_arap_data(m, H, energy)
    data = pre_igl()

    def it_igl():
        state["igl"] = igl.arap_solve(C, data, state["igl"])
    return pre_ours, it_ours, pre_igl, it_igl, state, E


def bench_arap(sizes=None, repeats=DEFAULT_REPEATS, armadillo=True):
    """One ARAP iteration and the precompute, ours vs libigl (spokes and rims)."""
    rows, local_rows = [], []
    for label, m in bench_meshes(sizes, armadillo):
        H, C = sphere_handles(m)
        log(f"{label}: {H.size} handles")
        rep = repeats if m.n < 100_000 else max(3, repeats // 2)

        pre_ours, it_ours, pre_igl, it_igl, state, E = _sides(m, "spokes_and_rims", H, C)
        t_pre = median_time(pre_ours, max(3, rep // 2))
        it_ours()
        t_it = median_time(it_ours, rep)
        t_pre_igl = median_time(pre_igl, max(3, rep // 2))
        it_igl()
        t_it_igl = median_time(it_igl, rep)
        rows.append({"mesh": label, "n": m.n, "ours_iter_ms": 1e3 * t_it, "igl_iter_ms": 1e3 * t_it_igl,
                     "iter_ratio": t_it / t_it_igl, "ours_pre_s": t_pre, "igl_pre_s": t_pre_igl,
                     "pre_ratio": t_pre / t_pre_igl, "peak_rss_mb": peak_rss_mb()})
        log(f"  iteration {1e3*t_it:.1f} ms vs libigl {1e3*t_it_igl:.1f} ms; precompute {t_pre:.2f} s vs {t_pre_igl:.2f} s")
        local_rows.append(_local_step_row(label, m, E, state["U"], rep))
        m.cache.clear()
    res = BenchResult(
        f"ARAP (spokes and rims): one iteration and the precompute, ours vs libigl; medians of "
        f"{repeats} runs", rows,
        [("mesh", "mesh"), ("ours_iter_ms", "ours: 1 iteration", "{:.1f} ms"),
         ("igl_iter_ms", "libigl: 1 iteration", "{:.1f} ms"), ("iter_ratio", "ratio", "{:.2f}"),
         ("ours_pre_s", "ours: precompute", "{:.2f} s"), ("igl_pre_s", "libigl: precompute", "{:.2f} s"),
         ("pre_ratio", "ratio", "{:.2f}"), ("peak_rss_mb", "peak RSS (process)", "{:.0f} MB")])
    res.extra = (
        "The local step and b(R) of one iteration (spokes and rims, at an iterate of the run "
        "above): before, scipy's sparse products with the covariance scatter matrix and the "
        "polar Newton iteration; now, one fused pass per rotation (covariance + quaternion "
        f"fit) and one gather per vertex (solvers/local_step.py); medians of {repeats}\n\n"
        + markdown_table(local_rows, [
            ("mesh", "mesh"), ("old_fit_ms", "before: covariances + rotations", "{:.1f} ms"),
            ("new_fit_ms", "fused", "{:.1f} ms"), ("old_rhs_ms", "before: b(R)", "{:.1f} ms"),
            ("new_rhs_ms", "gather", "{:.1f} ms"), ("old_value_ms", "before: energy", "{:.1f} ms"),
            ("new_value_ms", "now", "{:.1f} ms"), ("speedup", "speed-up (sum)", "{:.1f}×"),
            ("diff", "max |R_new − R_old|", "{:.1e}")]))
    res.extra += _planar_table(sizes, repeats)
    return res


#: the planar benchmark's rectangle: 633 × 159 = 100,647 vertices (the issue's 100k)
PLANAR_DIVISIONS = (632, 158)


def _planar_table(sizes, repeats) -> str:
    """The 2-D row (issue 24): a smaller rectangle when the benchmark runs on small sizes
    (``sizes`` given, as the tests do)."""
    div = PLANAR_DIVISIONS if sizes is None or max(sizes) >= 7 else (64, 16)
    row = planar_row(div, repeats)
    return ("\n\nPlanar ARAP (2 × 2 rotations, libigl's dim = 2; spokes and rims; a jittered "
            f"rectangle, the left end held, the right end turned and moved); medians of {repeats}\n\n"
            + markdown_table([row], [
                ("mesh", "mesh"), ("ours_iter_ms", "ours: 1 iteration", "{:.1f} ms"),
                ("igl_iter_ms", "libigl dim = 2: 1 iteration", "{:.1f} ms"),
                ("iter_ratio", "ratio", "{:.2f}"), ("ours_pre_s", "ours: precompute", "{:.2f} s"),
                ("igl_pre_s", "libigl: precompute", "{:.2f} s"),
                ("ours_peak_mb", "ours: peak (tracemalloc, precompute + iteration)", "{:.0f} MB"),
                ("peak_rss_mb", "peak RSS (process)", "{:.0f} MB"), ("diff", "largest U − U_igl after 5 (of the diagonal)", "{:.1e}")]))


def planar_row(divisions=PLANAR_DIVISIONS, repeats=DEFAULT_REPEATS) -> dict:
    """One planar ARAP iteration and the precompute, ours (:class:`PlanarArapEnergy`) vs
    libigl's ``dim = 2`` on a jittered rectangle of ``divisions`` cells; with the peak memory
    of ours (numpy's allocations, tracemalloc) and of the process, and the agreement of the
    two after 5 iterations from the same start."""
    import tracemalloc

    from ..mesh.planar import rectangle
    from ..methods.arap_energy import PlanarArapEnergy

    m = rectangle((4.0, 1.0), divisions, jitter=0.2, seed=0)
    V = m.V
    left = np.flatnonzero(V[:, 0] < 1e-9)
    right = np.flatnonzero(V[:, 0] > 4 - 1e-9)
    H = np.concatenate([left, right])
    c, s = np.cos(0.8), np.sin(0.8)
    C = V[H].copy()
    C[left.size:, :2] = (V[right, :2] - [4, 0.5]) @ np.array([[c, -s], [s, c]]).T + [3.3, 1.6]
    label = f"rectangle {m.n}"
    log(f"{label}: {H.size} handles (planar)")
    rep = repeats if m.n < 100_000 else max(3, repeats // 2)

    def pre_ours():
        m.cache.clear()
        E = PlanarArapEnergy(m, "spokes_and_rims")
        free_factor(m, H)
        return E
    tracemalloc.start()
    E = pre_ours()
    free, fac, AfH = free_factor(m, H)
    fixed = np.ascontiguousarray((AfH @ C)[:, :2])
    U = m.V.copy()
    U[H] = C
    state = {"U": U}

    def it_ours():  # what arap's planar global step does: x and y solved, z = 0 kept
        U = state["U"]
        R, S = E.local(U)
        Un = U.copy()
        Un[free, :2] = fac(E.rhs_plane(R, free, fixed))
        E.value(Un, R, S)
        state["U"] = Un
    it_ours()
    ours_peak = tracemalloc.get_traced_memory()[1] / 2**20
    tracemalloc.stop()
    t_pre = median_time(pre_ours, max(3, rep // 2))
    E = pre_ours()
    free, fac, AfH = free_factor(m, H)
    state["U"] = U.copy()
    t_it = median_time(it_ours, rep)

    def pre_igl():
        return libigl_arap_data(m, H, "spokes_and_rims", dim=2)
    t_pre_igl = median_time(pre_igl, max(3, rep // 2))
    data = pre_igl()
    C2 = np.ascontiguousarray(C[:, :2])
    st = {"U": np.ascontiguousarray(U[:, :2])}

    def it_igl():
        st["U"] = igl.arap_solve(C2, data, st["U"])
    it_igl()
    t_it_igl = median_time(it_igl, rep)
    # agreement: 5 iterations of each from the same start
    a, b = U.copy(), np.ascontiguousarray(U[:, :2])
    data = pre_igl()
    for _ in range(5):
        R, _S = E.local(a)
        a = a.copy()
        a[free, :2] = fac(E.rhs_plane(R, free, fixed))
        b = igl.arap_solve(C2, data, b)
    diff = float(np.abs(a[:, :2] - b).max() / m.bbox_diagonal)
    log(f"  planar iteration {1e3*t_it:.1f} ms vs libigl dim=2 {1e3*t_it_igl:.1f} ms; "
        f"precompute {t_pre:.2f} s vs {t_pre_igl:.2f} s; peak {ours_peak:.0f} MB")
    m.cache.clear()
    return {"mesh": label, "n": m.n, "ours_iter_ms": 1e3 * t_it, "igl_iter_ms": 1e3 * t_it_igl,
            "iter_ratio": t_it / t_it_igl, "ours_pre_s": t_pre, "igl_pre_s": t_pre_igl,
            "ours_peak_mb": ours_peak, "peak_rss_mb": peak_rss_mb(), "diff": diff}


def _local_step_row(label, m, E, U, repeats):
    """The local step before and after the fused kernels, on the same iterate."""
    CSM, CSMt, A, n = E.CSM, E.CSM.T.tocsr(), E._A, m.n

    def old_fit():
        S = (CSM @ U).reshape(3, n, 3)
        return closest_rotations(S.transpose(1, 2, 0), method="polar"), S

    R_old, S_old = old_fit()
    R_new, S_new = E.local(U)
    t = {"old_fit": median_time(old_fit, repeats), "new_fit": median_time(lambda: E.local(U), repeats),
         "old_rhs": median_time(lambda: (CSMt @ np.ascontiguousarray(
             R_old.transpose(2, 0, 1)).reshape(3 * n, 3)) / E.c, repeats),
         "new_rhs": median_time(lambda: E.rhs(R_new), repeats),
         "old_value": median_time(lambda: float(np.sum(U * (A @ U)))
                                  + float(np.einsum("rba,arb->", R_old, S_old)), repeats),
         "new_value": median_time(lambda: E.value(U, R_new, S_new), repeats)}
    row = {"mesh": label, **{f"{k}_ms": 1e3 * v for k, v in t.items()},
           "speedup": sum(t[k] for k in t if k.startswith("old")) / sum(t[k] for k in t if k.startswith("new")),
           "diff": float(np.abs(R_new - R_old).max())}
    log(f"  local step {row['old_fit_ms']:.1f} → {row['new_fit_ms']:.1f} ms, b(R) {row['old_rhs_ms']:.1f} → "
        f"{row['new_rhs_ms']:.1f} ms, energy {row['old_value_ms']:.1f} → {row['new_value_ms']:.1f} ms")
    return row


#: ``bench tets``: voxels per side of the tetrahedralised cubes (6 tets per voxel, (k+1)³
#: vertices): 9,261 and 103,823 vertices
TET_SIZES = (20, 46)


def _tet_handles(m):
    """The bottom face fixed, the top face moved up and sideways (a shear-and-stretch)."""
    z = m.V[:, 2]
    lo, hi = np.flatnonzero(z <= z.min() + 1e-9), np.flatnonzero(z >= z.max() - 1e-9)
    H = np.concatenate([lo, hi])
    C = m.V[H].copy()
    C[lo.size:] += [0.2, 0.0, 0.15]
    return H, C


def _tet_precompute_and_iterate(m, H, C, side):
    """``side``'s ("ours" or "libigl") precompute for handles ``H`` and one iteration."""
    U = m.V.copy()
    U[H] = C
    if side == "ours":
        E = ArapEnergy(m, "elements")
        free, fac, AfH = free_factor(m, H)
        R, S = E.local(U)
        U[free] = fac(E.rhs(R)[free] - AfH @ C)
        E.value(U, R, S)
    else:
        data = libigl_arap_data(m, H, "elements")
        igl.arap_solve(C, data, U)


def _tet_memory_child(V, T, H, C, side, q):
    """In a fresh process: ``side``'s precompute and one iteration; puts its peak RSS above
    the resident memory after the imports and the mesh (MB)."""
    import resource

    from ..mesh.tetmesh import TetMesh, tet_grid

    small = tet_grid(2)  # compiled code loaded (numba's caches) before the measurement
    _tet_precompute_and_iterate(small, np.array([0]), small.V[[0]], side)
    m = TetMesh(V, T)
    with open("/proc/self/statm") as fh:
        base = int(fh.read().split()[1]) * resource.getpagesize() / 2**20
    try:  # reset the high-water mark (Linux): the imports' peak is not the method's
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
    except OSError:
        pass
    _tet_precompute_and_iterate(m, H, C, side)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    try:
        with open("/proc/self/status") as fh:
            peak = next(int(line.split()[1]) for line in fh if line.startswith("VmHWM")) / 1024.0
    except (OSError, StopIteration):
        pass
    q.put(peak - base)


def _tet_memory(m, H, C, side):
    """Peak memory (MB) of ``side``'s precompute and one iteration, in a process of its own
    (spawned: numba's OpenMP threads make a fork unsafe); NaN if it could not be measured."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    p = ctx.Process(target=_tet_memory_child, args=(np.asarray(m.V), np.asarray(m.T), H, C, side, q))
    p.start()
    try:
        out = q.get(timeout=3600)
    except Exception:  # the child died: not measured
        out = float("nan")
    p.join()
    return out


def bench_tets(sizes=None, repeats=DEFAULT_REPEATS, armadillo=False):
    """One ARAP iteration (elements energy: one rotation per tet) and the precompute, ours vs
    libigl, on tetrahedralised cubes (``sizes``: voxels per side, :data:`TET_SIZES`); the
    peak memory of each side's precompute and iteration in a forked process of its own
    (``armadillo`` is ignored: the solids are generated)."""
    from ..mesh.tetmesh import tet_grid

    rows = []
    for k in sizes or TET_SIZES:
        m = tet_grid(int(k), jitter=0.2)
        H, C = _tet_handles(m)
        label = f"tet cube {k}³×6 ({m.n:,} v., {m.m:,} tets)"
        log(f"{label}: {H.size} handles")
        rep = repeats if m.n < 50_000 else max(3, repeats // 2)
        rep_pre = max(3, rep // 2) if m.n < 50_000 else 1  # a large precompute once

        pre_ours, it_ours, pre_igl, it_igl, state, _ = _sides(m, "elements", H, C)
        t_pre = median_time(pre_ours, rep_pre)
        t_pre_igl = median_time(pre_igl, rep_pre)
        it_ours()
        it_igl()
        # interleaved, so that both sides see the same load of the machine
        t_ours, t_igl = [], []
        for _ in range(rep):
            t_ours.append(median_time(it_ours, 1))
            t_igl.append(median_time(it_igl, 1))
        t_it, t_it_igl = float(np.median(t_ours)), float(np.median(t_igl))
        diff = float(np.abs(state["U"] - state["igl"]).max() / m.bbox_diagonal)
        mem_ours, mem_igl = _tet_memory(m, H, C, "ours"), _tet_memory(m, H, C, "libigl")
        rows.append({"mesh": label, "n": m.n, "tets": m.m, "ours_iter_ms": 1e3 * t_it,
                     "igl_iter_ms": 1e3 * t_it_igl, "iter_ratio": t_it / t_it_igl,
                     "ours_pre_s": t_pre, "igl_pre_s": t_pre_igl, "pre_ratio": t_pre / t_pre_igl,
                     "ours_mem_mb": mem_ours, "igl_mem_mb": mem_igl, "diff": diff})
        log(f"  iteration {1e3*t_it:.1f} ms vs libigl {1e3*t_it_igl:.1f} ms; precompute "
            f"{t_pre:.2f} s vs {t_pre_igl:.2f} s; memory {mem_ours:.0f} vs {mem_igl:.0f} MB")
        m.cache.clear()
    return BenchResult(
        f"Tet ARAP (elements energy, one rotation per tet): one iteration and the precompute, "
        f"ours vs libigl, on jittered tetrahedralised cubes; iterations interleaved, medians of "
        f"{repeats}; peak memory of precompute + one iteration, each side in a process of its own",
        rows,
        [("mesh", "mesh"), ("ours_iter_ms", "ours: 1 iteration", "{:.1f} ms"),
         ("igl_iter_ms", "libigl: 1 iteration", "{:.1f} ms"), ("iter_ratio", "ratio", "{:.2f}"),
         ("ours_pre_s", "ours: precompute", "{:.2f} s"), ("igl_pre_s", "libigl: precompute", "{:.2f} s"),
         ("pre_ratio", "ratio", "{:.2f}"), ("ours_mem_mb", "ours: peak memory", "{:.0f} MB"),
         ("igl_mem_mb", "libigl: peak memory", "{:.0f} MB"),
         ("diff", "iterates apart (of the diagonal)", "{:.1e}")])
