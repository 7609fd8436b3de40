"""GLE kernels ``K = Σ_i e_i e_iᵀ / μ_i`` (paper §5–6; NOTES.md §1–3).

The kernel protocol, all that :func:`~arap_gle.gle.gle_solve`, the editor and later
bases need, is four members:

- ``columns(H)`` → (n, l) ``K[:, H]``;
- ``block(H)`` → (l, l) ``K[H, H]``;
- ``apply(H, a)`` → (n, k) ``K[:, H] @ a`` (may avoid forming the columns: spectral
  kernels compute ``Φ (diag(1/μ) (Φ_Hᵀ a))`` in O(n·r));
- ``null_space`` → (n, k0) the unpenalised functions ``N`` (``μ = 0``), empty when none.

Kernels also carry ``n`` and ``mesh`` (``None`` for kernels on a bare basis). Optional:
``apply_field(H, a, b)`` → ``K[:, H] a + N b`` in one pass (basis kernels), and
``block_factor(H)`` → ``B`` with ``K[H, H] = B Bᵀ`` (or ``None``) with ``apply_factor(y)``,
which :class:`~arap_gle.gle.GLEProblem` uses when ``K[H, H]`` is too ill-conditioned to
factor (a solve in coefficient space).
"""
from __future__ import annotations

from collections import OrderedDict

import numpy as np

from .poisson import poisson_solver

__all__ = ["Kernel", "SpectralKernel", "ExactKernel", "BasisKernel", "spectral_penalty"]


class Kernel:
    """Base class with the default ``block`` and ``apply`` from ``columns``."""

    mesh = None
    n: int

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
    """

    def __init__(self, E, mu, mesh=None, dtype=np.float64, _parent=None):
        dtype = np.dtype(dtype)
        if dtype not in (np.float64, np.float32):
            raise ValueError(f"basis storage must be float64 or float32, got {dtype}")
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
        from solvers.dense import tall_matmul
        return tall_matmul(self._base, self._inv[:, None] * (self._rows(H).T @ a), self._j0)

    def block_factor(self, H):
        """``B`` (l × rank) with ``K[H, H] = B Bᵀ``: ``E_H diag(1/μ)^{1/2}`` (optional protocol
        member, with :meth:`apply_factor`; GLEProblem solves in coefficient space with them
        when ``K[H, H]`` is too ill-conditioned to factor)."""
        return self._rows(H) * np.sqrt(self._inv)[None, :]

    def apply_factor(self, y):
        """``E diag(1/μ)^{1/2} y`` for coefficients ``y`` (rank × k) of :meth:`block_factor`."""
        from solvers.dense import tall_matmul
        return tall_matmul(self._base, np.sqrt(self._inv)[:, None] * np.asarray(y, dtype=np.float64),
                           self._j0)

    def apply_field(self, H, a, b):
        """The GLE field ``K[:, H] a + N b`` in one pass over ``E`` (optional protocol
        member; :class:`~arap_gle.gle.GLEProblem` uses it when present): the coefficients
        of the penalised columns are ``diag(1/μ) E_Hᵀ a``, those of the null space ``b``."""
        from solvers.dense import tall_matmul
        if self._base is not self.E:  # penalised columns not a range of E: two passes
            return self.apply(H, a) + self._N @ b
        a = np.asarray(a, dtype=np.float64)
        c = np.zeros((self.E.shape[1], a.shape[1]))
        c[self._j0:self._j0 + self.rank] = self._inv[:, None] * (self._rows(H).T @ a)
        c[self._zero] = b
        return tall_matmul(self.E, c)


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

    Examples
    --------
    >>> import arap_gle
    >>> mesh = arap_gle.shapes.icosphere(2)
    >>> K = arap_gle.SpectralKernel(mesh, 20, "bilaplacian", progress=False)
    >>> K.null_space.shape
    (162, 1)
    """

    def __init__(self, mesh, r, penalty="bilaplacian", eig=None, progress=True, dtype=np.float64,
                 _parent=None):
        if eig is None:
            from .eigenbasis import eigenbasis
            eig = eigenbasis(mesh, r, progress=progress)
        lam, Phi = eig
        if np.asarray(lam).shape[0] < r or np.asarray(Phi).shape[1] < r:
            raise ValueError(f"SpectralKernel: r = {r} but only {np.asarray(lam).shape[0]} eigenpairs were given")
        lam, Phi = np.asarray(lam)[:r], np.asarray(Phi)[:, :r]
        self.lam, self.r, self.penalty = lam, r, penalty
        if _parent is not None and Phi.shape == _parent.E.shape:
            Phi = _parent.E  # the same array object: lets the null space be shared
        super().__init__(Phi, spectral_penalty(lam, penalty), mesh, dtype, _parent)

    def with_penalty(self, penalty):
        """The same eigenpairs with other penalties (no eigen-solve, no copy of Φ)."""
        return SpectralKernel(self.mesh, self.r, penalty, eig=(self.lam, self.E), dtype=self.dtype,
                              _parent=self)


class ExactKernel(Kernel):
    """The untruncated gradient (``Σ_{λ>0} φφᵀ/λ``) or bi-Laplacian (``Σ φφᵀ/λ²``)
    kernel through one factorisation of the grounded ``A`` per mesh (NOTES.md §3).

    ``K₁ y = z`` with ``A z = (I − M N Nᵀ) y`` and ``Nᵀ M z = 0``; ``K₂ = K₁ M K₁``.
    A column costs one (gradient) or two (bi-Laplacian) back-substitutions; columns are
    kept per vertex (bounded memory), so regrouping handles reuses them. The gradient
    kernel's block ``K[H, H]`` needs no column at all when CHOLMOD is installed: sparse
    forward solves along the elimination tree (:mod:`solvers.triangular`), ~10× cheaper.

    Parameters
    ----------
    mesh : Mesh
    kind : {"gradient", "bilaplacian"}
    max_cached_bytes : int
        Memory for kept columns (default 256 MiB).
    """

    def __init__(self, mesh, kind="gradient", max_cached_bytes=2**28):
        if kind not in ("gradient", "bilaplacian"):
            raise ValueError(f"unknown exact kernel {kind!r}; expected 'gradient' or 'bilaplacian'")
        self.mesh, self.n, self.kind = mesh, mesh.n, kind
        self.solver = poisson_solver(mesh)
        self._cols: OrderedDict[int, np.ndarray] = OrderedDict()
        self._max_cols = max(16, int(max_cached_bytes // (8 * mesh.n)))
        self.columns_computed = 0  # back-substitution batches are observable in tests
        self.blocks_from_factor = 0  # K[H, H] made by sparse forward solves

    @property
    def null_space(self):
        return self.mesh.null_space

    def apply(self, H, a):
        """``K[:, H] a`` as ``K (Sᵀ a)``: one solve per column of ``a`` (two for the
        bi-Laplacian), O(n) memory, no kernel columns."""
        H = np.asarray(H, dtype=np.int64)
        a = np.asarray(a, dtype=np.float64)
        Y = np.zeros((self.n,) + a.shape[1:])
        np.add.at(Y, H, a)
        return self.apply_full(Y)

    def apply_full(self, Y):
        """``K Y`` for any (n, k) ``Y`` (one or two solves per column)."""
        s = self.solver
        Z = s.solve(s.project_rhs(Y))
        if self.kind == "bilaplacian":
            Z = s.solve(s.project_rhs(self.mesh.mass[:, None] * Z))
        return Z

    def block(self, H):
        """``K[H, H]``. Gradient kernel with CHOLMOD: from sparse forward solves
        (:meth:`PoissonSolver.inverse_block`, no column computed); otherwise from the kept
        columns' rows H (no n×l gather)."""
        H = np.asarray(H, dtype=np.int64)
        if self.kind == "gradient" and not self.has_columns(H):
            out = self.solver.inverse_block(H)
            if out is not None:
                self.blocks_from_factor += 1
                return out
        self._ensure(H)
        out = np.stack([self._cols[h][H] for h in H.tolist()], axis=1)
        self._trim(H.size)
        return out

    def _ensure(self, H):
        missing = [h for h in dict.fromkeys(H.tolist()) if h not in self._cols]
        if missing:
            Y = np.zeros((self.n, len(missing)))
            Y[missing, np.arange(len(missing))] = 1.0
            Z = np.asfortranarray(self.apply_full(Y))  # contiguous columns to keep
            self.columns_computed += len(missing)
            for i, h in enumerate(missing):
                self._cols[h] = Z[:, i].copy()

    def _trim(self, keep):
        while len(self._cols) > max(self._max_cols, keep):
            self._cols.popitem(last=False)

    def has_columns(self, H) -> bool:
        """Whether ``K[:, H]`` is kept already (no solve needed)."""
        return all(int(h) in self._cols for h in np.asarray(H).ravel())

    def columns(self, H):
        H = np.asarray(H, dtype=np.int64)
        self._ensure(H)
        out = np.empty((self.n, H.size), order="F")
        for i, h in enumerate(H.tolist()):
            out[:, i] = self._cols[h]
            self._cols.move_to_end(h)
        self._trim(H.size)
        return out
