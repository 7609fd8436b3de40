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

Sparse construction (``solvers/diffusion_wavelets_sparse.py``)
--------------------------------------------------------------
``python -m solvers.bench_wavelets --sparse [sizes...]`` times
``diffusion_wavelets_sparse`` on two operators per size, each size and operator in its own
subprocess so that the peak resident memory (``resource.getrusage``, ``ru_maxrss``) is that
of one construction:

* ``knn``: the point-cloud operator above on the Fibonacci sphere;
* ``mesh``: ``T = I − τ M^{-1/2} A M^{-1/2}`` (``A = −cotmatrix``, Voronoi mass, libigl;
  ``τ = 1/λ_max`` by ``eigsh``) on the convex-hull triangulation of the same points (a
  closed sphere mesh with exactly n vertices). Built here: ``solvers`` does not import
  ``arap_gle``.

Reported: construction seconds (operator assembly excluded), the seconds of one
``kernel_columns`` with 10 handles (α = 4), peak RSS of the process, levels and dims, the
orthogonality of the exact eigenvectors the tree stores, and, where the dense construction
runs (``--dense-max``, default 4000), its time and the agreement: same dims, and
``max |K_sparse[:, H] − K_dense[:, H]| / max |K_dense[:, H]|`` for α = 2, 4.
vitali runs up to ``--vitali-max`` (default 2000) vertices on the kNN operator.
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


# --------------------------------------------------------------------------------------
# the sparse construction
# --------------------------------------------------------------------------------------
def sphere_mesh_operator(n: int):
    """(T, mass): the mesh-native operator on the convex hull of the n-point Fibonacci sphere."""
    import igl
    import scipy.sparse.linalg as spla
    from scipy.spatial import ConvexHull

    V = sphere_points(n)
    F = ConvexHull(V).simplices.astype(np.int64)
    # orient outwards
    c = V[F].mean(axis=1)
    nrm = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    flip = np.einsum("ij,ij->i", nrm, c) < 0
    F[flip] = F[flip][:, ::-1]
    L = igl.cotmatrix(V, F)
    M = igl.massmatrix(V, F, igl.MASSMATRIX_TYPE_VORONOI)
    mass = np.asarray(M.diagonal()).ravel()
    s = sp.diags(1.0 / np.sqrt(mass))
    S = (s @ (-L) @ s).tocsr()
    S = 0.5 * (S + S.T)
    lam, vec = spla.eigsh(S, k=1, which="LA", tol=1e-10)
    lmax = float(lam[0]) + float(np.linalg.norm(S @ vec[:, 0] - lam[0] * vec[:, 0])) + 1e-12 * float(lam[0])
    return (sp.eye(n, format="csr") - S / lmax).tocsr(), mass


def _operator(n, which, k=10):
    if which == "knn":
        return knn_diffusion_operator(sphere_points(n), k=k)
    return sphere_mesh_operator(n)[0]


def bench_sparse_one(n: int, which: str, precision: float = 1e-6, repeats: int = 3,
                     dense_max: int = 4000, vitali_max: int = 2000, vitali_budget: float = 120.0) -> dict:
    """One size and operator, in this process (see the module docstring)."""
    import resource

    try:
        from .diffusion_wavelets_sparse import diffusion_wavelets_sparse
    except ImportError:
        from solvers.diffusion_wavelets_sparse import diffusion_wavelets_sparse
    T = _operator(n, which)
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    st = {}
    reps = repeats if n <= 20000 else 1
    t, runs, tree = _time(lambda: diffusion_wavelets_sparse(T, precision, stats=st), reps)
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
        diffusion_wavelets = _ours()
        td, _, dtree = _time(lambda: diffusion_wavelets(T, precision), 1)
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
    if which == "knn" and n <= vitali_max:
        import vitali

        tv, runs, vt = _time(lambda: vitali.diffusion_wavelets(
            T, levels=64, precision=precision, stop_fcns=1), repeats, vitali_budget)
        row["vitali_s"] = tv
        row["vitali_levels"] = int(vt.levels)
    return row


def bench_sparse(sizes=(964, 2000, 10000), operators=("knn", "mesh"), **kw) -> list[dict]:
    """``bench_sparse_one`` for every size and operator, each in a fresh subprocess."""
    import json
    import subprocess
    import sys

    rows = []
    for n in sizes:
        for which in operators:
            cmd = [sys.executable, "-m", "solvers.bench_wavelets", "--one", str(n), which,
                   json.dumps(kw)]
            out = subprocess.run(cmd, capture_output=True, text=True,
                                 cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
            if out.returncode != 0:
                rows.append({"n": n, "operator": which, "error": out.stderr.strip().splitlines()[-1:]})
            else:
                rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
            print(_format_sparse([rows[-1]], header=len(rows) == 1), flush=True)
    return rows


def _format_sparse(rows, header=True) -> str:
    lines = []
    if header:
        lines.append(f"{'n':>7} {'op':>5} {'sparse s':>9} {'K[:,H] s':>9} {'peak MB':>8} "
                     f"{'levels':>6} {'r top/bot':>9} {'orth':>8} {'dense s':>8} {'dims=':>5} "
                     f"{'errK a2':>8} {'errK a4':>8} {'vitali s':>8}")
    for r in rows:
        if "error" in r:
            lines.append(f"{r['n']:>7} {r['operator']:>5} failed: {r['error']}")
            continue
        lines.append(
            f"{r['n']:>7} {r['operator']:>5} {r['sparse_s']:>9.3f} {r['kernel_cols_s']:>9.3f} "
            f"{r['peak_rss_mb']:>8.0f} {r['levels']:>6} {str(r['r_top']) + '/' + str(r['r_bot']):>9} "
            f"{r['orth_exact_eigvecs']:>8.1e} {_f(r.get('dense_s'), '8.2f'):>8} "
            f"{str(r.get('same_dims', '-')):>5} {_f(r.get('kernel_rel_err_a2'), '8.1e'):>8} "
            f"{_f(r.get('kernel_rel_err_a4'), '8.1e'):>8} {_f(r.get('vitali_s'), '8.2f'):>8}")
    return "\n".join(lines)


if __name__ == "__main__":  # pragma: no cover
    import sys

    if len(sys.argv) > 1 and sys.argv[1] == "--one":
        import json

        kw = json.loads(sys.argv[4]) if len(sys.argv) > 4 else {}
        print(json.dumps(bench_sparse_one(int(sys.argv[2]), sys.argv[3], **kw)))
        sys.exit(0)
    if len(sys.argv) > 1 and sys.argv[1] == "--sparse":
        kw = {}
        rest = []
        it = iter(sys.argv[2:])
        for a in it:
            if a == "--dense-max":
                kw["dense_max"] = int(next(it))
            elif a == "--vitali-max":
                kw["vitali_max"] = int(next(it))
            else:
                rest.append(int(a))
        res = bench_sparse(rest or [964, 2000, 10000], **kw)
        for r in res:
            print(r)
        sys.exit(0)
    args = [int(a) for a in sys.argv[1:]] or [482, 964, 2000]
    res = bench_wavelets(args, verbose=True)
    for r in res:
        print(r["n"], "ours V dims", r["ours_vdims"])
        print(r["n"], "vitali V dims", r["vitali_vdims"])
