"""Diffusion operators ``T`` (symmetric, spectrum in [0, 1]) on a mesh's vertices, for the
diffusion wavelets of :mod:`arap_gle.kernels.wavelets` (paper §6; NOTES.md §6).

- :func:`pointcloud_operator`: the paper's, the vertices as a point cloud with Gaussian
  weights to the k nearest neighbours (Euclidean-orthonormal wavelets);
- :func:`mesh_operator`: ``T = I − τ M^{-1/2} A M^{-1/2}`` from the cotangent Laplacian and
  the Voronoi mass (``M``-orthonormal wavelets after scaling by ``M^{-1/2}``).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

__all__ = ["pointcloud_operator", "mesh_operator", "default_tau", "lambda_max"]


def pointcloud_operator(V, k: int = 10, sigma: float | None = None) -> sp.csr_matrix:
    """The paper's point-cloud diffusion operator (§6) on the vertices ``V``.

    ``W_pq = exp(−‖p − q‖² / σ²)`` for ``q`` among the ``k`` nearest neighbours of ``p``
    (``scipy.spatial.cKDTree``), symmetrised ``W ← max(W, Wᵀ)``, normalised symmetrically
    ``P = D^{-1/2} W D^{-1/2}`` (``D = diag(W 1)``, spectrum in [−1, 1]) and made lazy,

        T = (I + P) / 2,                 spectrum in [0, 1],

    so that ``T`` is a symmetric diffusion operator whose diffusion wavelet basis is
    Euclidean-orthonormal (the paper's ``M = I``).

    Parameters
    ----------
    V : (n, 3) array
    k : int
        Neighbours per point (the point itself excluded); clipped to ``n − 1``.
    sigma : float, optional
        Gaussian width; default the median distance to the ``k`` nearest neighbours.

    Returns
    -------
    T : (n, n) scipy.sparse.csr_matrix, symmetric.
    """
    from scipy.spatial import cKDTree

    V = np.asarray(V, dtype=np.float64)
    n = V.shape[0]
    if V.ndim != 2 or n < 2:
        raise ValueError(f"need at least two points as an (n, d) array, got shape {V.shape}")
    k = int(k)
    if k < 1:
        raise ValueError(f"k must be at least 1, got {k}")
    k = min(k, n - 1)
    d, idx = cKDTree(V).query(V, k + 1)
    d, idx = d[:, 1:], idx[:, 1:]
    if sigma is None:
        sigma = float(np.median(d))
    sigma = float(sigma)
    if not (np.isfinite(sigma) and sigma > 0):
        raise ValueError(f"sigma must be a positive number, got {sigma}")
    W = sp.csr_matrix((np.exp(-(d.ravel() / sigma) ** 2), (np.repeat(np.arange(n), k), idx.ravel())),
                      shape=(n, n))
    W = W.maximum(W.T).tocsr()
    deg = np.asarray(W.sum(axis=1)).ravel()
    s = sp.diags(1.0 / np.sqrt(deg))
    P = s @ W @ s
    P = 0.5 * (P + P.T)
    return (0.5 * (sp.eye(n, format="csr") + P)).tocsr()


def lambda_max(S) -> float:
    """Largest eigenvalue of the symmetric PSD sparse ``S`` (``eigsh``), never an
    underestimate: the Lanczos value is raised by its residual; Gershgorin on failure."""
    n = S.shape[0]
    gersh = float(np.max(np.asarray(abs(S).sum(axis=1)).ravel()))
    if n < 3:
        return float(np.linalg.eigvalsh(S.toarray())[-1])
    try:
        # a fixed start: ARPACK's random one makes λ_max, and so τ and every level's rank
        # decision, differ from run to run (the scene regression data moved by 3e-4)
        v0 = np.random.default_rng(0).standard_normal(n)
        lam, vec = spla.eigsh(S, k=1, which="LA", tol=1e-10, maxiter=20 * n, v0=v0)
        lam, v = float(lam[0]), vec[:, 0]
        # ‖S v − λ v‖ bounds the distance from λ to the spectrum (v is a unit vector)
        res = float(np.linalg.norm(S @ v - lam * v))
        return min(lam + res + 1e-12 * abs(lam), gersh)
    except Exception:  # ArpackNoConvergence etc.: the safe upper bound
        return gersh


def mesh_operator(mesh, tau: float | None = None) -> sp.csr_matrix:
    """Mesh-native diffusion operator (NOTES.md §6) in ``M^{1/2}``-scaled coordinates.

    With ``S = M^{-1/2} A M^{-1/2}`` (``A = −L`` cotangent, ``M`` Voronoi mass; ``S`` is
    symmetric PSD and similar to the Laplace–Beltrami operator ``M^{-1} A``)

        T = I − τ S,        τ = 1 / λ_max(S),

    so the spectrum of ``T`` lies in [0, 1] (eigenvalue 1: the ``M^{1/2}``-scaled
    constants). ``λ_max`` comes from ``eigsh`` and is rounded up by the Lanczos residual
    (falls back to the Gershgorin bound), so ``1 − τ λ`` never goes below 0.

    The orthonormal basis ``B`` of the wavelet tree of ``T`` maps back to the mesh as
    ``E = M^{-1/2} B``, which is ``M``-orthonormal: ``Eᵀ M E = Bᵀ B = I``.

    Parameters
    ----------
    mesh : Mesh
    tau : float, optional
        Step; default ``1/λ_max(S)``. Must satisfy ``0 < τ ≤ 1/λ_max(S)`` (a smaller τ
        puts the spectrum in ``[1 − τ λ_max, 1]``: the first wavelet levels are empty).

    Returns
    -------
    T : (n, n) scipy.sparse.csr_matrix, symmetric.
    """
    s = sp.diags(1.0 / np.sqrt(mesh.mass))
    S = (s @ mesh.A @ s).tocsr()
    S = 0.5 * (S + S.T)
    lmax = lambda_max(S)
    if tau is None:
        tau = 1.0 / lmax
    tau = float(tau)
    if not (np.isfinite(tau) and tau > 0):
        raise ValueError(f"tau must be a positive number, got {tau}")
    if tau * lmax > 1.0 + 1e-9:
        raise ValueError(f"tau = {tau:g} is too large: the spectrum of T would leave [0, 1] "
                         f"(need tau <= 1/lambda_max = {1.0 / lmax:g})")
    return (sp.eye(mesh.n, format="csr") - tau * S).tocsr()


def default_tau(mesh) -> float:
    """``1/λ_max(M^{-1/2} A M^{-1/2})``, the step :func:`mesh_operator` uses by default
    (λ_max rounded up, so any ``τ`` up to this value keeps the spectrum in [0, 1])."""
    s = sp.diags(1.0 / np.sqrt(mesh.mass))
    S = (s @ mesh.A @ s).tocsr()
    return 1.0 / lambda_max(0.5 * (S + S.T))
