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

__all__ = ["bench_gle", "bench_rotation"]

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


# ---------------------------------------------------------------------------- bench rotation
def bench_rotation(sizes=None, repeats=5, armadillo=False):
    """``arap-gle bench rotation``: one rotation-aware edit (:func:`~arap_gle.rotation_editing`:
    the rotations' GLE, the Poisson solve, the GLE correction) beside one gradient-editing
    GLE solve with the same exact kernel (``gle_solve``: ``K[H, H]`` and one apply), on the
    icosphere with the benchmark's 50 sparse handles in two groups (fixed bottom cap, lifted
    and turned top cap). One-shot: a new handle set every time (no kept system, no kept
    columns); per frame: the same handles, new targets (``K[H, H]`` and ``K[:, H]`` kept).
    The two one-shot timings alternate in one loop; the ratio is the median of the pairs'.

    What the two one-shot sides share, so that the ratio compares the edits and nothing
    else: the mesh's operators, the kernel's factorisation of the grounded ``A`` and the
    lower factor of its ``K[H, H]`` are made before the loop (they are per mesh); per handle
    set each side makes its own ``K[H, H]``; neither evaluates an energy (the rotation
    edit's ARAP energy is made when its result's ``energies`` is read: measured apart, the
    "ARAP energy" column). Also measured once: the factorisation of the free block
    ``A_ff`` (the handle rows eliminated), which would make the edit's three solves two
    but costs more than the whole edit (the Dirichlet route, not taken)."""
    import scipy.sparse as sp
    from solvers.cholesky import cholesky
    from ..gle import gle_solve
    from ..kernels.exact import ExactKernel
    from ..methods.rotation_editing import rotation_editing
    from .harness import timed
    rows = []
    for s in sizes or (7,):
        m = icosphere(s)
        H, C = sparse_handles(m, 50)
        groups = (m.V[H, 2] > np.median(m.V[:, 2])).astype(np.int64)
        free = np.setdiff1d(np.arange(m.n), H)
        t_dirichlet = timed(lambda: cholesky(sp.csr_matrix(m.A)[free][:, free].tocsc()), 1).seconds
        for kind in ("gradient", "bilaplacian"):
            K = ExactKernel(m, kind)

            def fresh():  # a one-shot edit: nothing kept from the last one
                K.clear_columns()
                K.__dict__.pop("_rotation_problems", None)

            def grad():
                fresh()
                return gle_solve(K, H, C - m.V[H])

            def rot():
                fresh()
                return rotation_editing(m, H, C, K, groups=groups)
            grad(), rot().energy  # factorisations, numba, the energy's operators
            tg, tr = [], []
            for _ in range(repeats):
                tg.append(timed(grad, 1).seconds)
                tr.append(timed(rot, 1).seconds)
            pairs = np.array(tr) / np.array(tg)
            ratio = float(np.median(pairs))
            fresh()
            for f in (1.0, 1.01):  # frames 1–2: the system, then K[:, H], are made and kept
                rotation_editing(m, H, C * f, K, groups=groups)
            t_frame = timed(lambda: rotation_editing(m, H, C * 1.02, K, groups=groups), repeats).seconds
            results = [rotation_editing(m, H, C, K, groups=groups) for _ in range(repeats)]
            it = iter(results)
            t_energy = timed(lambda: next(it).energy, repeats).seconds  # the lazy energy, first read
            t_linear = None
            if kind == "gradient":  # the rotation-blind exact editor with its own factorisation
                from ..methods.linear import gradient_editing
                gradient_editing(m, H, C)
                t_linear = timed(lambda: gradient_editing(m, H, 1.01 * C), repeats).seconds
            prob = GLEProblem(K, H)
            prob.solve(C - m.V[H])
            prob.solve(C - m.V[H])
            t_gframe = timed(lambda: prob.solve(1.02 * (C - m.V[H])), repeats).seconds
            rows.append({"mesh": f"icosphere {m.n}", "kernel": f"exact {kind}",
                         "grad_ms": 1e3 * float(np.median(tg)), "rot_ms": 1e3 * float(np.median(tr)),
                         "ratio": ratio, "pairs": f"{pairs.min():.2f}–{pairs.max():.2f}",
                         "of_medians": float(np.median(tr) / np.median(tg)), "energy_ms": 1e3 * t_energy, "rot_frame_ms": 1e3 * t_frame,
                         "grad_frame_ms": 1e3 * t_gframe,
                         "linear_ms": float("nan") if t_linear is None else 1e3 * t_linear,
                         "dirichlet_ms": 1e3 * t_dirichlet})
            log(f"  {m.n} {kind}: gradient-editing solve {rows[-1]['grad_ms']:.0f} ms, rotation edit "
                f"{rows[-1]['rot_ms']:.0f} ms ({ratio:.2f}×); per frame {1e3 * t_frame:.0f} ms")
            del K, prob, results, it
        m.cache.clear()
    return BenchResult(f"rotation-aware edit (rotation-gle) against one gradient-editing GLE solve, "
                       f"50 handles in 2 groups, hard, medians of {repeats}; one-shot: both sides "
                       f"with the mesh's factorisations made, their own K[H, H], no energy", rows, [
        ("mesh", "mesh"), ("kernel", "kernel"),
        ("grad_ms", "gradient-editing solve (one-shot)", "{:.0f} ms"),
        ("rot_ms", "rotation edit (one-shot)", "{:.0f} ms"), ("ratio", "rotation / gradient", "{:.2f}×"),
        ("pairs", "pairs: range", "{}"), ("of_medians", "ratio of the medians", "{:.2f}×"),
        ("energy_ms", "ARAP energy of the result (when read)", "{:.0f} ms"),
        ("rot_frame_ms", "rotation edit per frame (same handles)", "{:.0f} ms"),
        ("grad_frame_ms", "gradient-editing re-solve per frame", "{:.0f} ms"),
        ("linear_ms", "gradient_editing (linear.py, factor kept)", "{:.0f} ms"),
        ("dirichlet_ms", "factorisation of A_ff (per handle set)", "{:.0f} ms")])
