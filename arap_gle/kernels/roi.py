"""Kernels supported on a region of interest (paper §5; NOTES.md §5).

``SpectralKernel(mesh, r, penalty, roi=roi)``, ``ExactKernel(mesh, kind, roi=roi)`` and
``WaveletKernel(mesh, ..., roi=roi)`` build the kernel on the ROI's Dirichlet problem
(:attr:`arap_gle.mesh.roi.ROI.domain`, local ids ``0 .. |R| − 1``) and return it wrapped in
a :class:`RoiKernel`, which serves the kernel protocol on the mesh's own vertex ids:
columns are zero outside the ROI by construction, handles are mapped to local ids, and a
handle outside the ROI is a :class:`~arap_gle.errors.HandleError` naming it.

Callers that can work in local coordinates (:class:`~arap_gle.gle.GLEProblem`, the
editor) use ``kernel.local`` and ``kernel.roi`` directly, so that nothing of size n is
touched per solve. An ROI of every vertex is no ROI: the constructors then return the
ordinary kernel.

>>> import numpy as np, arap_gle
>>> from arap_gle.mesh.roi import ROI
>>> mesh = arap_gle.shapes.icosphere(2)
>>> roi = ROI.grow(mesh, [int(mesh.V[:, 2].argmax())], 3)
>>> K = arap_gle.ExactKernel(mesh, "gradient", roi=roi)
>>> type(K).__name__, K.n == mesh.n, K.local.n == roi.n
('RoiKernel', True, True)
>>> h = roi.vertices[:2]
>>> bool(np.all(K.columns(h)[roi.fixed] == 0))
True
"""
from __future__ import annotations

import numpy as np

from ..errors import RoiError
from ..memory import check_memory
from ..mesh.roi import resolve_roi, same_roi
from .protocol import Kernel

__all__ = ["RoiKernel", "roi_kernel", "check_kernel_roi"]


def roi_kernel(cls, mesh, roi, args, kwargs):
    """``RoiKernel(cls(roi.domain, *args, **kwargs), roi)``, or ``None`` when ``roi`` is
    ``None`` or holds every vertex (build the ordinary kernel then). The kernel classes call
    it from their ``__new__``."""
    roi = resolve_roi(mesh, roi)
    if roi is None:
        return None
    return RoiKernel(cls(roi.domain, *args, **kwargs), roi)


class RoiKernel(Kernel):
    """A kernel on an ROI's domain, served on the mesh's vertex ids (module docstring).

    Attributes
    ----------
    local : the kernel on ``roi.domain`` (local ids)
    roi : :class:`~arap_gle.mesh.roi.ROI`
    mesh : the mesh; ``n`` its number of vertices

    It serves what the kernel protocol (:mod:`arap_gle.kernels.protocol`) names, the
    optional capabilities included (``rank``, ``solves``, ``gradient_inverse``,
    ``has_basis``, ``truncated``, ``basis_eigenvalues``, ``basis_functions``, ...), and
    nothing else: a class-specific attribute of the local kernel (``lam``, ``tree``, ...) is
    read on :attr:`local`. :meth:`with_penalty` returns an ``RoiKernel`` again.
    """

    def __init__(self, local, roi):
        self.local = local
        self.roi = roi
        self.mesh = roi.mesh
        self.n = roi.mesh.n
        self.rank = local.rank
        self.solves = local.solves
        self.gradient_inverse = local.gradient_inverse
        self.has_basis = local.has_basis
        self.truncated = local.truncated
        self._N = None

    @property
    def basis_eigenvalues(self):
        """The local kernel's (the ROI's Dirichlet eigenvalues of a spectral kernel)."""
        return self.local.basis_eigenvalues

    # ---------------------------------------------------------------- mapping
    def _h(self, H):
        return self.roi.to_local(np.asarray(H, dtype=np.int64).ravel())

    def _expand(self, X):
        X = np.asarray(X, dtype=np.float64)
        out = np.zeros((self.n,) + X.shape[1:])
        out[self.roi.vertices] = X
        return out

    # --------------------------------------------------------------- protocol
    @property
    def null_space(self) -> np.ndarray:
        """(n, k0): the local null space (constants of ROI components that touch no fixed
        vertex) zero-extended; empty when every component touches the boundary."""
        if self._N is None:
            self._N = self._expand(self.local.null_space)
        return self._N

    def columns(self, H) -> np.ndarray:
        h = self._h(H)
        check_memory(16.0 * self.n * h.size, f"K[:, H] for {h.size} handles on {self.n} vertices "
                     "(n × l, zero-extended from the ROI)",
                     "work in the ROI's local coordinates (kernel.local.columns), or use fewer handles")
        return self._expand(self.local.columns(h))

    def block(self, H) -> np.ndarray:
        return self.local.block(self._h(H))

    def apply(self, H, a) -> np.ndarray:
        return self._expand(self.local.apply(self._h(H), a))

    def apply_field(self, H, a, b) -> np.ndarray:
        return self._expand(self.local.apply_field(self._h(H), a, b))

    def has_columns(self, H) -> bool:
        return self.local.has_columns(self._h(H))

    def clear_columns(self) -> None:
        self.local.clear_columns()

    def block_factor(self, H):
        return self.local.block_factor(self._h(H))

    def basis_functions(self, rank=None) -> np.ndarray:
        """(n, r) the local kernel's basis functions, zero outside the ROI."""
        B = self.local.basis_functions(rank)
        check_memory(8.0 * self.n * B.shape[1], f"{B.shape[1]} basis functions on {self.n} vertices "
                     "(zero-extended from the ROI)",
                     "work in the ROI's local coordinates (kernel.local.basis_functions)")
        return self._expand(B)

    def apply_factor(self, y) -> np.ndarray:
        return self._expand(self.local.apply_factor(y))

    def apply_full(self, Y) -> np.ndarray:
        """``K Y`` for an (n, k) ``Y``: rows outside the ROI are ignored (``K`` is zero there)."""
        Y = np.asarray(Y, dtype=np.float64)
        return self._expand(self.local.apply_full(Y[self.roi.vertices]))

    def with_penalty(self, penalty):
        """The same local basis with other penalties, on the same ROI."""
        return RoiKernel(self.local.with_penalty(penalty), self.roi)

    def __repr__(self):
        return f"RoiKernel({self.local!r}, {self.roi!r})"


def check_kernel_roi(kernel, roi, what="the editor"):
    """``RoiError`` unless ``kernel`` is supported on ``roi`` (both ``None`` for no ROI)."""
    kroi = getattr(kernel, "roi", None)
    if not same_roi(kroi, roi):
        def say(r):
            return "the whole mesh" if r is None or r.is_full else f"an ROI of {r.n} vertices"
        raise RoiError(f"{what}: the kernel was built for {say(kroi)} but {what} edits "
                       f"{say(roi)}; build the kernel with roi= the same ROI "
                       "(e.g. ExactKernel(mesh, 'gradient', roi=roi))")
