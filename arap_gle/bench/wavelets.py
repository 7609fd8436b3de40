"""Benchmark: our diffusion wavelets (solvers/diffusion_wavelets.py) against ``vitali``'s.

What is compared, exactly
-------------------------
For each size ``n`` we build ONE operator and hand the SAME scipy CSR matrix to both:

* points: ``n`` points of the Fibonacci (golden-spiral) sphere, a quasi-uniform,
  icosphere-like sampling with exactly ``n`` points (482, 964 are not icosphere counts);
* operator: the library's point-cloud diffusion, the paper's (§6;
  :func:`arap_gle.kernels.diffusion.pointcloud_operator`, what ``WaveletKernel`` builds
  with ``operator="pointcloud"``): Gaussian weights ``exp(-d²/σ²)`` to the ``k = 10``
  nearest neighbours (σ the median neighbour distance), symmetrised ``W = max(W, Wᵀ)``,
  normalised ``P = D^-1/2 W D^-1/2`` and made lazy, ``T = (I + P)/2`` (symmetric,
  spectrum in [0, 1]).
  ``vitali.diffusion_wavelets`` takes an operator (dense or scipy sparse), not points, so
  no parameter matching is needed;
* both at ``precision = 1e-6``, both run to the end (ours: one function per component;
  vitali: ``levels=64`` so that its level cap is never hit, ``stop_fcns=1``), both
  producing a full orthonormal basis with wavelets. Only the construction from the
  operator is timed (ours includes densifying it); operator assembly is not.

The level dims of both trees are reported: they agree to within a function or two per
level (same level numbering: vitali's level j is our V_j / W_j).

``ours_s`` is the default construction (``localize=True``: localised functions);
``ours_eig_s`` is ``localize=False`` (eigenvectors; same subspaces, same kernels).

Timings are medians over ``repeats`` runs (vitali: fewer once ``vitali_budget`` seconds
have been spent on one size). The machine's 1-minute load average is recorded because the
2 cores are shared: multithreaded OpenBLAS slows down badly when the cores are busy (run
with ``OPENBLAS_NUM_THREADS=1`` for stable numbers; the variable is recorded too).

Run: ``arap-gle bench wavelets [--sizes 482,964,2000]``.

Sparse construction (``solvers/diffusion_wavelets_sparse.py``)
--------------------------------------------------------------
``arap-gle bench wavelets-sparse [--sizes ...]`` times
``diffusion_wavelets_sparse`` on two operators per size, each size and operator in its own
subprocess so that the peak resident memory (``resource.getrusage``, ``ru_maxrss``) is that
of one construction:

* ``knn``: the point-cloud operator above on the Fibonacci sphere;
* ``mesh``: ``T = I − τ M^{-1/2} A M^{-1/2}`` (``A = −cotmatrix``, Voronoi mass, libigl;
  ``τ = 1/λ_max`` by ``eigsh``, :func:`arap_gle.kernels.diffusion.mesh_operator`) on the
  convex-hull triangulation of the same points (a closed sphere mesh with exactly n
  vertices).

Reported: construction seconds (operator assembly excluded), the seconds of one
``kernel_columns`` with 10 handles (α = 4), peak RSS of the process, levels and dims, the
orthogonality of the exact eigenvectors the tree stores, and, where the dense construction
runs (``--dense-max``, default 4000), its time and the agreement: same dims, and
``max |K_sparse[:, H] − K_dense[:, H]| / max |K_dense[:, H]|`` for α = 2, 4.
vitali runs up to ``--vitali-max`` (default 2000) vertices on the kNN operator.
"""
from __future__ import annotations

import os

import numpy as np
import scipy.sparse as sp

from solvers.diffusion_wavelets import diffusion_wavelets
from solvers.diffusion_wavelets_sparse import diffusion_wavelets_sparse

from ..kernels.diffusion import mesh_operator, pointcloud_operator
from ..mesh.mesh import Mesh
from .harness import BenchResult, log, timed

__all__ = ["bench_wavelets", "bench_wavelets_sparse", "sphere_points", "sphere_mesh_operator"]

DEFAULT_REPEATS = 3


def sphere_points(n: int) -> np.ndarray:
    """``n`` points of the Fibonacci sphere (unit radius), n×3."""
    i = np.arange(n) + 0.5
    phi = np.arccos(1.0 - 2.0 * i / n)
    theta = np.pi * (1.0 + 5.0 ** 0.5) * i
    return np.c_[np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)]


def _time(fn, repeats, budget=None):
    """``(median seconds, runs, last value)`` of :func:`arap_gle.bench.harness.timed`."""
    t = timed(fn, repeats, budget=budget)
    return t.seconds, t.runs, t.value


def wavelet_rows(sizes=(482, 964, 2000), repeats=3, *, precision=1e-6, k=10,
                   vitali_max_n: int | None = 4000, vitali_budget: float = 60.0,
                   eig_variant: bool = True, verbose: bool = False) -> list[dict]:
    """Time our construction against vitali's on the same operator; one dict per size.

    Keys: ``n, nnz, ours_s, ours_eig_s, vitali_s, ratio`` (ours_s / vitali_s),
    ``ratio_eig``, ``ours_runs, vitali_runs, ours_levels, vitali_levels, ours_vdims,
    vitali_vdims`` (dim V_1..V_m), ``ours_orth`` (max |BᵀB - I|), ``load1`` (1-minute load
    average before the size), ``openblas_threads`` (the environment variable or None).
    vitali is skipped (``None`` entries) above ``vitali_max_n`` vertices.
    """
    rows = []
    for n in sizes:
        n = int(n)
        T = pointcloud_operator(sphere_points(n), k=k)
        row = {"n": n, "nnz": int(T.nnz), "load1": round(os.getloadavg()[0], 2),
               "openblas_threads": os.environ.get("OPENBLAS_NUM_THREADS")}
        t, runs, tree = _time(lambda: diffusion_wavelets(T, precision), repeats)
        B = tree.basis()
        dims = tree.level_dims()
        row.update(ours_s=t, ours_runs=runs, ours_levels=tree.n_levels,
                   ours_vdims=[n - sum(dims[:j]) for j in range(1, tree.n_levels + 1)],
                   ours_orth=float(np.max(np.abs(B.T @ B - np.eye(n)))) if n <= 4000 else None)
        del tree, B
        if eig_variant:
            t, _, _ = _time(lambda: diffusion_wavelets(T, precision, localize=False), repeats)
            row["ours_eig_s"] = t
        else:
            row["ours_eig_s"] = None
        if vitali_max_n is None or n <= vitali_max_n:
            import vitali

            t, runs, vt = _time(lambda: vitali.diffusion_wavelets(
                T, levels=64, precision=precision, stop_fcns=1), repeats, vitali_budget)
            row.update(vitali_s=t, vitali_runs=runs, vitali_levels=int(vt.levels),
                       vitali_vdims=[int(d) for d in vt.scaling_dimensions()])
            row["ratio"] = row["ours_s"] / t
            row["ratio_eig"] = row["ours_eig_s"] / t if row["ours_eig_s"] else None
        else:
            row.update(vitali_s=None, vitali_runs=0, vitali_levels=None, vitali_vdims=None,
                       ratio=None, ratio_eig=None)
        rows.append(row)
        if verbose:
            log(f"n = {row['n']}: ours {row['ours_s']:.3f} s, vitali {row['vitali_s']} s")
    return rows


# --------------------------------------------------------------------------------------
# the sparse construction
# --------------------------------------------------------------------------------------
def sphere_mesh(n: int) -> Mesh:
    """The convex hull of the n-point Fibonacci sphere, oriented outwards."""
    from scipy.spatial import ConvexHull

    V = sphere_points(n)
    F = ConvexHull(V).simplices.astype(np.int64)
    c = V[F].mean(axis=1)  # orient outwards
    nrm = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    flip = np.einsum("ij,ij->i", nrm, c) < 0
    F[flip] = F[flip][:, ::-1]
    return Mesh(V, F, name=f"fibonacci sphere {n}")


def sphere_mesh_operator(n: int):
    """The mesh-native operator ``I − τS`` on the convex hull of the n-point Fibonacci sphere."""
    return mesh_operator(sphere_mesh(n))


def _operator(n, which, k=10):
    """The operator ``T`` of ``which`` ("knn", "mesh", "heat": its ``I − τS``)."""
    return _operator_and_thresholds(n, which, k)[0]


def _operator_and_thresholds(n, which, k=10, precision=1e-6):
    """``(T, thresholds)``: the operator, and the heat levels' thresholds (``None``: the ε
    rule) for ``which = "heat"`` (what ``WaveletKernel(mesh, "mesh")`` builds)."""
    if which == "knn":
        return pointcloud_operator(sphere_points(n), k=k), None
    if which == "heat":
        from ..kernels.heat import (heat_cutoffs, heat_linear_operator, heat_schedule,
                                    heat_thresholds, local_resolution)
        mesh = sphere_mesh(n)
        T, tau = heat_linear_operator(mesh)
        t, m = heat_schedule(mesh, precision=precision)
        # the tree merges below the finest local resolved band, as WaveletKernel's does
        res = float(local_resolution(mesh).max())
        return T, heat_thresholds(heat_cutoffs(t, m, precision, resolution=res), tau)
    return sphere_mesh_operator(n), None


def _vitali_row(T, precision, repeats, budget) -> dict:
    """vitali's construction on the operator ``T`` (the same matrix as ours):
    ``{"vitali_s", "vitali_levels"}``."""
    import vitali

    tv, _, vt = _time(lambda: vitali.diffusion_wavelets(
        T, levels=64, precision=precision, stop_fcns=1), repeats, budget)
    return {"vitali_s": tv, "vitali_levels": int(vt.levels)}


def bench_local_one(n: int, repeats: int = 3, rho: float = 0.2, vitali_max: int = 0,
                    vitali_budget: float = 120.0, precision: float = 1e-6, **_) -> dict:
    """The localised heat frame (:class:`arap_gle.kernels.localized.LocalHeatFrame`) of a cap
    of geodesic radius ``rho`` around the north pole of the n-vertex sphere mesh (and the
    vertex at the south pole), in this process: seconds, functions, levels, Riesz bounds,
    peak RSS. Sparse products only (no factorisation: the linear-solver backend plays no
    role)."""
    import resource

    from ..kernels.localized import LocalHeatFrame

    mesh = sphere_mesh(n)
    V = mesh.V / np.linalg.norm(mesh.V, axis=1)[:, None]
    geo = np.arccos(np.clip(V[:, 2], -1.0, 1.0))
    H = np.concatenate([np.flatnonzero(geo <= rho), [int(np.argmin(V[:, 2]))]])
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    t, runs, fr = _time(lambda: LocalHeatFrame(mesh).frame(H), repeats if n <= 20000 else 1)
    a, b = fr.frame_bounds()
    tab = fr.table()
    row = {"n": n, "operator": "local frame", "nnz": int(mesh.A.nnz), "sparse_s": t,
           "sparse_runs": runs, "functions": fr.r, "levels": f"{tab[0]['level']}..{tab[-1]['level']}",
           "frame_bounds": (a, b), "handles": int(H.size), "rss_before_mb": rss0,
           "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
           "load1": round(os.getloadavg()[0], 2)}
    if n <= vitali_max:
        # vitali beside it: its whole tree of the same surface's operator I − τS (the heat
        # levels' operator; vitali has no localised functions of a handle set)
        from ..kernels.heat import heat_linear_operator
        row.update(_vitali_row(heat_linear_operator(mesh)[0], precision, repeats, vitali_budget))
        row["vitali_ratio"] = row["sparse_s"] / row["vitali_s"]
    return row


def bench_sparse_one(n: int, which: str, precision: float = 1e-6, repeats: int = 3,
                     dense_max: int = 4000, vitali_max: int = 2000, vitali_budget: float = 120.0) -> dict:
    """One size and operator, in this process (see the module docstring); ``which =
    "local"``: :func:`bench_local_one`."""
    import resource

    if which == "local":
        return bench_local_one(n, repeats, vitali_max=vitali_max, vitali_budget=vitali_budget,
                               precision=precision)
    T, th = _operator_and_thresholds(n, which, precision=precision)
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    st = {}
    reps = repeats if n <= 20000 else 1
    t, runs, tree = _time(lambda: diffusion_wavelets_sparse(T, precision, stats=st,
                                                                  thresholds=th), reps)
    H = np.linspace(0, n - 1, 10).astype(np.int64)
    w4 = np.arange(1, tree.n_levels + 2, dtype=float) ** 4
    w4[-1] = w4[-2]
    tk, _, Ks = _time(lambda: tree.kernel_columns(w4, H), 3)
    X = np.hstack([tree.X_top, tree.X_bot])
    orth = float(np.max(np.abs(X.T @ X - np.eye(X.shape[1])))) if X.shape[1] else 0.0
    row = {"n": n, "operator": which, "nnz": int(T.nnz), "sparse_s": t, "sparse_runs": runs,
           "kernel_cols_s": tk, "levels": tree.n_levels, "dims": tree.level_dims(),
           "r_top": st["r_top"], "r_bot": st["r_bot"], "factorizations": st["factorizations"],
           "seconds_levels": st["seconds_levels"], "seconds_eigs": st["seconds_eigs"],
           "orth_exact_eigvecs": orth, "degree": st["degree"],
           "rss_before_mb": rss0, "load1": round(os.getloadavg()[0], 2),
           "openblas_threads": os.environ.get("OPENBLAS_NUM_THREADS")}
    row["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    if n <= dense_max:
        td, _, dtree = _time(lambda: diffusion_wavelets(T, precision, thresholds=th), 1)
        row["dense_s"] = td
        row["dense_dims"] = dtree.level_dims()
        row["same_dims"] = dtree.level_dims() == tree.level_dims()
        for a in (2, 4):
            w = np.arange(1, tree.n_levels + 2, dtype=float) ** a
            w[-1] = w[-2]
            Kd = dtree.kernel_columns(w, H)
            row[f"kernel_rel_err_a{a}"] = float(np.max(np.abs(tree.kernel_columns(w, H) - Kd))
                                               / np.max(np.abs(Kd)))
        del dtree
    if which in ("knn", "heat") and n <= vitali_max:
        # the same matrix to vitali (heat: I − τS, whose bands are the heat levels; vitali
        # makes its own dyadic levels of it)
        row.update(_vitali_row(T, precision, repeats, vitali_budget))
        row["vitali_ratio"] = row["sparse_s"] / row["vitali_s"]
    return row


def bench_sparse(sizes=(964, 2000, 10000), operators=("knn", "mesh", "heat"), **kw) -> list[dict]:
    """``bench_sparse_one`` for every size and operator, each in a fresh subprocess."""
    import json
    import subprocess
    import sys

    rows = []
    for n in sizes:
        for which in operators:
            cmd = [sys.executable, "-m", "arap_gle.bench.wavelets", "--one", str(n), which,
                   json.dumps(kw)]
            out = subprocess.run(cmd, capture_output=True, text=True)
            if out.returncode != 0:
                rows.append({"n": n, "operator": which, "error": out.stderr.strip().splitlines()[-1:]})
            else:
                rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
            log(f"n = {n} ({which}): {rows[-1].get('sparse_s', rows[-1].get('error'))}")
    return rows


def bench_wavelets(sizes=None, repeats=DEFAULT_REPEATS, armadillo=False):
    """``arap-gle bench wavelets``: the dense construction against vitali."""
    rows = wavelet_rows(sizes=tuple(sizes or (482, 964, 2000)), repeats=repeats, verbose=True)
    return BenchResult(f"Diffusion wavelet construction, ours vs vitali (medians of {repeats})", rows, [
        ("n", "n"), ("ours_s", "ours (s)", "{:.3f}"), ("ours_eig_s", "ours, eigenvectors (s)", "{:.3f}"),
        ("vitali_s", "vitali (s)", "{:.2f}"), ("ratio", "ours / vitali", "{:.3f}"),
        ("ours_levels", "levels (ours)"), ("vitali_levels", "levels (vitali)"), ("load1", "load")])


def bench_wavelets_sparse(sizes=None, repeats=DEFAULT_REPEATS, armadillo=False):
    """``arap-gle bench wavelets-sparse``: the sparse construction on the kNN, linear mesh
    (``mesh``: ``I − τS``) and heat (``heat``: the default mesh wavelets, physical time)
    operators of Fibonacci spheres, each size in its own process (peak memory is that
    run's), beside the dense construction (n ≤ 10k) and vitali (n ≤ 2000)."""
    rows = bench_sparse(tuple(sizes or (964, 2000, 10000, 40000, 100000)), repeats=repeats,
                        operators=("knn", "mesh", "heat", "local"), dense_max=10000, vitali_max=2000)
    from solvers.backends import has_cholmod

    backend = "CHOLMOD" if has_cholmod() else "SuperLU (no CHOLMOD)"
    for r in rows:
        if "error" in r:
            r["sparse_s"] = f"failed: {r['error']}"
        else:
            r["errs"] = (f"{r.get('kernel_rel_err_a2', float('nan')):.1e} / "
                         f"{r.get('kernel_rel_err_a4', float('nan')):.1e}")
            r["backend"] = "none (matvecs)" if r["operator"] == "local frame" else backend
            if "frame_bounds" in r:
                r["errs"] = (f"{r['functions']} functions, levels {r['levels']}, Riesz "
                             f"[{r['frame_bounds'][0]:.1g}, {r['frame_bounds'][1]:.3g}]")
    return BenchResult(f"Diffusion wavelets, sparse construction (medians of {repeats} up to 20k, one run above)",
                       rows, [("n", "n"), ("operator", "operator"), ("sparse_s", "sparse build", "{:.2f} s"),
                              ("kernel_cols_s", "K[:, H] (10 columns)", "{:.2f} s"),
                              ("peak_rss_mb", "peak RSS", "{:.0f} MB"), ("levels", "levels"),
                              ("backend", "LDLᵀ backend"),
                              ("same_dims", "dims = dense"), ("errs", "kernel error α=2 / α=4"),
                              ("dense_s", "dense build (s)", "{:.1f}"), ("vitali_s", "vitali (s)", "{:.2f}"),
                              ("vitali_ratio", "ours / vitali", "{:.3f}")])


if __name__ == "__main__":  # pragma: no cover - one size in its own process (bench_sparse)
    import json
    import sys

    if len(sys.argv) > 1 and sys.argv[1] == "--one":
        kw = json.loads(sys.argv[4]) if len(sys.argv) > 4 else {}
        print(json.dumps(bench_sparse_one(int(sys.argv[2]), sys.argv[3], **kw)))
        sys.exit(0)
