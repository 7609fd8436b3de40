"""A pencil with several connected components, solved one component at a time.

Identical components repeat every eigenvalue, a multiplicity that a block Krylov method
cannot be trusted with; solving them one by one costs the same to leading order.
"""
from __future__ import annotations

import numpy as np

from .dense import DENSE_MAX_N

__all__ = ["by_components"]


def by_components(solve, A, M, r, ncomp, labels, tol, progress, band_size, block_size,
                  blas_threads, info):
    """Eigenpairs of a block-diagonal pencil, one connected component at a time.

    ``solve`` is :func:`solvers.eigen.smallest_eigenpairs` (passed in: it calls this
    function); ``labels`` the component of every row, ``0 .. ncomp - 1``."""
    n = A.shape[0]
    parts = []
    done = 0
    stats = dict(components=int(ncomp), component_info=[])
    for k in range(ncomp):
        idx = np.flatnonzero(labels == k)
        rk = min(r, idx.size)
        sub = "bands" if (idx.size > DENSE_MAX_N and 3 * rk <= idx.size) else "dense"
        if sub == "bands" and idx.size < 8 * max(rk, 16):
            sub = "dense"
        ik = {}
        lam_k, Phi_k = solve(A[idx][:, idx], M[idx][:, idx], rk, tol=tol, method=sub,
                             band_size=band_size, block_size=block_size,
                             blas_threads=blas_threads, info=ik)
        stats["component_info"].append(dict(n=int(idx.size), r=int(rk), method=sub, **ik))
        parts.append((lam_k, idx, Phi_k))
        done += rk
        if progress is not None:
            progress(min(done, r) if k < ncomp - 1 else r, r)
    lam_all = np.concatenate([p[0] for p in parts])
    comp = np.concatenate([np.full(p[0].size, j) for j, p in enumerate(parts)])
    col = np.concatenate([np.arange(p[0].size) for p in parts])
    order = np.argsort(lam_all, kind="stable")[:r]
    lam = np.ascontiguousarray(lam_all[order])
    Phi = np.zeros((n, r))
    for j, (c, i) in enumerate(zip(comp[order], col[order])):
        _, idx, Phi_k = parts[c]
        Phi[idx, j] = Phi_k[:, i]
    if info is not None:
        info.update(stats)
    return lam, Phi
