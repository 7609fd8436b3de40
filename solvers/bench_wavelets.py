"""Benchmark: our diffusion wavelets (solvers/diffusion_wavelets.py) against ``vitali``'s.

What is compared, exactly
-------------------------
For each size ``n`` we build ONE operator and hand the SAME scipy CSR matrix to both:

* points: ``n`` points of the Fibonacci (golden-spiral) sphere, a quasi-uniform,
  icosphere-like sampling with exactly ``n`` points (482, 964 are not icosphere counts);
* operator: the paper's point-cloud diffusion (§6): Gaussian weights
  ``exp(-d²/σ²)`` to the ``k = 10`` nearest neighbours (σ² = median squared neighbour
  distance), symmetrised ``W = max(W, Wᵀ)``, normalised ``P = D^-1/2 W D^-1/2`` and made
  lazy, ``T = (I + P)/2`` (symmetric, spectrum in [0, 1]).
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

Run: ``python -m solvers.bench_wavelets [sizes...]``.
"""
from __future__ import annotations

import os
import statistics
import time

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

__all__ = ["bench_wavelets", "sphere_points", "knn_diffusion_operator"]


def sphere_points(n: int) -> np.ndarray:
    """``n`` points of the Fibonacci sphere (unit radius), n×3."""
    i = np.arange(n) + 0.5
    phi = np.arccos(1.0 - 2.0 * i / n)
    theta = np.pi * (1.0 + 5.0 ** 0.5) * i
    return np.c_[np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)]


def knn_diffusion_operator(X: np.ndarray, k: int = 10) -> sp.csr_matrix:
    """Symmetric lazy Gaussian kNN diffusion ``(I + D^-1/2 W D^-1/2)/2`` (CSR, spectrum [0,1])."""
    X = np.asarray(X, dtype=float)
    n = X.shape[0]
    d, idx = cKDTree(X).query(X, k + 1)
    d, idx = d[:, 1:], idx[:, 1:]
    sigma2 = float(np.median(d ** 2))
    W = sp.csr_matrix((np.exp(-d.ravel() ** 2 / sigma2),
                       (np.repeat(np.arange(n), k), idx.ravel())), shape=(n, n))
    W = W.maximum(W.T)
    deg = np.asarray(W.sum(axis=1)).ravel()
    Dh = sp.diags(1.0 / np.sqrt(deg))
    return ((sp.eye(n) + Dh @ W @ Dh) * 0.5).tocsr()


def _ours():
    try:
        from .diffusion_wavelets import diffusion_wavelets
    except ImportError:  # run as a plain script
        from solvers.diffusion_wavelets import diffusion_wavelets
    return diffusion_wavelets


def _time(fn, repeats, budget=None):
    times, out = [], None
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
        if budget is not None and sum(times) > budget:
            break
    return statistics.median(times), len(times), out


def bench_wavelets(sizes=(482, 964, 2000), repeats=3, *, precision=1e-6, k=10,
                   vitali_max_n: int | None = 4000, vitali_budget: float = 60.0,
                   eig_variant: bool = True, verbose: bool = False) -> list[dict]:
    """Time our construction against vitali's on the same operator; one dict per size.

    Keys: ``n, nnz, ours_s, ours_eig_s, vitali_s, ratio`` (ours_s / vitali_s),
    ``ratio_eig``, ``ours_runs, vitali_runs, ours_levels, vitali_levels, ours_vdims,
    vitali_vdims`` (dim V_1..V_m), ``ours_orth`` (max |BᵀB - I|), ``load1`` (1-minute load
    average before the size), ``openblas_threads`` (the environment variable or None).
    vitali is skipped (``None`` entries) above ``vitali_max_n`` vertices.
    """
    diffusion_wavelets = _ours()
    rows = []
    for n in sizes:
        n = int(n)
        T = knn_diffusion_operator(sphere_points(n), k=k)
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
            print(_format([row], header=len(rows) == 1), flush=True)
    return rows


def _f(x, fmt):
    return "-" if x is None else format(x, fmt)


def _format(rows, header=True) -> str:
    lines = []
    if header:
        lines.append(f"{'n':>6} {'ours s':>8} {'ours eig s':>10} {'vitali s':>9} {'ours/vit':>9} "
                     f"{'eig/vit':>8} {'levels':>7} {'orth':>8} {'load':>5}")
    for r in rows:
        lv = f"{r['ours_levels']}/{_f(r['vitali_levels'], 'd')}"
        lines.append(f"{r['n']:>6} {r['ours_s']:>8.3f} {_f(r['ours_eig_s'], '10.3f'):>10} "
                     f"{_f(r['vitali_s'], '9.3f'):>9} {_f(r['ratio'], '9.3f'):>9} "
                     f"{_f(r['ratio_eig'], '8.3f'):>8} {lv:>7} {_f(r['ours_orth'], '8.1e'):>8} "
                     f"{r['load1']:>5}")
    return "\n".join(lines)


if __name__ == "__main__":  # pragma: no cover
    import sys

    args = [int(a) for a in sys.argv[1:]] or [482, 964, 2000]
    res = bench_wavelets(args, verbose=True)
    for r in res:
        print(r["n"], "ours V dims", r["ours_vdims"])
        print(r["n"], "vitali V dims", r["vitali_vdims"])
