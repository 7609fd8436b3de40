"""``arap-gle bench gle``: interactive GLE re-solves for a fixed handle set (r = 300,
l = 50): new targets, new penalties (float64 and float32 bases), and the memory-bandwidth
floor of any re-solve that reads the whole basis."""
from __future__ import annotations

import numpy as np

from ..gle import GLEProblem
from ..kernels.eigenbasis import eigenbasis
from ..kernels.spectral import SpectralKernel
from ..mesh.shapes import icosphere
from .harness import BenchResult, log, median_time, peak_rss_mb
from .meshes import sparse_handles

__all__ = ["bench_gle"]

DEFAULT_REPEATS = 7


def bench_gle(sizes=None, repeats=DEFAULT_REPEATS, armadillo=False):
    """Interactive re-solve: new penalties or new targets for a fixed handle set (r = 300, l = 50)."""
    rows = []
    for s in sizes or (6, 7):
        m = icosphere(s)
        H, C = sparse_handles(m, 50)
        D = C - m.V[H]
        lam, Phi = eigenbasis(m, 300)
        K = SpectralKernel(m, 300, "bilaplacian", eig=(lam, Phi))
        prob = GLEProblem(K, H, gamma=1e-4)
        t_first = median_time(lambda: GLEProblem(K, H, gamma=1e-4).solve(1.1 * D), repeats)
        prob.solve(D)
        prob.solve(D)  # from the second solve on, K[:, H] is kept
        t_targets = median_time(lambda: prob.solve(1.1 * D), repeats)

        def new_penalty():
            K2 = K.with_penalty(("power", 1.5))
            GLEProblem(K2, H, gamma=1e-4).solve(D)
        t_pen = median_time(new_penalty, repeats)
        K32 = SpectralKernel(m, 300, "bilaplacian", eig=(lam, Phi), dtype=np.float32)
        err32 = np.abs(GLEProblem(K32, H, gamma=1e-4).solve(D) - prob.solve(D)).max() / m.bbox_diagonal

        def new_penalty32():
            K2 = K32.with_penalty(("power", 1.5))
            GLEProblem(K2, H, gamma=1e-4).solve(D)
        t_pen32 = median_time(new_penalty32, repeats)
        # the floor: one pass over Φ (n×r float64), which any re-solve of all n vertices reads
        c = np.ones((Phi.shape[1], 3))
        t_floor = median_time(lambda: Phi @ c, repeats)
        # the machine's read bandwidth on the same array (a sum reads Φ once, nothing else):
        # no exact re-solve with new penalties can beat Φ.nbytes / bandwidth
        t_read = median_time(lambda: Phi.sum(), repeats)
        gb, bw = Phi.nbytes / 1e9, Phi.nbytes / t_read / 1e9
        rows.append({"mesh": f"icosphere {m.n}", "targets_ms": 1e3 * t_targets, "first_ms": 1e3 * t_first,
                     "pen_ms": 1e3 * t_pen, "pen32_ms": 1e3 * t_pen32, "err32": err32,
                     "numpy_ms": 1e3 * t_floor, "gb": gb, "bw": bw, "floor_ms": 1e3 * gb / bw,
                     "peak_rss_mb": peak_rss_mb()})
        log(f"  {m.n}: new targets {1e3*t_targets:.1f} ms, new penalties {1e3*t_pen:.1f} ms "
             f"(float32 Φ: {1e3*t_pen32:.1f} ms, {err32:.1e} of the diagonal from float64)")
        del K32
        m.cache.clear()
    return BenchResult(f"GLE re-solve, r = 300, l = 50, bi-Laplacian, gamma = 1e-4, medians of {repeats}", rows, [
        ("mesh", "mesh"), ("targets_ms", "new targets (K[:, H] kept)", "{:.1f} ms"),
        ("first_ms", "first solve of a handle set", "{:.1f} ms"), ("pen_ms", "new penalties", "{:.1f} ms"),
        ("pen32_ms", "new penalties, Φ in float32", "{:.1f} ms"), ("err32", "float32 − float64 (of diagonal)", "{:.1e}"),
        ("numpy_ms", "numpy Φ @ c", "{:.1f} ms"), ("gb", "Φ (n×300) size", "{:.2f} GB"),
        ("bw", "read bandwidth (Φ.sum())", "{:.1f} GB/s"), ("floor_ms", "floor: size / bandwidth", "{:.1f} ms"),
        ("peak_rss_mb", "peak RSS (process)", "{:.0f} MB")])
