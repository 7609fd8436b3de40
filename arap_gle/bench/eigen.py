"""``arap-gle bench eigen``: :func:`solvers.eigen.smallest_eigenpairs` against its peers.

Peers, measured in the same run on the same matrices (``A = -cotmatrix``,
``M`` = Voronoi mass matrix of an icosphere):

* ``eigsh``: ``scipy.sparse.linalg.eigsh(A, k=r, M=M, sigma=-1e-8, which="LM")``
  (shift-invert with SuperLU, ARPACK; eigenvectors returned, like ours);
* ``igl``:   ``igl.spectra.eigs(A, M, r, igl.spectra.EIGS_TYPE_SM)`` (Spectra;
  takes the positive semidefinite ``A = -L`` and returns the pairs in
  descending order).

"ours" runs as the README's set-up installs it (CHOLMOD hidden: ``ARAP_GLE_NO_CHOLMOD=1``,
the LDLᵀ inertia is qdldl's); when scikit-sparse is installed, a second row "ours, CHOLMOD"
is measured in the same run, and every peer's ratio is given against both.

Usage::

    arap-gle bench eigen                        # 10242 and 40962 vertices, r = 300
    arap-gle bench eigen --sizes 40962 --repeats 3
"""
from __future__ import annotations

import numpy as np

from solvers.eigen import smallest_eigenpairs
from solvers.threads import blas_threads

from ..mesh.shapes import icosphere
from .harness import BenchResult, cholmod_hidden, log, timed

__all__ = ["bench_eigen", "icosphere_matrices"]

DEFAULT_REPEATS = 1
_SUBDIV = {10 * 4 ** s + 2: s for s in range(0, 9)}  # icosphere vertex counts


def icosphere_matrices(n_target):
    """(A, M) = (-L, M_voronoi) of the icosphere with n_target vertices."""
    if n_target not in _SUBDIV:
        raise ValueError(f"no icosphere has {n_target} vertices; use one of {sorted(_SUBDIV)}")
    mesh = icosphere(_SUBDIV[n_target])
    return mesh.A, mesh.M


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


def eigen_rows(n_targets=(2562, 10242, 40962), r=300, repeats=1, peers=("eigsh", "igl"),
               peer_blas_threads=None, verbose=True, cholmod_row=False):
    """Time ours vs the peers on icospheres; returns one dict per (n, solver).

    ``peer_blas_threads``: BLAS threads for the peers (``None``: as the
    environment says; ours always uses its default, one thread).  igl's
    Spectra does not use BLAS.

    ``solver="ours"`` runs with CHOLMOD hidden (the README's set-up); ``cholmod_row``: also
    ``solver="ours, CHOLMOD"`` with the environment as it is.

    Every dict: ``n, r, solver, seconds`` (median of ``repeats``), ``backend`` (the
    LDLᵀ inertia's, for ours), ``ratio`` (peer seconds / our seconds on the README's
    set-up, for peers; ``ratio_cholmod`` against the CHOLMOD row), ``max_rel_diff`` and
    ``max_abs_diff_zero`` (eigenvalues vs ours), ``residual``
    (max ||A phi - lam M phi|| / (lam_max ||M phi||)) and, for ours, ``info``.
    """
    rows = []
    for n_t in n_targets:
        A, M = icosphere_matrices(n_t)
        n = A.shape[0]
        k = min(r, n)
        ours_by, lams = {}, {}
        for label, hide in [("ours", True)] + ([("ours, CHOLMOD", False)] if cholmod_row else []):
            info = {}

            def ours_run():
                info.clear()
                return smallest_eigenpairs(A, M, k, info=info)
            with cholmod_hidden(hide):
                t = timed(ours_run, repeats)
            lam, Phi = t.value
            ours = dict(n=n, r=k, solver=label, seconds=t.seconds, residual=_residual(A, M, lam, Phi),
                        info=dict(info), method=("bands" if info else "dense"),
                        backend=info.get("backend", "dense"))
            rows.append(ours)
            ours_by[label], lams[label] = ours, lam
            if verbose:
                log(f"n={n:6d} r={k}  {label:13s} {t.seconds:8.2f} s  ({ours['method']}, "
                    f"{ours['backend']}; residual {ours['residual']:.1e}; {info.get('bands', '-')} bands, "
                    f"{info.get('factorizations', '-')} factorisations, {info.get('solves', '-')} solves)")
        ours_s, lam = ours_by["ours"]["seconds"], lams["ours"]
        if "ours, CHOLMOD" in ours_by:  # the two set-ups' eigenvalues, against each other
            ours_by["ours, CHOLMOD"]["max_rel_diff"] = _rel_diff(lams["ours, CHOLMOD"], lam)[0]
        for peer in peers:
            run = {"eigsh": _run_eigsh, "igl": _run_igl}[peer]

            def peer_run():
                with blas_threads(peer_blas_threads):
                    return run(A, M, k)
            t = timed(peer_run, repeats)
            peer_s = t.seconds
            plam, pPhi = t.value
            rel, absz = _rel_diff(lam, plam)
            row = dict(n=n, r=k, solver=peer, seconds=peer_s, ratio=peer_s / ours_s,
                       blas_threads=peer_blas_threads,
                       **({"ratio_cholmod": peer_s / ours_by["ours, CHOLMOD"]["seconds"]}
                          if "ours, CHOLMOD" in ours_by else {}),
                       max_rel_diff=rel, max_abs_diff_zero=absz,
                       residual=_residual(A, M, plam, pPhi))
            rows.append(row)
            if verbose:
                log(f"n={n:6d} r={k}  {peer:6s} {peer_s:8.2f} s  ratio {peer_s / ours_s:6.2f}x  "
                      f"max rel diff {rel:.1e}  zero-eig abs diff {absz:.1e}  residual "
                    f"{row['residual']:.1e}")
    return rows


def bench_eigen(sizes=None, repeats=DEFAULT_REPEATS, armadillo=False):
    """300 smallest pairs on icospheres of ``sizes`` vertices (default 10242, 40962)."""
    from solvers.backends import has_cholmod
    rows = eigen_rows(n_targets=tuple(sizes or (10242, 40962)), r=300, repeats=repeats,
                      cholmod_row=has_cholmod())
    return BenchResult(f"300 smallest eigenpairs of A φ = λ M φ (median of {repeats}; \"ours\": the "
                       "README's set-up, CHOLMOD hidden)", rows, [
        ("n", "n"), ("solver", "solver"), ("backend", "LDLᵀ inertia"), ("seconds", "seconds", "{:.2f}"),
        ("ratio", "peer / ours", "{:.2f}×"), ("ratio_cholmod", "peer / ours, CHOLMOD", "{:.2f}×"),
        ("max_rel_diff", "max rel. eigenvalue difference", "{:.1e}"), ("residual", "residual", "{:.1e}")])
