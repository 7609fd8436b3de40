"""The kernel protocol: what GLE, the editor and every basis need of a kernel
``K = Σ_i e_i e_iᵀ / μ_i`` (paper §5–6; NOTES.md §1–3).

Required (:class:`KernelProtocol`):

- ``n`` (vertices) and ``mesh`` (``None`` for a kernel on a bare basis);
- ``columns(H)`` → (n, l) ``K[:, H]``;
- ``block(H)`` → (l, l) ``K[H, H]``;
- ``apply(H, a)`` → (n, k) ``K[:, H] @ a`` (may avoid forming the columns: spectral
  kernels compute ``Φ (diag(1/μ) (Φ_Hᵀ a))`` in O(n·r));
- ``null_space`` → (n, k0) the unpenalised functions ``N`` (``μ = 0``), empty when none.

Optional capabilities, declared with their defaults on :class:`Kernel` so that callers
ask the kernel instead of testing its class:

- ``rank``: the number of basis functions ``apply`` reads (``None``: no finite basis,
  ``apply`` costs sparse solves);
- ``solves``: ``True`` when ``apply`` costs sparse solves (exact kernels), so keeping
  ``K[:, H]`` pays once a handle set has been used for long enough;
- ``gradient_inverse``: ``True`` when ``K`` is the pseudo-inverse of the cotangent
  stiffness ``A`` on the complement of ``N`` (the exact gradient kernel); the editor then
  fuses its reconstruction ``u(R)`` with the GLE correction;
- ``has_columns(H)``: whether ``K[:, H]`` is already kept (no solve needed), and
  ``clear_columns()`` to forget the kept ones;
- ``apply_field(H, a, b)`` → ``K[:, H] a + N b`` (basis kernels: one pass over the basis);
- ``block_factor(H)`` → ``B`` with ``K[H, H] = B Bᵀ`` (or ``None``), with
  ``apply_factor(y)``; :class:`~arap_gle.gle.GLEProblem` solves in coefficient space with
  them when ``K[H, H]`` is too ill-conditioned to factor;
- ``has_basis``: ``True`` when the kernel hands over basis functions for the editor's
  subspace step (NOTES.md §4b): ``basis_functions(rank=None)`` → (n, r) the functions in
  order of increasing penalty (the first ``rank`` when given), and ``basis_eigenvalues``:
  their eigenvalues ``λ`` (``A φ = λ M φ``, M-orthonormal φ) when they are the mesh's
  eigenbasis, else ``None``;
- ``has_local_basis``: ``True`` when the kernel's basis comes with each handle set
  (:class:`~arap_gle.kernels.localized.LocalWaveletKernel`: ``local_basis(H)`` → (n, r)
  the handles' localised frame; ``basis_functions`` is then empty); the editor's subspace
  step then adds no global functions (no lifted or handle functions by default, no
  domain null space), so that the edit stays where the frame is supported;
- ``truncated``: ``True`` when the kernel is not an exact inverse (a truncated eigenbasis,
  any explicit basis of fewer than n functions, diffusion wavelets, whose level
  penalties weight the basis): the editor's correction step then minimises no energy, so
  its ``step="auto"`` takes the subspace step;
- ``roi``: the :class:`~arap_gle.mesh.roi.ROI` the kernel is supported on (``None``: the
  whole mesh); outside it every column is zero, and ``local`` is the same kernel on the
  ROI's local ids (:mod:`arap_gle.kernels.roi`), which GLE and the editor work with.
"""
from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["KernelProtocol", "Kernel", "is_kernel"]


@runtime_checkable
class KernelProtocol(Protocol):
    """The members every kernel has (module docstring)."""

    n: int

    @property
    def null_space(self) -> np.ndarray: ...

    def columns(self, H) -> np.ndarray: ...

    def block(self, H) -> np.ndarray: ...

    def apply(self, H, a) -> np.ndarray: ...


def is_kernel(obj) -> bool:
    """Whether ``obj`` serves the required members of the protocol (:class:`KernelProtocol`).

    >>> import arap_gle
    >>> is_kernel(arap_gle.ExactKernel(arap_gle.shapes.icosphere(1))), is_kernel(object())
    (True, False)
    """
    return isinstance(obj, KernelProtocol)


class Kernel:
    """Base class: ``block`` and ``apply`` from ``columns``, and the optional capabilities
    with their defaults (module docstring)."""

    mesh = None
    roi = None
    n: int
    #: basis functions read by ``apply`` (None: no finite basis)
    rank = None
    #: ``apply`` costs sparse solves
    solves = False
    #: ``K`` is the pseudo-inverse of the cotangent stiffness (exact gradient kernel)
    gradient_inverse = False
    #: the kernel hands over basis functions (:meth:`basis_functions`)
    has_basis = False
    #: the basis comes with each handle set (:meth:`local_basis`)
    has_local_basis = False
    #: not an exact inverse: the editor's correction step with it minimises no energy
    truncated = False
    #: eigenvalues of :meth:`basis_functions` when they are the mesh's eigenbasis
    basis_eigenvalues = None

    @property
    def null_space(self) -> np.ndarray:
        return np.zeros((self.n, 0))

    def columns(self, H) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def block(self, H) -> np.ndarray:
        H = np.asarray(H, dtype=np.int64)
        return self.columns(H)[H]

    def apply(self, H, a) -> np.ndarray:
        return self.columns(H) @ a

    def has_columns(self, H) -> bool:
        """Whether ``K[:, H]`` is kept already (no solve needed)."""
        return False

    def clear_columns(self) -> None:
        """Forget kept columns (kernels that keep none: nothing to do)."""

    def apply_field(self, H, a, b) -> np.ndarray:
        """The GLE field ``K[:, H] a + N b``."""
        f = self.apply(H, a)
        N = self.null_space
        return f + N @ b if N.shape[1] else f

    def block_factor(self, H):
        """``B`` with ``K[H, H] = B Bᵀ``, or ``None`` when the kernel has none."""
        return None

    def basis_functions(self, rank=None) -> np.ndarray:
        """(n, r) the kernel's basis functions, increasing penalty first (``has_basis``)."""
        raise ValueError(f"{type(self).__name__} has no basis")

    def apply_factor(self, y) -> np.ndarray:  # pragma: no cover - only with block_factor
        raise NotImplementedError(f"{type(self).__name__} has no block factor")
