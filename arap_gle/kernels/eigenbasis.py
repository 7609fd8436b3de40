"""Laplace–Beltrami eigenbases ``A φ = λ M φ`` (``M``-orthonormal), cached on disk."""
from __future__ import annotations

import numpy as np

from ..cache import disk_cached, memo
from ..memory import check_memory
from ..progress import progress_bar

__all__ = ["eigenbasis"]


def eigenbasis(mesh, r: int, *, cache: bool = True, progress: bool = True):
    """The ``r`` smallest generalised eigenpairs of ``A φ = λ M φ``.

    Parameters
    ----------
    mesh : Mesh, or a region of interest's domain (:attr:`arap_gle.mesh.roi.ROI.domain`)
        For an ROI's domain these are the Dirichlet eigenpairs ``A_RR φ = λ M_RR φ`` (no zero
        eigenvalue unless a component of the ROI touches no fixed vertex), on local ids,
        cached on disk keyed by the mesh and the ROI's vertices.
    r : int
        Number of pairs, ``1 ≤ r ≤ n``.
    cache : bool
        Keep the result on disk (``$ARAP_GLE_CACHE``, default ``~/.cache/arap-gle``),
        keyed by the mesh's content and ``r``; a later call (any process) is a load. In
        memory, a basis with more pairs already computed for the same mesh object also
        serves a smaller ``r``.
    progress : bool
        Show a progress bar while solving (on a terminal; see :mod:`arap_gle.progress`).

    Returns
    -------
    lam : (r,) ascending eigenvalues (one zero per connected component).
    Phi : (n, r) eigenvectors, ``Phiᵀ M Phi = I``; zero on unreferenced vertices (the
        eigenpairs are those of the other vertices).

    Raises
    ------
    ValueError
        ``r`` out of range.
    RuntimeError
        The eigen-solver did not converge.

    Examples
    --------
    >>> import numpy as np, arap_gle
    >>> mesh = arap_gle.shapes.icosphere(2)
    >>> lam, Phi = arap_gle.eigenbasis(mesh, 4, cache=False, progress=False)
    >>> bool(abs(lam[0]) < 1e-9), bool(np.allclose(Phi.T @ (mesh.mass[:, None] * Phi), np.eye(4)))
    (True, True)
    """
    from solvers.eigen import smallest_eigenpairs

    r = int(r)
    # unreferenced vertices (no Laplacian entries) would each be a zero eigenvalue: the basis
    # is that of the other vertices, zero on them (they stay at rest in every method)
    unref = np.asarray(getattr(mesh, "unreferenced", np.zeros(0, np.int64)))
    n_used = mesh.n - unref.size
    if not 1 <= r <= n_used:
        raise ValueError(f"eigenbasis of {mesh.name}: r must be between 1 and n = {n_used} (the number "
                         f"of vertices{' in faces' if unref.size else ''}), got {r}")

    def solve():
        with progress_bar(r, f"eigenbasis of {mesh.name} (n = {mesh.n})", enabled=progress,
                          unit="pairs") as bar:
            def report(done, total):
                bar.total = total
                bar.update(done - bar.n)
            if unref.size:
                keep = np.setdiff1d(np.arange(mesh.n), unref)
                lam, P = smallest_eigenpairs(mesh.A[keep][:, keep].tocsc(), mesh.M[keep][:, keep].tocsc(),
                                             r, progress=report)
                Phi = np.zeros((mesh.n, r))
                Phi[keep] = P
            else:
                lam, Phi = smallest_eigenpairs(mesh.A, mesh.M, r, progress=report)
        return {"lam": np.asarray(lam, dtype=np.float64), "Phi": np.asarray(Phi, dtype=np.float64)}

    def compute():
        # the basis, and the eigen-solver's blocks of the same height while it runs
        check_memory(8.0 * mesh.n * r * 4, f"{r} eigenvectors of {mesh.name} (n = {mesh.n}; n × r)",
                     "ask for fewer eigenpairs, use the exact kernels (no eigenvectors), or a "
                     "region of interest")
        if not cache:
            d = solve()
        else:
            # under the cache's lock: concurrent processes (sweep workers) build it once
            d = disk_cached("eigenbasis", {"mesh": mesh.content_hash, "r": r, "v": 1}, solve,
                            valid=lambda hit: hit["Phi"].shape == (mesh.n, r))
        return d["lam"], d["Phi"]

    # in memory: a larger basis already computed for this mesh serves smaller r
    for k, v in list(mesh.cache.items()):
        if isinstance(k, tuple) and k[0] == "eigenbasis" and k[1] >= r:
            return v[0][:r], v[1][:, :r]
    return memo(mesh, ("eigenbasis", r), compute, limit=2)
