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
- ``roi``: the :class:`~arap_gle.mesh.roi.ROI` the kernel is supported on (``None``: the
  whole mesh); outside it every column is zero, and ``local`` is the same kernel on the
  ROI's local ids (:mod:`arap_gle.kernels.roi`), which GLE and the editor work with.
"""
from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["KernelProtocol", "Kernel"]


@runtime_checkable
class KernelProtocol(Protocol):
    """The members every kernel has (module docstring)."""

    n: int

    @property
    def null_space(self) -> np.ndarray: ...

    def columns(self, H) -> np.ndarray: ...

    def block(self, H) -> np.ndarray: ...

    def apply(self, H, a) -> np.ndarray: ...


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

    def apply_factor(self, y) -> np.ndarray:  # pragma: no cover - only with block_factor
        raise NotImplementedError(f"{type(self).__name__} has no block factor")
