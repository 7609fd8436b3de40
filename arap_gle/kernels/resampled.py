"""Point-cloud diffusion wavelets on a uniform resampling of the surface (the paper's own
remedy for non-uniform sampling, §7.1 last paragraph; issue 21 step 2): a comparison
variant beside the point cloud of the vertices (``WaveletKernel(mesh, "pointcloud")``) and
the mesh-native heat wavelets (``WaveletKernel(mesh, "mesh")``).

``s`` points are sampled evenly on the surface (``trimesh.sample.sample_surface_even``,
seeded), the paper's point-cloud operator is built on them
(:func:`~arap_gle.kernels.diffusion.pointcloud_operator`) and its diffusion wavelet tree
``B_s`` (Euclidean-orthonormal, ``s × s``) gives the kernel ``K_s = B_s diag(1/μ) B_sᵀ``
on the samples. The vertices read it through an interpolation ``P`` (``n × s``, sparse):
vertex ``v`` takes the inverse-distance weighted mean of its ``interpolate`` nearest
samples (rows of ``P`` sum to 1, so constants stay constant), and

    K = P K_s Pᵀ,        K[:, H] = P (K_s[:, S_H] P[H, S_H]ᵀ)

with ``S_H`` the samples that the handles read. ``K`` is symmetric positive semi-definite
(of rank at most ``s``); GLE with hard constraints needs ``K_HH`` non-singular, which
holds when no two handles read the same samples with the same weights.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..cache import memo
from .diffusion import pointcloud_operator
from .protocol import Kernel
from .wavelets import check_penalty, level_weights, resolve_construction

__all__ = ["ResampledWaveletKernel", "even_samples", "interpolation_matrix"]


def even_samples(mesh, count: int, seed: int = 0) -> np.ndarray:
    """(s, 3) points spread evenly over the surface (Poisson-disk rejection of
    ``trimesh.sample.sample_surface_even``; ``s`` close to ``count``)."""
    import trimesh

    tm = trimesh.Trimesh(np.asarray(mesh.V), np.asarray(mesh.F), process=False)
    pts, _ = trimesh.sample.sample_surface_even(tm, int(count), seed=int(seed))
    if len(pts) < 4:
        raise ValueError(f"only {len(pts)} even samples on {mesh.name}; ask for more")
    return np.asarray(pts, dtype=np.float64)


def interpolation_matrix(V, points, k: int = 4) -> sp.csr_matrix:
    """(n, s) rows of inverse-distance weights of each vertex's ``k`` nearest points
    (summing to 1; a point on the vertex takes it all).

    >>> P = interpolation_matrix(np.eye(3), np.eye(3), k=2)
    >>> bool(np.allclose(P.toarray(), np.eye(3)))
    True
    """
    from scipy.spatial import cKDTree

    V = np.asarray(V, dtype=np.float64)
    k = int(min(k, len(points)))
    d, idx = cKDTree(points).query(V, k)
    d, idx = d.reshape(len(V), k), idx.reshape(len(V), k)
    w = 1.0 / np.maximum(d, 1e-12) ** 2
    hit = d[:, 0] < 1e-12
    w[hit] = 0.0
    w[hit, 0] = 1.0
    w /= w.sum(axis=1, keepdims=True)
    return sp.csr_matrix((w.ravel(), (np.repeat(np.arange(len(V)), k), idx.ravel())),
                         shape=(len(V), len(points)))


class ResampledWaveletKernel(Kernel):
    """GLE kernel ``K = P K_s Pᵀ`` of point-cloud wavelets on even surface samples
    (module docstring).

    Parameters
    ----------
    mesh : Mesh
    levels : int, optional
        Maximum number of levels (paper: 12; ``None``: until one function per component).
    penalty : ("alpha", α) or ("beta", β), as :class:`~arap_gle.kernels.wavelets.WaveletKernel`
    precision : float, ε of the construction
    samples : int, optional
        Number of even samples asked for (default: 3 × the vertex count: with as many
        samples as vertices, the many handles of Fig. 3b read shared samples and ``K_HH``
        is singular).
    seed : int, the sampling's seed
    interpolate : int, nearest samples per vertex in ``P`` (default 8)
    k, sigma : the point-cloud operator's (:func:`pointcloud_operator`)
    construction : {"auto", "dense", "sparse"}
    """

    def __init__(self, mesh, levels=12, penalty=("alpha", 4.0), precision=1e-6, progress=False,
                 *, samples=None, seed=0, interpolate=8, k=10, sigma=None, construction="auto",
                 _state=None):
        self.mesh, self.n = mesh, mesh.n
        self.penalty = check_penalty(penalty)
        self.levels, self.precision = levels, float(precision)
        self.samples = int(3 * mesh.n if samples is None else samples)
        if self.samples < 4:
            raise ValueError(f"samples must be at least 4, got {samples!r}")
        self.seed, self.interpolate = int(seed), int(interpolate)
        self.k, self.sigma = int(k), sigma
        self.construction = resolve_construction(construction, self.samples)
        key = ("resampled_wavelets", self.samples, self.seed, self.interpolate, self.k, sigma,
               levels, self.precision, self.construction)
        self.points, self.P, self.tree = _state if _state is not None else memo(mesh, key, self._make)
        self.n_levels = self.tree.n_levels
        self.weights = level_weights(self.n_levels, self.penalty)

    def _make(self):
        from solvers import diffusion_wavelets as dw
        from solvers import diffusion_wavelets_sparse as dws

        pts = even_samples(self.mesh, self.samples, self.seed)
        T = pointcloud_operator(pts, k=self.k, sigma=self.sigma)
        build = dws.diffusion_wavelets_sparse if self.construction == "sparse" else dw.diffusion_wavelets
        tree = build(T, precision=self.precision, max_levels=self.levels)
        return pts, interpolation_matrix(self.mesh.V, pts, self.interpolate), tree

    def with_penalty(self, penalty):
        """The same samples and tree with other penalties."""
        return ResampledWaveletKernel(self.mesh, self.levels, penalty, self.precision,
                                      samples=self.samples, seed=self.seed,
                                      interpolate=self.interpolate, k=self.k, sigma=self.sigma,
                                      construction=self.construction,
                                      _state=(self.points, self.P, self.tree))

    def columns(self, H) -> np.ndarray:
        """``K[:, H] = P (K_s[:, S_H] P[H, S_H]ᵀ)`` (n × |H|)."""
        H = np.asarray(H, dtype=np.int64).ravel()
        PH = self.P[H]
        S = np.unique(PH.indices)
        Ks = self.tree.kernel_columns(self.weights, S)           # s × |S|
        return np.asarray(self.P @ (Ks @ PH[:, S].toarray().T))

    def block(self, H) -> np.ndarray:
        H = np.asarray(H, dtype=np.int64).ravel()
        B = self.columns(H)[H]
        return 0.5 * (B + B.T)

    def __repr__(self):
        return (f"ResampledWaveletKernel(n={self.n}, samples={self.points.shape[0]}, "
                f"levels={self.n_levels}, penalty={self.penalty}, dims={self.tree.level_dims()})")
