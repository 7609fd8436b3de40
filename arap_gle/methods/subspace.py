"""The subspace global step of the editor (NOTES.md §4b): ARAP minimised over ``U = V + B c``.

For fixed rotations ``R`` the ARAP energy is ``E(U, R) = c_E (Uᵀ A U − 2 Uᵀ b(R)) + const``
(:mod:`arap_gle.methods.arap_energy`), so over ``U = V + B c`` the global step is the
k×k problem of :mod:`solvers.subspace` with the handles as ``U_H = C`` (hard) or as the
penalty ``(c_E/γ) Σ w ‖U_H − C‖²`` (soft). Local and global steps then minimise the same
function, the ARAP energy (plus the penalty when γ > 0), over a fixed set, so **the energy
never increases**, and with ``B`` spanning all of Rⁿ (the full eigenbasis) the step is
classic ARAP's. Per iteration only ``Bᵀ b`` and ``B c`` touch n: O(n·k), no n×n solve.

The columns of ``B`` (the domain's ids: the mesh, or an ROI's vertices, where every column
vanishes outside the ROI because the ROI's vertices are all the rows there are):

- **the kernel's basis** (the protocol's ``kernel.basis_functions(rank)``): a basis
  kernel's ``E`` (Laplace–Beltrami or ROI Dirichlet eigenvectors, any
  :class:`~arap_gle.kernels.basis.BasisKernel`), or for a diffusion wavelet kernel its
  ``rank`` functions of smallest penalty (the coarsest levels;
  their span is that of the top eigenvectors of the diffusion operator T, i.e. of the
  lowest Laplace–Beltrami ones for the mesh-native operator: they add nothing an
  eigenbasis of the same size does not have);
- **lifted functions** (``lifted = q``): ``φ_j · (x, y, z)`` for the first ``q`` basis
  functions — locally varying linear maps, which a smooth rotation field needs and the
  eigenbasis alone lacks;
- **handle functions**, made once per handle set: ``"columns"``, the exact gradient
  kernel's columns ``K[:, H] = A⁺ e_h`` (harmonic bumps at the handles: with them the
  constraints are always satisfiable and well conditioned, so hard handles are met to
  round-off); ``"skinning"``, per handle group (connected handles, two vertices or more:
  a single vertex prescribes no rotation) its harmonic weight
  ``w_g`` (1 on the group, 0 on the other handles, harmonic elsewhere, from the same
  columns) times ``(x, y, z)``: the linear-blend-skinning subspace of Jacobson et al. 2012
  ("Fast automatic skinning transformations"), which moves each group's neighbourhood
  rigidly;
- the domain's null space (constants of components without fixed vertices).

Dependent directions are dropped (:class:`solvers.subspace.Subspace`). The penalties ``μ``
play no role in the step: the subspace is the span of the basis, and the energy minimised
is ARAP's, not GLE's ``Σ μ c²``; they matter only to the correction step. What the
subspace cannot represent is displacements outside its span: fine detail far from the
handles that the basis cannot resolve (high frequencies), so the converged energy is at
least classic ARAP's and approaches it as ``r`` grows.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from solvers.dense import tall_tmatmul
from solvers.subspace import Subspace, SubspaceProblem
from solvers.threads import single_threaded_blas

from ..memory import check_memory

__all__ = ["HANDLE_FUNCTIONS", "SubspaceBuilder", "SubspaceStep", "kernel_basis",
           "handle_groups"]

HANDLE_FUNCTIONS = ("columns", "skinning")

def kernel_basis(kernel, rank=None) -> np.ndarray:
    """(n, r) the basis functions of a kernel (on its own ids) for the subspace step: the
    kernel protocol's ``basis_functions(rank)`` (a basis kernel's ``E``, its first ``rank``
    columns when given; a wavelet kernel's ``rank`` functions of smallest penalty, default
    300); ``ValueError`` for kernels without a basis (``has_basis`` false: the exact
    kernels)."""
    if getattr(kernel, "has_basis", False):
        return kernel.basis_functions(rank)
    raise ValueError(f"step='subspace' needs a kernel with a basis (SpectralKernel, BasisKernel, "
                     f"WaveletKernel); {type(kernel).__name__} has none: use step='correction' "
                     "or a spectral kernel, e.g. SpectralKernel(mesh, 100, 'gradient') (in a "
                     "scene: [method.kernel] type = \"spectral\", r = 100)")


def handle_groups(A, H) -> np.ndarray:
    """(l,) group label of every handle: connected components of the handles in the
    mesh's edge graph (the pattern of ``A``)."""
    H = np.asarray(H, dtype=np.int64)
    if H.size == 0:
        return np.zeros(0, np.int64)
    sub = sp.csr_matrix(A)[H][:, H]
    return connected_components(sub, directed=False)[1]


class SubspaceBuilder:
    """The part of the subspace that does not depend on the handles (basis, lifted
    functions, null space, and their Gram matrices), made once per editor; and for every
    handle set a :class:`SubspaceStep`.

    Parameters
    ----------
    domain : the editor's domain (mesh or ROI domain): ``A``, ``mass``, ``V``, ``null_space``
    kernel : the kernel on the domain's ids (``editor.local_kernel``)
    poisson : the domain's :class:`~arap_gle.mesh.poisson.PoissonSolver` (handle columns)
    lifted : int ≥ 0, number of basis functions lifted to ``φ (x, y, z)``
    handle_functions : subset of :data:`HANDLE_FUNCTIONS`
    rank : basis functions taken from the kernel (``None``: all of a basis kernel's)
    dtype : storage of the lifted and handle blocks (float32 with a float32 basis)
    """

    def __init__(self, domain, kernel, poisson, lifted=30, handle_functions=HANDLE_FUNCTIONS,
                 rank=None, rank_tol=None):
        unknown = [f for f in handle_functions if f not in HANDLE_FUNCTIONS]
        if unknown:
            raise ValueError(f"unknown handle functions {unknown}; expected a subset of "
                             f"{list(HANDLE_FUNCTIONS)}")
        self.domain, self.kernel, self.poisson = domain, kernel, poisson
        self.handle_functions = tuple(handle_functions)
        Phi = kernel_basis(kernel, rank)
        lam = kernel.basis_eigenvalues
        #: 1/λ of the basis when it is the kernel's eigenbasis (A φ = λ M φ, M-orthonormal;
        #: 0 for λ = 0): then Φᵀ M K[:, H] = diag(1/λ) Φ_Hᵀ needs no n × r × l product
        self._inv_lam = None
        if lam is not None and np.shape(lam)[0] >= Phi.shape[1]:
            lam = np.asarray(lam, dtype=np.float64)[:Phi.shape[1]]
            zero = lam <= 1e-9 * max(float(lam.max(initial=0.0)), 1e-300)
            self._inv_lam = np.where(zero, 0.0, 1.0 / np.where(zero, 1.0, lam))
        self.dtype = Phi.dtype
        n = domain.n
        q = min(int(lifted), Phi.shape[1])
        check_memory(float(Phi.dtype.itemsize) * n * 3 * q,
                     f"{3 * q} lifted basis functions on {n} vertices", "lower lifted")
        # coordinates about the centroid: the same span, better conditioned products
        X = np.asarray(domain.V, dtype=np.float64)
        X = X - X.mean(axis=0)
        blocks = [Phi]
        if q:
            L = np.empty((n, 3 * q), dtype=Phi.dtype)
            P = np.asarray(Phi[:, :q], dtype=np.float64)
            for a in range(3):
                L[:, a * q:(a + 1) * q] = P * X[:, a:a + 1]
            blocks.append(L)
        N = domain.null_space
        if N.shape[1]:
            blocks.append(np.ascontiguousarray(N, dtype=np.float64))
        self.lifted = q
        self._X = X
        self._fixed = None
        self._FtAV = None  # Bᵀ A V of the fixed blocks, made with the first handle set
        self._MN = None    # M N, made with the first handle set (Subspace keeps Fᵀ M N)
        self._blocks = blocks
        self.rank_tol = rank_tol

    @property
    def fixed(self) -> Subspace:
        """The handle-independent subspace (its Gram matrices made on first use)."""
        if self._fixed is None:
            self._fixed = Subspace(self._blocks, self.domain.A, self.domain.mass,
                                   rank_tol=self.rank_tol)
        return self._fixed

    def handle_blocks(self, H, labels=None):
        """The handle functions of :attr:`handle_functions` for the handle rows ``H``, what
        is known of their stiffness, and the blocks to protect from truncation (the
        columns; :class:`solvers.subspace.Subspace`). ``labels``: :func:`handle_groups` of
        ``H`` when already known."""
        dom, ps = self.domain, self.poisson
        n, l = dom.n, H.size
        if not self.handle_functions or l == 0:
            return [], {}, ()
        check_memory(8.0 * n * l * 2, f"the handle functions of {l} handles on {n} vertices",
                     "use fewer handles, or handle_functions=() (the basis alone)")
        # (I − M N Nᵀ) E_H built directly (Nᵀ E_H = N_Hᵀ): one n × l pass instead of three
        N = dom.null_space
        Y = -(ps.MN @ N[H].T) if N.shape[1] else np.zeros((n, l))
        Y[H, np.arange(l)] += 1.0
        KH = ps.solve(Y, project=True)                     # K[:, H] of the exact gradient kernel
        del Y
        out, known, mass = [], {}, {}
        base = len(self._blocks)
        if "columns" in self.handle_functions:
            # A K[:, H] = (I − M N Nᵀ) E_H: the stiffness Gram needs no n × l product
            EH = sp.csc_matrix((np.ones(l), (H, np.arange(l))), shape=(n, l))
            N = dom.null_space
            if self._MN is None:  # the same array for every handle set: its products are kept
                self._MN = dom.mass[:, None] * N
            known[base] = (EH, self._MN, N[H])
            if self._inv_lam is not None:
                mass[(0, base)] = (np.asarray(self._blocks[0][H], dtype=np.float64) * self._inv_lam).T
            # float64 whatever the basis: packed handles have nearly dependent columns, whose
            # differences float32 would not resolve
            out.append(np.ascontiguousarray(KH, dtype=np.float64))
        if labels is None:
            labels = handle_groups(dom.A, H)
        sizes = np.bincount(labels)
        if "skinning" in self.handle_functions and np.any(sizes >= 2):
            # groups of one vertex prescribe no rotation: their column is their skinning
            # weight's translation part already, and w·(x, y, z) would add three columns
            # per handle (150 for 50 point handles) for little
            keep = sizes[labels] >= 2
            lab = np.unique(labels[keep], return_inverse=True)[1]
            g = int(lab.max()) + 1
            Ind = np.zeros((l, g))
            Ind[np.flatnonzero(keep), lab] = 1.0
            # harmonic interpolation of the indicators: KH a + N b with
            # [K_HH N_H; N_Hᵀ 0] [a; b] = [Ind; 0] (GLE with the exact gradient kernel)
            N = dom.null_space
            k0 = N.shape[1]
            S = np.zeros((l + k0, l + k0))
            S[:l, :l] = KH[H]
            S[:l, l:] = N[H]
            S[l:, :l] = N[H].T
            rhs = np.zeros((l + k0, g))
            rhs[:l] = Ind
            ab = np.linalg.lstsq(S, rhs, rcond=1e-12)[0]
            Wg = KH @ ab[:l] + (N @ ab[l:] if k0 else 0.0)
            Sk = np.empty((n, 3 * g), dtype=self.dtype)
            for a in range(3):
                Sk[:, a * g:(a + 1) * g] = Wg * self._X[:, a:a + 1]
            out.append(Sk)
        return out, {"stiffness": known, "mass_known": mass}, \
            ((base,) if "columns" in self.handle_functions else ())

    def step(self, H, w, gamma, handles=None) -> "SubspaceStep":
        """The global step for handle rows ``H`` (the domain's ids; ``handles``: the same
        handles' mesh ids, default ``H``)."""
        H = np.asarray(H, dtype=np.int64)
        labels = handle_groups(self.domain.A, H)
        sizes = np.bincount(labels) if H.size else np.zeros(0, np.int64)
        k = sum(b.shape[1] for b in self._blocks) + (
            H.size * ("columns" in self.handle_functions)
            + 3 * int(np.sum(sizes >= 2)) * ("skinning" in self.handle_functions))
        # the k × k Gram matrices, their eigen-decomposition and the constraint SVD (about
        # eight dense k × k arrays); O(k³) time, so thousands of handles cost seconds
        check_memory(8.0 * 8 * k * k, f"the subspace step's {k} × {k} matrices ({H.size} handles, "
                     f"{k - H.size} other functions)",
                     "use fewer handles (a group that moves rigidly needs few), fix the vertices "
                     "that never move through a region of interest, or step='correction'")
        # one BLAS thread (the Gram products run their own pool of one-thread slabs): the
        # subspace, and so every result, is the same whatever the thread count
        with single_threaded_blas():
            fixed = self.fixed
            extra, known, protect = self.handle_blocks(H, labels)
            S = Subspace(fixed.blocks + extra, self.domain.A, self.domain.mass, parent=fixed,
                         rank_tol=self.rank_tol, protect=protect, **known)
            # Bᵀ A V: the fixed blocks' rows are kept, only the handle functions' are new
            if self._FtAV is None:
                self._AV = np.asarray(self.domain.A @ np.asarray(self.domain.V, dtype=np.float64))
                self._FtAV = fixed.project(self._AV)
            BtAV = np.vstack([self._FtAV] + [tall_tmatmul(b, self._AV) for b in extra])
            return SubspaceStep(S, H, w, gamma, self.domain.V, BtAV,
                                handles=H if handles is None else handles)


class SubspaceStep:
    """One handle set's subspace global step: ``step(b, C, U)`` → positions (n, 3), the
    editor's :class:`~arap_gle.methods.editor.GlobalStep` (``H`` rows of the iterate,
    ``handles`` their mesh ids, ``w``, ``name``)."""

    name = "subspace"

    def __init__(self, subspace, H, w, gamma, V, BtAV=None, handles=None):
        self.subspace = subspace
        self.H, self.w = H, w
        self.handles = H if handles is None else handles
        self.problem = SubspaceProblem(subspace, H, w, gamma, np.asarray(V, dtype=np.float64),
                                       BtAx0=BtAV)

    @property
    def size(self) -> int:
        """Functions in the subspace after dropping dependent ones."""
        return self.subspace.rank

    def step(self, b, C, U=None) -> np.ndarray:
        """The minimiser over the subspace for ``b`` and ``C`` (``U`` plays no role)."""
        return self.problem.positions(b, C)
