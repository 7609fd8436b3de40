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
- **the kernel's functions of the handle set** (kernels with ``has_local_basis``, e.g. the
  localised heat frame of :class:`~arap_gle.kernels.localized.LocalWaveletKernel`:
  ``kernel.local_basis(H)``, one block per handle set, :meth:`SubspaceBuilder.local_blocks`);
  for such a kernel the null space and the region blend, both global, are left out, so an
  edit stays within the functions' supports;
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

**Handle regions** (issue 20, docs/subspace_regions.md): with hard handles, a connected group
of at least ``region_size`` vertices (:data:`REGION_SIZE`) gets no column per vertex. Every
function above is multiplied by a weight ``ψ`` that is 0 on the regions
(:func:`region_weights`), and each region ``i`` adds ``w_i·[1, x, y, z]`` (``w_i`` 1 on it, 0
on the other regions) and the blend ``ψ s_i·[1, x, y, z]``: an affine target of the region is
met to round-off by its four functions, and the small system has ``4g + |P|`` constraint
directions, not one per handle. A region whose targets are not affine gets its columns back
(:meth:`SubspaceStep.non_affine`); with no region the step is as before. Chosen over a
Dirichlet basis on the complement because that would cost an eigen-solve per handle set;
``ψ`` costs one Dijkstra pass per region, and the Gram matrices of ``ψ·F`` read only the
rows near the regions (measurements: docs/subspace_regions.md).

**Enrichment** (docs/subspace_regions.md): when a run stalls, :meth:`SubspaceStep.enrich`
adds ``ψ·A⁺ P (b(R) − A U)``, the classic global step's correction of the current iterate,
as three functions per full-space step, two steps per round (nested: :meth:`solvers.subspace.Subspace.extend`, so the energy stays
monotone); what the basis cannot resolve at the scale of a detailed mesh's folds is what it
gains (the armadillo's region edits: 1.49–1.80× classic ARAP's energy → 1.005–1.013×).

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
from scipy.sparse.csgraph import connected_components, dijkstra

from solvers import sparse_blocks
from solvers.dense import tall_tmatmul
from solvers.gram import row_grams
from solvers.subspace import Subspace, SubspaceProblem
from solvers.threads import single_threaded_blas

from ..handles import at_rest, fixed_groups
from ..memory import check_memory

__all__ = ["HANDLE_FUNCTIONS", "SubspaceBuilder", "SubspaceStep", "kernel_basis",
           "handle_groups", "region_weights", "plane_coordinates", "REGION_SIZE", "REGION_FALLOFF"]

#: handle groups of at least this many connected vertices are *regions* (hard handles only):
#: their motion is represented by four functions, not one column per vertex
REGION_SIZE = 32

#: the falloff ρ of the vanishing weight ψ, as a fraction of the domain's bounding-box
#: diagonal (docs/subspace_regions.md: measured against 0.1 to 1)
REGION_FALLOFF = 0.05

#: a region's targets count as an affine image of its rest positions when the least-squares
#: affine fit leaves at most this fraction of the bounding-box diagonal
AFFINE_TOL = 1e-11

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


def plane_coordinates(V) -> int:
    """The coordinates the subspace's coordinate functions use: 2 when every z of the rest
    positions ``V`` (n, 3) is zero (a planar mesh, or an ROI of one: ``mesh.dim == 2``),
    else 3. On a plane ``φ·z``, the skinning ``w·z`` and the ``z`` of ``[1, x, y, z]``
    vanish: they are left out (a zero column has no direction to keep), and an in-plane
    edit solves the x and y columns only (:meth:`SubspaceStep.step`).

    >>> import arap_gle
    >>> from arap_gle.mesh.planar import rectangle
    >>> plane_coordinates(rectangle((2.0, 1.0), (4, 2)).V), plane_coordinates(arap_gle.shapes.icosphere(1).V)
    (2, 3)
    """
    V = np.asarray(V)
    return 2 if V.ndim == 2 and V.shape[1] == 3 and not np.any(V[:, 2]) else 3


def handle_groups(A, H) -> np.ndarray:
    """(l,) group label of every handle: connected components of the handles in the
    mesh's edge graph (the pattern of ``A``)."""
    H = np.asarray(H, dtype=np.int64)
    if H.size == 0:
        return np.zeros(0, np.int64)
    sub = sp.csr_matrix(A)[H][:, H]
    return connected_components(sub, directed=False)[1]


def _edge_lengths(A, V) -> sp.csr_matrix:
    """The mesh's edge graph (the off-diagonal pattern of ``A``) weighted by edge length."""
    C = sp.triu(sp.csr_matrix(A), k=1).tocoo()
    V = np.asarray(V, dtype=np.float64)
    L = np.linalg.norm(V[C.row] - V[C.col], axis=1)
    # a zero-length edge would read as "no edge" in csgraph: the smallest positive length
    L = np.maximum(L, 1e-12 * max(float(L.max(initial=0.0)), 1e-300))
    return sp.csr_matrix((L, (C.row, C.col)), shape=A.shape)


def region_weights(A, V, regions, rho, shepard=False):
    """The region weights of the subspace step: ``ψ`` (n,), 0 on every region vertex, and
    per region ``w_i`` (n, g), 1 on region ``i`` and 0 on the other regions, with
    ``ψ + Σ_i w_i = 1`` (a partition of unity: translations stay in the span).

    ``ψ = 1 − (1 − min(d/ρ, 1))²`` with ``d`` the edge-graph (Dijkstra) distance to the
    nearest region vertex: linear at the regions (so that ``ψ·f`` can match any normal
    derivative there), 1 farther than ``ρ``; ``w_i = (1 − ψ) s_i`` with Shepard's
    inverse-distance weights ``s_i = d_i⁻¹ / Σ_j d_j⁻¹``. One Dijkstra pass per region, no
    linear solve.

    Parameters
    ----------
    A : (n, n) sparse, the domain's Laplacian (its pattern is the edge graph)
    V : (n, 3) rest positions
    regions : list of (n_i,) int arrays, the vertices of each region
    rho : float > 0, the falloff distance
    shepard : bool, also return the Shepard weights ``s`` (n, g)

    Examples
    --------
    >>> import arap_gle
    >>> m = arap_gle.shapes.icosphere(2)
    >>> top, bot = np.flatnonzero(m.V[:, 2] > 0.8), np.flatnonzero(m.V[:, 2] < -0.8)
    >>> psi, W = region_weights(m.A, m.V, [top, bot], 0.5)
    >>> bool(np.all(psi[top] == 0) and np.all(W[top, 0] == 1) and np.all(W[bot, 0] == 0))
    True
    >>> bool(np.allclose(psi + W.sum(axis=1), 1))
    True
    """
    G = _edge_lengths(A, V)
    n = G.shape[0]
    D = np.empty((n, len(regions)))
    for i, R in enumerate(regions):
        D[:, i] = dijkstra(G, directed=False, indices=np.asarray(R), min_only=True)
    d = D.min(axis=1)
    t = np.minimum(d / float(rho), 1.0)        # inf (another component) → 1
    psi = 1.0 - (1.0 - t) ** 2
    with np.errstate(divide="ignore"):
        inv = 1.0 / D
    on = np.isinf(inv)
    inv[on] = 0.0
    hit = on.any(axis=1)
    inv[hit] = on[hit]
    tot = inv.sum(axis=1)
    S = np.divide(inv, tot[:, None], out=np.zeros_like(inv), where=tot[:, None] > 0)
    W = (1.0 - psi)[:, None] * S
    return (psi, W, S) if shepard else (psi, W)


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
                 rank=None, rank_tol=None, region_size=REGION_SIZE, region_falloff=REGION_FALLOFF):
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
        #: coordinates of the coordinate functions: 2 on a plane (:func:`plane_coordinates`)
        self.coords = d = plane_coordinates(domain.V)
        q = min(int(lifted), Phi.shape[1])
        check_memory(float(Phi.dtype.itemsize) * n * 3 * q,
                     f"{3 * q} lifted basis functions on {n} vertices", "lower lifted")
        # coordinates about the centroid: the same span, better conditioned products
        X = np.asarray(domain.V, dtype=np.float64)
        X = X - X.mean(axis=0)
        blocks = [Phi]
        if q:
            L = np.empty((n, d * q), dtype=Phi.dtype)
            P = np.asarray(Phi[:, :q], dtype=np.float64)
            for a in range(d):
                L[:, a * q:(a + 1) * q] = P * X[:, a:a + 1]
            blocks.append(L)
        N = domain.null_space
        # a kernel whose functions come with the handles (a localised frame) gets no global
        # translations: with them every edit would move the whole surface
        if N.shape[1] and not getattr(kernel, "has_local_basis", False):
            blocks.append(np.ascontiguousarray(N, dtype=np.float64))
        self.lifted = q
        self._X = X
        self._fixed = None
        self._FtAV = None  # Bᵀ A V of the fixed blocks, made with the first handle set
        self._MN = None    # M N, made with the first handle set (Subspace keeps Fᵀ M N)
        self._blocks = blocks
        self.rank_tol = rank_tol
        #: groups of at least this many vertices are regions (``None``: none are)
        self.region_size = region_size
        self.region_falloff = float(region_falloff)
        # the blend ψ s_i [1, x, y, z] is global (Shepard weights): a kernel whose basis comes
        # with the handles (a localised frame) keeps the edit local without it
        self.region_blend = not getattr(kernel, "has_local_basis", False)
        #: whether regions whose targets are their rest positions are fixed (``Editor``'s
        #: ``fixed_groups="boundary"``)
        self.fixed_groups = True

    def _weighted_blocks(self):
        """The handle-independent blocks as the region step's weighted blocks (float64,
        C-contiguous: read in place by :class:`solvers.block_passes.Blocks`; a column slice
        of the kernel's basis is copied once per editor), or ``None`` for a float32 basis."""
        if any(b.dtype != np.float64 for b in self._blocks):
            return None
        if getattr(self, "_Fc", None) is None:
            self._Fc = [b if b.flags.c_contiguous else np.ascontiguousarray(b) for b in self._blocks]
        return self._Fc

    def _csr(self) -> sp.csr_matrix:
        """The domain's ``A`` in CSR (kept: the region Gram reads its rows)."""
        if getattr(self, "_A_csr", None) is None:
            self._A_csr = sp.csr_matrix(self.domain.A)
        return self._A_csr

    def _AV_full(self) -> np.ndarray:
        """(n, 3) ``A V`` of the domain (kept)."""
        if getattr(self, "_AV", None) is None:
            self._AV = np.asarray(self.domain.A @ np.asarray(self.domain.V, dtype=np.float64))
        return self._AV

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
            d = self.coords
            Sk = np.empty((n, d * g), dtype=self.dtype)
            for a in range(d):
                Sk[:, a * g:(a + 1) * g] = Wg * self._X[:, a:a + 1]
            out.append(Sk)
        return out, {"stiffness": known, "mass_known": mass}, \
            ((base,) if "columns" in self.handle_functions else ())

    def local_blocks(self, H) -> list:
        """The kernel's functions for the handle rows ``H`` (the protocol's
        ``has_local_basis``: e.g. the localised heat frame of
        :class:`~arap_gle.kernels.localized.LocalWaveletKernel`), as one block; none for
        other kernels."""
        if not getattr(self.kernel, "has_local_basis", False) or H.size == 0:
            return []
        B = self.kernel.local_basis(H)
        # a sparse frame stays one sparse block (its products cost O(nnz), not O(n r))
        B = sparse_blocks.as_sparse_block(B) if sp.issparse(B) else \
            np.ascontiguousarray(B, dtype=np.float64)
        return [B] if B.shape[1] else []

    def region_labels(self, labels, gamma, points=()) -> np.ndarray:
        """The group labels that are regions: groups of at least :attr:`region_size`
        vertices, hard handles only (soft ones must be free to leave an affine image), and
        not among ``points`` (groups given per-vertex columns, e.g. for a non-affine
        target)."""
        if not self.region_size or gamma > 0 or labels.size == 0:
            return np.zeros(0, np.int64)
        sizes = np.bincount(labels)
        big = np.flatnonzero(sizes >= int(self.region_size))
        return np.setdiff1d(big, np.asarray(list(points), dtype=np.int64))

    def step(self, H, w, gamma, handles=None, points=(), rest=None) -> "SubspaceStep":
        """The global step for handle rows ``H`` (the domain's ids; ``handles``: the same
        handles' mesh ids, default ``H``). ``points``: group labels (:func:`handle_groups`)
        kept as per-vertex columns even when they are large enough to be regions. ``rest``:
        (l,) bool, the handles whose targets are their rest positions
        (:func:`~arap_gle.handles.at_rest`): a region all at rest is *fixed*, where every
        function vanishes (no functions and no constraint rows of its own)."""
        H = np.asarray(H, dtype=np.int64)
        labels = handle_groups(self.domain.A, H)
        sizes = np.bincount(labels) if H.size else np.zeros(0, np.int64)
        regions = self.region_labels(labels, gamma, points)
        if regions.size:
            fixed = ()
            if rest is not None and self.fixed_groups:
                fix = fixed_groups(labels, rest)
                fixed = tuple(int(r) for r in regions if fix[labels == r].all())
            return self._region_step(H, w, gamma, handles, labels, regions, points, fixed)
        k = sum(b.shape[1] for b in self._blocks) + (
            H.size * ("columns" in self.handle_functions)
            + self.coords * int(np.sum(sizes >= 2)) * ("skinning" in self.handle_functions))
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
            extra = extra + self.local_blocks(H)
            S = Subspace(fixed.blocks + extra, self.domain.A, self.domain.mass, parent=fixed,
                         rank_tol=self.rank_tol, protect=protect, **known)
            # Bᵀ A V: the fixed blocks' rows are kept, only the handle functions' are new
            if self._FtAV is None:
                self._AV = np.asarray(self.domain.A @ np.asarray(self.domain.V, dtype=np.float64))
                self._FtAV = fixed.project(self._AV)
            BtAV = np.vstack([self._FtAV] + [sparse_blocks.tmatmul(b, self._AV) for b in extra])
            step = SubspaceStep(S, H, w, gamma, self.domain.V, BtAV,
                                handles=H if handles is None else handles)
            step.builder = self
            return step


    def _weighted_gram(self, psi, direct=None):
        """``(ψF)ᵀ A (ψF)`` and ``(ψF)ᵀ M (ψF)`` of the handle-independent blocks ``F``
        (n × k₀) from their kept Gram matrices ``G = FᵀAF``, ``W = FᵀMF``.

        With ``e = 1 − ψ``, nonzero on the rows ``S`` where ``ψ ≠ 1`` only (the regions and
        their band), ``ψF = F − eF`` gives

            (ψF)ᵀ A (ψF) = G − sym((eF)_Sᵀ (A (1 + ψ) F)_S)
            (ψF)ᵀ M (ψF) = W − F_Sᵀ diag(m (1 − ψ²))_S F_S

        (``2 (eF)ᵀAF − (eF)ᵀA(eF) = (eF)ᵀ A (2 − e) F``; ``sym(X) = (X + Xᵀ)/2``): one
        ``|S| × k₀ × k₀`` product and one symmetric (``syrk``, half of one) over the rows
        of ``S``, the sparse ``(A (1 + ψ) F)_S`` reading their neighbours' rows in place,
        in slabs on every core (:func:`solvers.gram.row_grams`): O(|S|·k₀²), not O(n·k₀²).
        When the rows where ``ψ > 0`` are fewer than ``S`` (``direct`` None: by that count;
        a small ROI around a large region, the armadillo arm's hand), the direct products
        over those rows: ``X = (ψF)_P``, ``Xᵀ (A X)`` and ``Xᵀ M X``."""
        fixed = self.fixed
        mass = np.asarray(self.domain.mass, dtype=np.float64)
        S = np.flatnonzero(psi != 1)
        if S.size == 0:
            return fixed.G, fixed.W, len(self._blocks)
        A = self._csr()
        P = np.flatnonzero(psi != 0)
        if direct is None:
            direct = P.size < S.size
        if direct:
            # ψF vanishes outside P: Σ_P ψ_i F_iᵀ (A ψF)_i and Σ_P m_i ψ_i² F_iᵀ F_i
            p = psi[P]
            G, W = row_grams(A, P, p, psi, mass[P] * p * p, self._blocks)
            return 0.5 * (G + G.T), W, len(self._blocks)
        e = 1.0 - psi[S]
        X, Wc = row_grams(A, S, e, 1.0 + psi, mass[S] * e * (2.0 - e), self._blocks)
        G = fixed.G - 0.5 * (X + X.T)
        return 0.5 * (G + G.T), fixed.W - Wc, len(self._blocks)

    def _region_step(self, H, w, gamma, handles, labels, regions, points, fixed=()) -> "SubspaceStep":
        """The subspace with handle regions (docs/subspace_regions.md): every function of
        the handle-independent blocks and the point handles' functions multiplied by ``ψ``
        (0 on the regions), and per moving region ``w_i·[1, x, y, z]``, which meet any
        affine target of the region exactly; the small system then has four unknowns per
        region and coordinate, not one per region vertex. A ``fixed`` region (labels; its
        targets its rest positions) has no functions: everything vanishes there already,
        so it needs neither functions nor constraint rows."""
        dom = self.domain
        n = dom.n
        inreg = np.isin(labels, regions)
        groups = [H[labels == g] for g in regions]
        fixed = tuple(int(r) for r in fixed)
        mov = [i for i, r in enumerate(regions) if int(r) not in fixed]
        P = H[~inreg]
        V = np.asarray(dom.V, dtype=np.float64)
        rho = self.region_falloff * float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))
        g = len(groups)
        check_memory(8.0 * n * (sum(b.shape[1] for b in self._blocks) + 4 * g + 3 * P.size),
                     f"the region subspace of {g} regions and {P.size} point handles on {n} "
                     "vertices", "lower the kernel's rank or lifted")
        with single_threaded_blas():
            psi, Wr, Sh = region_weights(dom.A, V, groups, rho, shepard=True)
            # ψ·F of the kept blocks is never formed: they stay as they are and the products
            # apply ψ (Subspace(weight=)), so a new handle set writes no n × k array (at 164k a
            # fresh 0.5 GB copy whose page faults took seconds: docs/subspace_regions.md);
            # a float32 basis gets its ψ·F (the weighted passes read float64)
            F = self._weighted_blocks()
            blocks = list(F) if F is not None else \
                [np.asarray(psi[:, None] * b, dtype=b.dtype) for b in self._blocks]
            gram = self._weighted_gram(psi)
            protect = []
            if P.size:
                extra, _, prot = self.handle_blocks(P, handle_groups(dom.A, P))
                for j, e in enumerate(extra):
                    if len(self._blocks) + j in prot:
                        protect.append(len(blocks))
                    blocks.append(np.asarray(psi[:, None] * e, dtype=e.dtype))
            for e in self.local_blocks(H):
                e = sparse_blocks.weighted(e, psi)  # without the functions inside a region
                if e is not None:
                    blocks.append(e)
            gm, d = len(mov), self.coords
            Rb = np.empty((n, (d + 1) * gm))
            Rb[:, :gm] = Wr[:, mov]
            for a in range(d):
                Rb[:, (a + 1) * gm:(a + 2) * gm] = Rb[:, :gm] * self._X[:, a:a + 1]
            if self.region_blend and g > 1:
                # the blend between the regions, vanishing on them: ψ s_i [1, x, y, z] (the
                # skinning subspace's rigid pieces, which ψ·basis lacks far from the regions)
                Bl = np.empty((n, (d + 1) * g))
                Bl[:, :g] = psi[:, None] * Sh
                for a in range(d):
                    Bl[:, (a + 1) * g:(a + 2) * g] = Bl[:, :g] * self._X[:, a:a + 1]
                blocks.append(Bl)
            if gm:
                protect.append(len(blocks))
                blocks.append(Rb)
            S = Subspace(blocks, dom.A, dom.mass, rank_tol=self.rank_tol, protect=protect,
                         gram=gram, weight=(psi, len(self._blocks)) if F is not None else None)
            if self._FtAV is None:
                self._AV = np.asarray(dom.A @ V)
            rows = self._region_rows(S, H, labels, [regions[i] for i in mov], ~inreg)
            step = SubspaceStep(S, H, w, gamma, dom.V, S.project(self._AV),
                                handles=H if handles is None else handles, rows=rows)
        step.builder, step.points, step.fixed = self, tuple(points), fixed
        step.psi = psi
        step.regions = [(int(r), np.flatnonzero(labels == r)) for r in regions]
        step.diagonal = rho / self.region_falloff if self.region_falloff else 1.0
        return step


    def _region_rows(self, S, H, labels, moving, point):
        """The hard constraints of a region subspace, compressed (``rows`` of
        :class:`solvers.subspace.SubspaceProblem`): a moving region's rows of ``B`` are its
        ``[1, x, y, z]`` (l_i × 4, ``X_i``) times four columns of the last block (every
        other function vanishes there), so ``B_{H_i} c = D_i`` for an affine ``D_i`` is
        ``Vᵀ E_i c = Σ⁻¹ Uᵀ D_i`` with ``X_i = U Σ Vᵀ`` (its rank: 3 for a planar region):
        at most four rows per region instead of l_i. Fixed regions have no rows (nothing
        that is not zero there); point handles keep theirs."""
        l = H.size
        gm = len(moving)
        off = int(S.offsets[-2]) if gm else 0   # the region block is the last one
        Qr, Qc, Qv, R = [], [], [], []
        p, d = 0, self.coords
        for j, r in enumerate(moving):
            rows = np.flatnonzero(labels == r)
            Xa = np.hstack([np.ones((rows.size, 1)), self._X[H[rows], :d]])
            U, sv, Vt = np.linalg.svd(Xa, full_matrices=False)
            rk = int(np.sum(sv > sv[0] * 1e-12))
            Qi = (U[:, :rk] / sv[:rk]).T                 # (rk, l_i)
            Qr.append(np.repeat(np.arange(p, p + rk), rows.size))
            Qc.append(np.tile(rows, rk))
            Qv.append(Qi.ravel())
            E = np.zeros((d + 1, S.k))
            E[np.arange(d + 1), off + j + gm * np.arange(d + 1)] = 1.0
            R.append(Vt[:rk] @ E)
            p += rk
        pr = np.flatnonzero(point)
        if pr.size:
            Qr.append(np.arange(p, p + pr.size))
            Qc.append(pr)
            Qv.append(np.ones(pr.size))
            R.append(S.rows(H[pr]))
            p += pr.size
        if not R:
            return sp.csr_matrix((0, l)), np.zeros((0, S.k))
        Q = sp.csr_matrix((np.concatenate(Qv), (np.concatenate(Qr), np.concatenate(Qc))),
                          shape=(p, l))
        return Q, np.vstack(R)


class SubspaceStep:
    """One handle set's subspace global step: ``step(b, C, U)`` → positions (n, 3), the
    editor's :class:`~arap_gle.methods.editor.GlobalStep` (``H`` rows of the iterate,
    ``handles`` their mesh ids, ``w``, ``name``)."""

    name = "subspace"
    #: (label, rows of ``H``) of the groups represented as regions (empty: none)
    regions = ()
    builder = None
    points = ()

    #: labels of the regions that are fixed (targets at rest: no functions, no rows)
    fixed = ()
    #: (n,) the vanishing weight of the regions (``None``: no region)
    psi = None
    #: functions added by :meth:`enrich` so far, and its calls
    enriched = 0
    rounds = 0
    #: the last :meth:`enrich`'s full-space shortfall ``rᵀ A⁺ r`` (``None``: none yet)
    gap = None

    def __init__(self, subspace, H, w, gamma, V, BtAV=None, handles=None, rows=None):
        self.subspace = subspace
        self.H, self.w, self.gamma = H, w, gamma
        self.handles = H if handles is None else handles
        self.V = np.asarray(V, dtype=np.float64)
        self.problem = SubspaceProblem(subspace, H, w, gamma, self.V, BtAx0=BtAV, rows=rows)
        self._checked = None
        #: a planar domain (rest z all 0): in-plane steps solve the x and y columns only
        self.flat = plane_coordinates(self.V) == 2
        self._plane = None

    def non_affine(self, C) -> list:
        """Labels of the regions whose targets ``C`` (l, 3) are not an affine image of their
        rest positions (least-squares fit residual above :data:`AFFINE_TOL` of the
        diagonal)."""
        out = []
        for label, rows in self.regions:
            X = self.V[self.H[rows]]
            Y = np.asarray(C, dtype=np.float64)[rows]
            Xa = np.hstack([np.ones((rows.size, 1)), X - X.mean(axis=0)])
            T = np.linalg.lstsq(Xa, Y - X, rcond=None)[0]
            if np.abs(Xa @ T - (Y - X)).max() > AFFINE_TOL * self.diagonal:
                out.append(label)
        return out

    def _check_targets(self, C):
        """A region with a non-affine target gets per-vertex columns (today's functions,
        for that group only): the step is rebuilt once, then meets it exactly."""
        key = np.asarray(C).tobytes()
        if not self.regions or key == self._checked:
            return
        bad = self.non_affine(C)
        moved = []
        if self.fixed:
            rest = at_rest(self.V, self.H, C, self.diagonal)
            moved = [lab for lab, rows in self.regions if lab in self.fixed and not rest[rows].all()]
        if bad or moved:
            # a fixed region that moves gets its four functions back (rebuilt without the
            # rest flags of the moved ones)
            rest = at_rest(self.V, self.H, C, self.diagonal)
            hf = self.builder.handle_functions
            if bad and "columns" not in hf:
                # the columns are what meets a non-affine group exactly: without them (a
                # kernel with a local basis, or handle_functions=()) the targets would be
                # missed while the energy converges
                self.builder.handle_functions = ("columns",) + tuple(hf)
            try:
                new = self.builder.step(self.H, self.w, self.gamma, handles=self.handles,
                                        points=tuple(self.points) + tuple(bad), rest=rest)
            finally:
                self.builder.handle_functions = hf
            self.subspace, self.problem = new.subspace, new.problem
            self.regions, self.points, self.fixed = new.regions, new.points, new.fixed
            self.psi = new.psi
        self._checked = key

    def enrich(self, b, U, advance=None, steps=1) -> int:
        """Add the full-space descent direction of the current iterate to the span.

        For fixed rotations the ARAP energy's full-space gradient at ``U`` is
        ``2 c_E (A U − b(R))``; the exact gradient kernel turns its free rows into the
        classic global step's correction ``z = A⁺ P (b − A U)`` (``P`` zeroes the handle
        rows; one Poisson solve, 3 right-hand sides), and ``ψ z`` (zero on the regions, so
        the hard constraints stay met by the region functions) is added as three new
        functions (with ``advance``, three more per further full-space step). The old span
        is kept, so the next global step's energy is at most the
        last one's (monotone), and whatever the span lacked for these rotations is what it
        gains. Returns the number of functions kept (directions already in the span are
        dropped).

        Parameters
        ----------
        b : (n, 3) the right-hand side ``b(R)`` of the current rotations (the domain's rows)
        U : (n, 3) the current iterate
        advance : callable, optional
            ``advance(U) → b(R(U))``, the local step's right-hand side at positions ``U``
            (n, 3); with ``steps > 1`` the round also takes the corrections of the next
            ``steps − 1`` full-space iterates ``U + ψ z`` (their rotations fitted anew), all
            added in one extension (one pass over the basis for ``3·steps`` functions).
        steps : int ≥ 1
        """
        self.rounds += 1
        Z, U = [], np.asarray(U, dtype=np.float64)
        for j in range(steps if advance is not None else 1):
            if j:
                U = U + Z[-1]
                b = advance(U)
            z, gap = self._correction(b, U)
            if not j:
                #: ``rᵀ A⁺ r`` summed over the coordinates: what a full-space global step
                #: from ``U`` would lower ``E / c_E`` by for these rotations (the span's
                #: shortfall, up to the weight ψ near the regions)
                self.gap = gap
            Z.append(z)
        z = np.hstack(Z)
        keep = np.linalg.norm(z, axis=0) > 0
        if not keep.any():
            return 0
        return self._extend(np.ascontiguousarray(z[:, keep]))

    def _correction(self, b, U):
        """``(ψ A⁺ P (b − A U), rᵀ A⁺ r)`` for the iterate ``U`` (n, 3) and ``b`` (n, 3)."""
        bld = self.builder
        r = np.asarray(b, dtype=np.float64) - np.asarray(bld.domain.A @ U)
        r[self.H] = 0.0
        r = bld.poisson.project_rhs(r)
        z = bld.poisson.solve(r, project=True)
        gap = float(np.sum(r * z))
        if self.psi is not None:
            z *= self.psi[:, None]
        return z, gap

    def _extend(self, z) -> int:
        """Extend the span by the columns ``z`` (n, m) (nested) and update the problem;
        the number of directions kept."""
        bld = self.builder
        S = self.subspace
        before = S.rank
        with single_threaded_blas():
            new = S.extend(z)
            prob = self.problem
            BtAV = np.vstack([prob.BtAx0, tall_tmatmul(z, bld._AV_full())])
            rows = prob.rows
            if rows is not None:
                Q, R = rows
                rows = (Q, np.hstack([R, Q @ z[self.H]]))
            self.problem = prob.extend(new, BtAV, rows=rows)
        self.subspace = new
        self.enriched += new.rank - before
        return new.rank - before

    @property
    def size(self) -> int:
        """Functions in the subspace after dropping dependent ones."""
        return self.subspace.rank

    def step(self, b, C, U=None) -> np.ndarray:
        """The minimiser over the subspace for ``b`` and ``C`` (``U`` plays no role)."""
        self._check_targets(C)
        if self.flat and not (np.any(b[:, 2]) or np.any(np.asarray(C)[:, 2])):
            return self._planar_positions(b, C)
        return self.problem.positions(b, C)

    def _planar_positions(self, b, C) -> np.ndarray:
        """An in-plane step of a planar domain (``b`` and ``C`` with z = 0, the rest's z = 0):
        the small system for the x and y columns only, z = 0 exactly. The problem shares
        the factorisation of :attr:`problem` (a shallow copy whose offset is ``V``'s x and
        y: the z column of the 3-D one is all zero)."""
        P = self.problem
        if self._plane is None or self._plane[0] is not P:
            import copy
            Q = copy.copy(P)
            Q.x0, Q.x0H, Q.BtAx0 = P.x0[:, :2], P.x0H[:, :2], P.BtAx0[:, :2]
            self._plane = (P, Q)
        U = np.zeros((b.shape[0], 3))
        U[:, :2] = self._plane[1].positions(b[:, :2], np.asarray(C, dtype=np.float64)[:, :2])
        return U
