"""Truncated Laplace–Beltrami eigenbasis kernels (NOTES.md §1): ``K = Φ_r diag(1/μ) Φ_rᵀ``."""
from __future__ import annotations

import numpy as np

from .basis import BasisKernel
from .eigenbasis import eigenbasis
from .roi import roi_kernel

__all__ = ["SpectralKernel", "spectral_penalty"]


def spectral_penalty(lam, penalty):
    """Penalties ``μ`` from eigenvalues ``λ`` (NOTES.md §1).

    ``penalty``: ``"gradient"`` (μ = λ), ``"bilaplacian"`` (μ = λ²), ``("power", k)``
    (μ = λ^k), an array of ``len(lam)`` values, or a callable of ``λ``. Eigenvalues below
    ``1e-9·max λ`` are the constants of the components and get μ = 0 for the power laws.
    """
    lam = np.asarray(lam, dtype=np.float64)
    zero = lam <= 1e-9 * max(float(lam.max(initial=0.0)), 1e-300)
    lam0 = np.where(zero, 0.0, lam)
    if isinstance(penalty, str):
        if penalty == "gradient":
            return lam0.copy()
        if penalty == "bilaplacian":
            return lam0**2
        raise ValueError(f"unknown penalty {penalty!r}; expected 'gradient', 'bilaplacian', "
                         "('power', k), an array or a function of lambda")
    if isinstance(penalty, (tuple, list)) and len(penalty) == 2 and penalty[0] == "power":
        k = float(penalty[1])
        if not k > 0:
            raise ValueError(f"power penalty needs k > 0, got {k}")
        return lam0**k
    if callable(penalty):
        mu = np.asarray(penalty(lam0), dtype=np.float64)
    else:
        mu = np.asarray(penalty, dtype=np.float64)
    if mu.shape != lam.shape:
        raise ValueError(f"penalty array must have {lam.size} values (one per eigenpair), got shape {mu.shape}")
    if np.any(np.isnan(mu)) or np.any(mu < 0):
        raise ValueError("penalties must be >= 0")
    return mu


class SpectralKernel(BasisKernel):
    """Truncated Laplace–Beltrami eigenbasis kernel: the first ``r`` eigenpairs of
    ``A φ = λ M φ`` (``M``-orthonormal) with penalties ``μ = penalty(λ)``.
    Stores n×r, never n×n.

    Parameters
    ----------
    mesh : Mesh
    r : int
        Number of eigenpairs (``r ≤ n``).
    penalty : str, tuple, array or callable
        See :func:`spectral_penalty`.
    eig : (lam, Phi), optional
        Precomputed eigenpairs (otherwise :func:`~arap_gle.eigenbasis.eigenbasis`, cached).
    progress : bool
        Show the eigen-solver's progress.
    dtype : numpy.float64 or numpy.float32
        Storage of ``Φ`` (see :class:`BasisKernel`): float32 for interactive penalty
        sliders on large meshes (half the memory, re-solves about twice as fast).
    roi : ROI, optional
        A region of interest (:class:`~arap_gle.mesh.roi.ROI`): the basis is the Dirichlet
        eigenbasis ``A_RR φ = λ M_RR φ`` of the ROI (zero on every fixed vertex; cached like
        the global one, keyed by the ROI), and the kernel is returned as a
        :class:`~arap_gle.kernels.roi.RoiKernel` on the mesh's ids (``eig``, if given, is
        then the ROI's, on local ids). Its components that touch no fixed vertex keep their
        constants (μ = 0) as the null space.

    Examples
    --------
    >>> import arap_gle
    >>> mesh = arap_gle.shapes.icosphere(2)
    >>> K = arap_gle.SpectralKernel(mesh, 20, "bilaplacian", progress=False)
    >>> K.null_space.shape
    (162, 1)
    """

    def __new__(cls, mesh=None, *args, roi=None, **kwargs):
        k = roi_kernel(cls, mesh, roi, args, kwargs)
        return k if k is not None else super().__new__(cls)

    def __init__(self, mesh, r, penalty="bilaplacian", eig=None, progress=True, dtype=np.float64,
                 _parent=None, roi=None):
        if eig is None:
            eig = eigenbasis(mesh, r, progress=progress)
        lam, Phi = eig
        if np.asarray(lam).shape[0] < r or np.asarray(Phi).shape[1] < r:
            raise ValueError(f"SpectralKernel: r = {r} but only {np.asarray(lam).shape[0]} eigenpairs were given")
        lam, Phi = np.asarray(lam)[:r], np.asarray(Phi)[:, :r]
        self.lam, self.r, self.penalty = lam, r, penalty
        if _parent is not None and Phi.shape == _parent.E.shape:
            Phi = _parent.E  # the same array object: lets the null space be shared
        super().__init__(Phi, spectral_penalty(lam, penalty), mesh, dtype, _parent)

    @property
    def basis_eigenvalues(self) -> np.ndarray:
        """(r,) ``λ`` of the eigenbasis (protocol capability)."""
        return np.asarray(self.lam, dtype=np.float64)

    def with_penalty(self, penalty):
        """The same eigenpairs with other penalties (no eigen-solve, no copy of Φ)."""
        return SpectralKernel(self.mesh, self.r, penalty, eig=(self.lam, self.E), dtype=self.dtype,
                              _parent=self)
