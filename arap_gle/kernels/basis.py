"""``K = E diag(1/μ) Eᵀ`` for an explicit basis ``E`` (paper §5: ``K = E M Eᵀ``; NOTES.md §1)."""
from __future__ import annotations

import numpy as np

from solvers.dense import tall_matmul

from ..memory import check_memory
from .protocol import Kernel

__all__ = ["BasisKernel"]


class BasisKernel(Kernel):
    """``K = E diag(1/μ) Eᵀ`` for an explicit basis ``E`` (n × k) and penalties ``μ ≥ 0``;
    columns with ``μ = 0`` form the null space. Orthonormal in whatever inner product the
    caller chose (``M`` for eigenbases, Euclidean for the paper's wavelets).

    ``apply`` (every re-solve) is ``E (diag(1/μ) (E_Hᵀ a))``: one pass over ``E``
    (:func:`solvers.dense.tall_matmul`), which bounds what a re-solve with new penalties
    costs (~25 ms for 164k × 300 in float64 on this project's machine, half in float32).

    Parameters
    ----------
    E : (n, k) array
    mu : (k,) array of penalties ``μ ≥ 0`` (``inf`` drops a column).
    mesh : Mesh, optional
    dtype : numpy.float64 (default) or numpy.float32
        Storage of ``E``. float32 halves memory and re-solve time; every product still
        accumulates in float64 (``apply``, ``block``) except ``columns``, which uses float32
        BLAS: results then agree with float64 storage to ~1e-6 relative, not to round-off.

    Examples
    --------
    The full eigenbasis of ``A φ = λ M φ`` with ``μ = λ²`` is the exact bi-Laplacian kernel;
    the constant (``μ = 0``) is its null space:

    >>> import numpy as np, scipy.linalg as sla, arap_gle
    >>> mesh = arap_gle.shapes.icosphere(1)
    >>> lam, Phi = sla.eigh(mesh.A.toarray(), mesh.M.toarray())
    >>> lam[0] = 0.0
    >>> K = arap_gle.BasisKernel(Phi, lam**2, mesh)
    >>> K.null_space.shape
    (42, 1)
    >>> bool(np.allclose(K.block([0, 7]), arap_gle.ExactKernel(mesh, "bilaplacian").block([0, 7])))
    True
    """

    def __init__(self, E, mu, mesh=None, dtype=np.float64, _parent=None):
        dtype = np.dtype(dtype)
        if dtype not in (np.float64, np.float32):
            raise ValueError(f"basis storage must be float64 or float32, got {dtype}")
        if not (isinstance(E, np.ndarray) and E.dtype == dtype and E.flags.c_contiguous):
            shape = np.shape(E)
            if len(shape) == 2:
                check_memory(float(dtype.itemsize) * shape[0] * shape[1],
                             f"a copy of the {shape[0]} × {shape[1]} basis as {dtype.name}",
                             "pass the basis as a C-contiguous array of that dtype (no copy), "
                             "or use fewer basis functions")
        E = np.ascontiguousarray(E, dtype=dtype)
        mu = np.asarray(mu, dtype=np.float64).ravel()
        if E.ndim != 2 or mu.shape != (E.shape[1],):
            raise ValueError(f"basis of shape {E.shape} needs one penalty per column, got {mu.shape}")
        if np.any(np.isnan(mu)) or np.any(mu < 0):
            raise ValueError("penalties must be >= 0 (use inf to drop a basis function)")
        self.mesh, self.n = mesh, E.shape[0]
        self.E, self.mu, self.dtype = E, mu, dtype
        zero = mu == 0
        self._zero = zero
        if _parent is not None and _parent.E is E and np.array_equal(_parent._zero, zero):
            self._N = _parent._N  # new penalties, same null space: no n×k0 gather
        else:
            self._N = np.asarray(E[:, zero], dtype=np.float64)
        keep = np.flatnonzero((~zero) & np.isfinite(mu))
        if keep.size and np.all(np.diff(keep) == 1):
            # the penalised columns are E[:, j0:j0 + rank]: new penalties copy nothing n×r
            self._base, self._j0 = E, int(keep[0])
        else:
            self._base, self._j0 = np.ascontiguousarray(E[:, keep]), 0
        self._inv = 1.0 / mu[keep]
        self._Ek = self._base[:, self._j0:self._j0 + keep.size]

    @property
    def null_space(self):
        return self._N

    @property
    def rank(self) -> int:
        """Number of penalised basis functions: ``apply`` reads an n×rank block."""
        return self._Ek.shape[1]

    @property
    def basis(self) -> np.ndarray:
        """(n, k) the basis ``E`` (all columns, penalised or not), as stored."""
        return self.E

    has_basis = True

    @property
    def truncated(self) -> bool:
        """Fewer basis functions than vertices (protocol capability)."""
        return self.E.shape[1] < self.n

    def basis_functions(self, rank=None) -> np.ndarray:
        """(n, r) ``E`` (its first ``rank`` columns when given), as stored: the protocol's
        basis capability (the columns in the order given, an eigenbasis's by increasing λ)."""
        E = self.E
        return E if rank is None or rank >= E.shape[1] else E[:, :int(rank)]

    def with_penalty(self, mu):
        """The same basis with new penalties: no eigen-solve, no kernel columns."""
        return BasisKernel(self.E, mu, self.mesh, self.dtype, _parent=self)

    def _rows(self, H):
        return np.asarray(self._Ek[np.asarray(H, dtype=np.int64)], dtype=np.float64)

    def columns(self, H):
        W = self._inv[:, None] * self._rows(H).T
        return np.asarray(self._Ek @ W.astype(self.dtype, copy=False), dtype=np.float64)

    def block(self, H):
        EH = self._rows(H)
        return (EH * self._inv) @ EH.T

    def apply(self, H, a):
        return tall_matmul(self._base, self._inv[:, None] * (self._rows(H).T @ a), self._j0)

    def block_factor(self, H):
        """``B`` (l × rank) with ``K[H, H] = B Bᵀ``: ``E_H diag(1/μ)^{1/2}`` (optional protocol
        member, with :meth:`apply_factor`; GLEProblem solves in coefficient space with them
        when ``K[H, H]`` is too ill-conditioned to factor)."""
        return self._rows(H) * np.sqrt(self._inv)[None, :]

    def apply_factor(self, y):
        """``E diag(1/μ)^{1/2} y`` for coefficients ``y`` (rank × k) of :meth:`block_factor`."""
        return tall_matmul(self._base, np.sqrt(self._inv)[:, None] * np.asarray(y, dtype=np.float64),
                           self._j0)

    def apply_field(self, H, a, b):
        """The GLE field ``K[:, H] a + N b`` in one pass over ``E`` (optional protocol
        member; :class:`~arap_gle.gle.GLEProblem` uses it when present): the coefficients
        of the penalised columns are ``diag(1/μ) E_Hᵀ a``, those of the null space ``b``."""
        if self._base is not self.E:  # penalised columns not a range of E: two passes
            return self.apply(H, a) + self._N @ b
        a = np.asarray(a, dtype=np.float64)
        c = np.zeros((self.E.shape[1], a.shape[1]))
        c[self._j0:self._j0 + self.rank] = self._inv[:, None] * (self._rows(H).T @ a)
        c[self._zero] = b
        return tall_matmul(self.E, c)
