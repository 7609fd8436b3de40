"""Benchmark of ``solvers.eigen.smallest_eigenpairs`` against its peers.

Peers, measured in the same run on the same matrices (``A = -cotmatrix``,
``M`` = Voronoi mass matrix of an icosphere):

* ``eigsh``: ``scipy.sparse.linalg.eigsh(A, k=r, M=M, sigma=-1e-8, which="LM")``
  (shift-invert with SuperLU, ARPACK; eigenvectors returned, like ours);
* ``igl``:   ``igl.spectra.eigs(A, M, r, igl.spectra.EIGS_TYPE_SM)`` (Spectra;
  takes the positive semidefinite ``A = -L`` and returns the pairs in
  descending order).

Usage::

    python -m solvers.bench_eigen                      # 2562, 10242, 40962 vertices, r=300
    python -m solvers.bench_eigen --n 10242 --r 300
    python -m solvers.bench_eigen --n 40962 --peers eigsh igl
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import scipy.sparse as sp

from solvers.eigen import smallest_eigenpairs
from solvers.threads import blas_threads

_SUBDIV = {10 * 4 ** s + 2: s for s in range(0, 9)}  # icosphere vertex counts


def icosphere_matrices(n_target):
    """(A, M) = (-L, M_voronoi) of the trimesh icosphere with n_target vertices."""
    import igl
    import trimesh

    if n_target not in _SUBDIV:
        raise ValueError(f"no icosphere has {n_target} vertices; use one of {sorted(_SUBDIV)}")
    mesh = trimesh.creation.icosphere(subdivisions=_SUBDIV[n_target])
    V = np.asarray(mesh.vertices, dtype=np.float64)
    F = np.asarray(mesh.faces, dtype=np.int64)
    A = (-igl.cotmatrix(V, F)).tocsc()
    M = sp.csc_matrix(igl.massmatrix(V, F, igl.MASSMATRIX_TYPE_VORONOI))
    return A, M


def _rel_diff(lam, ref):
    """Max relative difference over the nonzero eigenvalues, max absolute
    difference over the (numerically) zero ones."""
    lam = np.sort(np.asarray(lam, dtype=float))
    ref = np.sort(np.asarray(ref, dtype=float))
    zero = np.abs(ref) <= 1e-8 * np.max(np.abs(ref))
    rel = float(np.max(np.abs(lam - ref)[~zero] / np.abs(ref[~zero]), initial=0.0))
    absz = float(np.max(np.abs(lam - ref)[zero], initial=0.0))
    return rel, absz


def _residual(A, M, lam, Phi):
    """max_i ||A phi - lam M phi|| / (lam_max ||M phi||)."""
    R = A @ Phi - (M @ Phi) * lam[None, :]
    den = max(float(np.max(np.abs(lam))), 1e-300) * np.linalg.norm(M @ Phi, axis=0)
    return float(np.max(np.linalg.norm(R, axis=0) / den))


def _run_eigsh(A, M, r):
    from scipy.sparse.linalg import eigsh

    lam, Phi = eigsh(A, k=r, M=M, sigma=-1e-8, which="LM")
    o = np.argsort(lam)
    return lam[o], Phi[:, o]


def _run_igl(A, M, r):
    import igl.spectra

    U, S = igl.spectra.eigs(A.tocsc(), M.tocsc(), r, igl.spectra.EIGS_TYPE_SM)
    o = np.argsort(S)
    return np.asarray(S)[o], np.asarray(U)[:, o]


def bench_eigen(n_targets=(2562, 10242, 40962), r=300, repeats=1, peers=("eigsh", "igl"),
                peer_blas_threads=None, verbose=True):
    """Time ours vs the peers on icospheres; returns one dict per (n, solver).

    ``peer_blas_threads``: BLAS threads for the peers (``None``: as the
    environment says; ours always uses its default, one thread).  igl's
    Spectra does not use BLAS.

    Every dict: ``n, r, solver, seconds`` (best of ``repeats``), ``ratio``
    (peer seconds / our seconds, for peers), ``max_rel_diff`` and
    ``max_abs_diff_zero`` (eigenvalues vs ours), ``residual``
    (max ||A phi - lam M phi|| / (lam_max ||M phi||)) and, for ours, ``info``.
    """
    rows = []
    for n_t in n_targets:
        A, M = icosphere_matrices(n_t)
        n = A.shape[0]
        k = min(r, n)
        info = {}
        best, out = np.inf, None
        for _ in range(repeats):
            info = {}
            t = time.perf_counter()
            out = smallest_eigenpairs(A, M, k, info=info)
            best = min(best, time.perf_counter() - t)
        lam, Phi = out
        ours = dict(n=n, r=k, solver="ours", seconds=best, residual=_residual(A, M, lam, Phi),
                    info=info, method=("bands" if info else "dense"))
        rows.append(ours)
        if verbose:
            print(f"n={n:6d} r={k}  ours   {best:8.2f} s  ({ours['method']}; residual "
                  f"{ours['residual']:.1e}; {info.get('bands', '-')} bands, "
                  f"{info.get('factorizations', '-')} factorisations, {info.get('solves', '-')} solves)",
                  flush=True)
        for peer in peers:
            run = {"eigsh": _run_eigsh, "igl": _run_igl}[peer]
            pbest, pout = np.inf, None
            for _ in range(repeats):
                with blas_threads(peer_blas_threads):
                    t = time.perf_counter()
                    pout = run(A, M, k)
                    pbest = min(pbest, time.perf_counter() - t)
            plam, pPhi = pout
            rel, absz = _rel_diff(lam, plam)
            row = dict(n=n, r=k, solver=peer, seconds=pbest, ratio=pbest / best,
                       blas_threads=peer_blas_threads,
                       max_rel_diff=rel, max_abs_diff_zero=absz,
                       residual=_residual(A, M, plam, pPhi))
            rows.append(row)
            if verbose:
                print(f"n={n:6d} r={k}  {peer:6s} {pbest:8.2f} s  ratio {pbest / best:6.2f}x  "
                      f"max rel diff {rel:.1e}  zero-eig abs diff {absz:.1e}  residual "
                      f"{row['residual']:.1e}", flush=True)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=[2562, 10242, 40962],
                    help="icosphere vertex counts (10*4^s+2)")
    ap.add_argument("--r", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--peers", nargs="*", default=["eigsh", "igl"], choices=["eigsh", "igl"])
    ap.add_argument("--peer-threads", type=int, default=None,
                    help="limit the peers' BLAS threads (default: the environment's)")
    a = ap.parse_args(argv)
    bench_eigen(tuple(a.n), r=a.r, repeats=a.repeats, peers=tuple(a.peers),
                peer_blas_threads=a.peer_threads)


if __name__ == "__main__":
    main()
