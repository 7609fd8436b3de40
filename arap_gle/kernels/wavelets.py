"""GLE with a diffusion wavelet basis (paper §6–7; NOTES.md §1, §6).

The paper's recipe (§6, steps 1–5) with ``E`` the diffusion wavelet basis of
Coifman–Maggioni (:mod:`solvers.diffusion_wavelets`):

    R^n = W_1 ⊕ W_2 ⊕ … ⊕ W_m ⊕ V_m,        E = [W_1 | W_2 | … | W_m | V_m],

penalties per level ``μ_k = 1/j^α`` (or ``μ_k = 1/β^j``, β > 1) for a basis function
``e_k`` of level ``j`` (``V_m`` counts as level ``m``), and the kernel

    K = E diag(1/μ) Eᵀ                               (paper §6: "K = E M Eᵀ").

Three diffusion operators ``T`` (symmetric, spectrum in [0, 1]) are provided:

- ``"mesh"`` (the default; :mod:`arap_gle.kernels.heat`, issue 21): the heat operator
  ``exp(−t M^{-1/2} A M^{-1/2})`` in physical time, ``t`` and the level count ``m`` set by
  the surface's area (not by its smallest triangle), so that level ``j`` is the diffusion
  scale ``2^(j−1) t`` on every sampling of one surface; ``E = M^{-1/2} B`` is
  ``M``-orthonormal.
- ``"pointcloud"`` (:func:`pointcloud_operator`), the paper's: the vertices as a point
  cloud, Gaussian weights to the k nearest neighbours, symmetrically normalised and made
  lazy. The tree's basis ``B`` is orthonormal in the Euclidean inner product (the paper's
  ``M = I``), so ``E = B``; this is what breaks on non-uniform sampling (paper Fig. 3b).
- ``"mesh-linear"`` (:func:`mesh_operator`, NOTES.md §6; ``"mesh"`` before issue 21):
  ``T = I − τ M^{-1/2} A M^{-1/2}`` from the cotangent Laplacian ``A = −L`` and the Voronoi mass ``M``. The tree is built in the
  ``M^{1/2}``-scaled coordinates, and ``E = M^{-1/2} B`` is ``M``-orthonormal
  (``Eᵀ M E = I``), the framework of NOTES.md §1; but its levels are powers of a step
  ``τ = 1/λ_max`` that the smallest triangle sets, so they are not sampling independent.

The kernel is never formed: with ``w_j = 1/μ`` on level ``j`` and ``s = M^{-1/2}`` (``s = I``
for the point cloud), ``K[:, H] = s Σ_j w_j B_j (B_j[H])ᵀ s_H`` level by level.
"""
from __future__ import annotations

import time

import numpy as np
from solvers.dense import tall_matmul
from solvers.diffusion_wavelets_sparse import BASIS_MAX_N

from ..cache import disk_load, disk_lock, disk_save, memo
from ..progress import note, progress_bar
from ..memory import budget_bytes, check_memory
from .diffusion import mesh_operator, pointcloud_operator
from .heat import (heat_cutoffs, heat_linear_operator, heat_resolution, heat_schedule,
                   heat_thresholds, local_resolution, resolved_levels)
from .protocol import Kernel
from .roi import roi_kernel

__all__ = ["level_weights", "check_penalty", "WaveletKernel", "OPERATORS", "MESH_OPERATORS",
           "CONSTRUCTIONS", "resolve_construction"]

OPERATORS = ("mesh", "mesh-linear", "pointcloud")
#: the operators of the M-orthonormal (mesh-native) wavelets
MESH_OPERATORS = ("mesh", "mesh-linear")
#: ``"dense"``: :mod:`solvers.diffusion_wavelets` (exact, O(n³)); ``"sparse"``:
#: :mod:`solvers.diffusion_wavelets_sparse` (same levels, kernels as a matrix function of T,
#: O(n) memory); ``"auto"``: dense up to :data:`AUTO_DENSE_MAX_N` vertices, sparse above
CONSTRUCTIONS = ("auto", "dense", "sparse")
AUTO_DENSE_MAX_N = 3000


def resolve_construction(construction, n: int) -> str:
    """``"dense"`` or ``"sparse"`` for ``construction`` in :data:`CONSTRUCTIONS` on n vertices."""
    if construction not in CONSTRUCTIONS:
        raise ValueError(f"unknown wavelet construction {construction!r}; expected one of "
                         f"{', '.join(map(repr, CONSTRUCTIONS))}")
    if construction == "auto":
        return "dense" if n <= AUTO_DENSE_MAX_N else "sparse"
    return construction

#: bump when the construction or the operators change, so that old disk caches are not read
_CACHE_VERSION = 3


# --------------------------------------------------------------------------------------
# penalties
# --------------------------------------------------------------------------------------
def check_penalty(penalty):
    """``(kind, value)`` of a wavelet penalty ``("alpha", α >= 0)`` or ``("beta", β > 1)``."""
    if not (isinstance(penalty, (tuple, list)) and len(penalty) == 2 and isinstance(penalty[0], str)):
        raise ValueError(f"wavelet penalty must be ('alpha', a) or ('beta', b), got {penalty!r}")
    kind, value = penalty[0], float(penalty[1])
    if kind == "alpha":
        if not (np.isfinite(value) and value >= 0):
            raise ValueError(f"alpha must be a number >= 0, got {penalty[1]!r}")
    elif kind == "beta":
        if not (np.isfinite(value) and value > 1):
            raise ValueError(f"beta must be a number > 1, got {penalty[1]!r}")
    else:
        raise ValueError(f"unknown wavelet penalty {kind!r}; expected 'alpha' (mu = 1/j^alpha) "
                         "or 'beta' (mu = 1/beta^j)")
    return (kind, value)


def level_weights(n_levels: int, penalty) -> np.ndarray:
    """Kernel weights ``1/μ`` per level (paper §6): ``j^α`` or ``β^j`` for ``j = 1..m``,
    then ``V_m`` with level ``m``'s weight; ``m + 1`` entries.

    >>> level_weights(3, ("alpha", 2)).tolist()
    [1.0, 4.0, 9.0, 9.0]
    """
    kind, value = check_penalty(penalty)
    j = np.arange(1, n_levels + 1, dtype=np.float64)
    w = j**value if kind == "alpha" else value**j
    return np.append(w, w[-1] if n_levels else 1.0)


# --------------------------------------------------------------------------------------
# the kernel
# --------------------------------------------------------------------------------------
def _build_tree(mesh, operator, params, precision, levels, progress, construction="dense"):
    """The wavelet tree for ``mesh`` (memory cache, then disk cache, then build)."""
    from solvers import diffusion_wavelets as dw
    from solvers import diffusion_wavelets_sparse as dws

    key = {"version": _CACHE_VERSION, "mesh": mesh.content_hash, "operator": operator,
           "params": params, "precision": float(precision), "levels": levels, "localize": True,
           "construction": construction}
    tree_cls = dws.SparseWaveletTree if construction == "sparse" else dw.WaveletTree
    if construction == "dense":
        # the dense operator, its eigenvectors and the basis: three n × n arrays
        check_memory(24.0 * mesh.n * mesh.n,
                     f"the dense diffusion wavelet tree of {mesh.n} vertices (n × n)",
                     "use construction = \"sparse\" (O(n) memory), or a region of interest")

    label = f"wavelets ({operator}, n = {mesh.n})"

    def load():
        d = disk_load("wavelets", key)
        if d is not None:
            try:
                tree = tree_cls.from_dict(d)
                if tree.n == mesh.n:
                    note(f"{label}: loaded from the disk cache, {tree.n_levels} levels", progress)
                    return tree
            except (KeyError, ValueError):
                pass
        return None

    def make():
        tree = load()
        if tree is not None:
            return tree
        # under the cache's lock: concurrent processes (sweep workers) build the tree once
        with disk_lock("wavelets", key):
            tree = load()  # built by another process while this one waited
            return tree if tree is not None else build_tree()

    def build_tree():
        t0 = time.perf_counter()
        extra = {}
        if operator == "mesh":
            T, tau = heat_linear_operator(mesh)
            extra["thresholds"] = heat_thresholds(
                heat_cutoffs(params["time"], params["levels"], precision,
                             resolution=params.get("resolution", heat_resolution(mesh))), tau)
        elif operator == "mesh-linear":
            T = mesh_operator(mesh, tau=params["tau"])
        else:
            T = pointcloud_operator(mesh.V, k=params["k"], sigma=params["sigma"])
        build = dws.diffusion_wavelets_sparse if construction == "sparse" else dw.diffusion_wavelets
        with progress_bar(None, f"building {label}, {construction} construction", enabled=progress,
                          unit="levels") as bar:
            def report(level, dim):
                bar.set_postfix_str(f"dim V_{level} = {dim}")
                bar.update(1)
            tree = build(T, precision=precision, max_levels=levels, progress=report, **extra)
        disk_save("wavelets", key, tree.to_dict())
        note(f"{label}: {tree.n_levels} levels, dims {tree.level_dims()}, "
             f"{time.perf_counter() - t0:.1f} s (saved to the disk cache)", progress)
        return tree

    mkey = ("wavelet_tree", operator, tuple(sorted((k, v) for k, v in params.items())),
            float(precision), levels, construction)
    return memo(mesh, mkey, make)


def _check_heat_levels(tree, mesh, time, m, explicit):
    """Refuse a time scale or a level count the surface cannot honour (given by the user;
    the defaults always can on genus-0 surfaces, :mod:`arap_gle.kernels.heat`)."""
    vd = tree.scaling_dims()          # dim V_0 .. V_m
    n_null = int(np.asarray(mesh.null_space).shape[1])
    coarse = time * 2.0 ** (m - 1)
    if m >= 2 and vd[m - 1] <= n_null and explicit:
        last = next(j for j in range(m + 1) if vd[j] <= n_null)
        raise ValueError(
            f"wavelet levels = {m} with diffusion time {time:.4g}: the coarsest scale "
            f"2^(m-1) t = {coarse:.4g} is coarser than the surface (level {last} already keeps "
            f"only the {n_null} constant function(s), levels {last + 1}..{m} would be empty); "
            f"use levels <= {max(last, 1)} or a smaller time")
    if m == 1 and vd[1] <= n_null and explicit:
        raise ValueError(
            f"diffusion time {time:.4g} is coarser than the surface: level 1 already keeps "
            f"only the {n_null} constant function(s); use a smaller time")
    if vd[m] >= mesh.n and explicit:
        raise ValueError(
            f"diffusion time {time:.4g} with levels = {m}: even the coarsest scale 2^(m-1) t = "
            f"{coarse:.4g} is finer than this mesh of {mesh.n} vertices resolves (every level "
            f"is empty); use a larger time or more levels")


class WaveletKernel(Kernel):
    """GLE kernel of a diffusion wavelet basis (paper §6): ``K = E diag(1/μ) Eᵀ``.

    ``E`` is the tree's basis ``B`` (``operator="pointcloud"``, Euclidean-orthonormal, the
    paper's choice) or ``M^{-1/2} B`` (``operator="mesh"`` or ``"mesh-linear"``,
    ``M``-orthonormal), and a basis
    function of level ``j`` (``V_m`` counts as level ``m``) has penalty

        μ = 1 / j^α      (penalty=("alpha", α), α ≥ 0)   or   μ = 1 / β^j   (("beta", β), β > 1),

    so large α or β prefer the coarse, smooth levels. All ``μ > 0``: the null space is
    empty and GLE solves the plain system ``(γW + K_HH) a = D``, ``f = K[:, H] a``. With
    α = 0 the kernel is ``E Eᵀ``: the identity for the point cloud, ``M^{-1}`` for the mesh
    operator, and an edit moves only the handles.

    Kernel products go through the tree's level structure,
    ``K[:, H] = s Σ_j w_j B_j B_j[H]ᵀ s_H`` with ``w_j = 1/μ_j`` and ``s = M^{-1/2}`` (or
    ``I``): O(n·n·l) for columns, O(n·n·k) for ``apply(H, a)`` with ``a`` of k columns,
    O(n·l²) for the block. No n×n kernel is formed (the tree itself stores the dense n×n
    basis: O(n²) memory, O(n³) to build; see :mod:`solvers.diffusion_wavelets`). With
    ``construction="sparse"`` nothing n×n is stored: the products go through the sparse
    tree (``degree`` sparse products with the operator per call, plus O(n·r) for its ~200
    exact coarse eigenvectors; :mod:`solvers.diffusion_wavelets_sparse`).

    The tree is cached in memory per mesh and on disk (``$ARAP_GLE_CACHE``, key: the
    mesh's content hash, the operator and its parameters, ``precision``, ``levels``);
    :meth:`with_penalty` reuses it.

    Parameters
    ----------
    mesh : Mesh
    operator : {"mesh", "mesh-linear", "pointcloud"}
        ``"mesh"``: the heat operator in physical time (:mod:`arap_gle.kernels.heat`),
        the levels finer than the mesh's resolved band merged, per vertex where the mesh
        is finer than its average (:attr:`resolved`; ``K = s Σ_j w_j D_j B_j B_jᵀ D_j s``);
        ``"mesh-linear"``: ``I − τ M^{-1/2} A M^{-1/2}``; ``"pointcloud"``: the paper's.
    levels : int, optional
        ``"mesh"``: the number of levels ``m`` (default 18, :func:`heat_schedule`; a level
        can be empty). Others: maximum number of levels of the construction (paper: 12);
        ``None`` builds until ``V_m`` holds one function per connected component.
    penalty : ("alpha", α) or ("beta", β)
    precision : float
        ε of the construction (``solvers.diffusion_wavelets``).
    progress : bool
        Print the construction's progress to stderr.
    construction : {"auto", "dense", "sparse"}
        ``"dense"``: the exact construction (one dense ``eigh``; O(n²) memory, O(n³) time);
        ``"sparse"``: :func:`solvers.diffusion_wavelets_sparse.diffusion_wavelets_sparse`,
        the same levels (sparse inertia) with kernel products as a matrix function of the
        operator (exact on the coarse levels, a degree-300 Chebyshev series on the bulk:
        eigenvalues within ~1e-3 of a level threshold get intermediate weights), O(n)
        memory, and :meth:`basis` only for small n; ``"auto"`` (default): dense up to
        3000 vertices, sparse above. Part of the cache key.
    k, sigma : point-cloud operator parameters (:func:`pointcloud_operator`).
    time : float, optional
        ``"mesh"`` only: the finest diffusion time ``t`` (length²; level ``j`` is the
        scale ``2^(j−1) t``); default from the surface's area and ``levels``
        (:func:`arap_gle.kernels.heat.heat_schedule`). A ``time`` / ``levels`` that the
        surface cannot honour (coarsest scale coarser than the surface, or finer than the
        mesh resolves) is refused with a ``ValueError``.
    tau : ``"mesh-linear"`` operator step (:func:`mesh_operator`).
    roi : ROI, optional
        A region of interest (:class:`~arap_gle.mesh.roi.ROI`): the wavelets of the ROI,
        zero outside it, returned as a :class:`~arap_gle.kernels.roi.RoiKernel` on the
        mesh's ids. Both operators are restricted to the ROI: the mesh operator is built
        from ``A_RR`` and ``M_RR`` (Dirichlet boundary: ``T = I − τ M_RR^{-1/2} A_RR
        M_RR^{-1/2}``, spectrum below 1 on every component that touches a fixed vertex),
        the point-cloud operator from the ROI's vertices alone.

    Examples
    --------
    >>> import numpy as np, arap_gle
    >>> from arap_gle import WaveletKernel
    >>> mesh = arap_gle.shapes.icosphere(2)
    >>> K = WaveletKernel(mesh, "pointcloud", penalty=("alpha", 0), progress=False)
    >>> bool(np.allclose(K.columns([0, 5]), np.eye(mesh.n)[:, [0, 5]]))
    True
    """

    def __new__(cls, mesh=None, *args, roi=None, **kwargs):
        k = roi_kernel(cls, mesh, roi, args, kwargs)
        return k if k is not None else super().__new__(cls)

    def __init__(self, mesh, operator="mesh", levels=None, penalty=("alpha", 4.0), precision=1e-6,
                 progress=True, *, k=10, sigma=None, tau=None, time=None, construction="auto",
                 _tree=None, roi=None):
        if operator not in OPERATORS:
            raise ValueError(f"unknown wavelet operator {operator!r}; expected one of "
                             f"{', '.join(map(repr, OPERATORS))}")
        if tau is not None and operator != "mesh-linear":
            raise ValueError(f"tau is the step of operator='mesh-linear', not of {operator!r} "
                             "(the 'mesh' operator takes a diffusion time: time=...)")
        if time is not None and operator != "mesh":
            raise ValueError(f"time is the diffusion time of operator='mesh', not of {operator!r}")
        if levels is not None:
            if isinstance(levels, bool) or int(levels) != levels or levels < 1:
                raise ValueError(f"levels must be a whole number >= 1 (or None), got {levels!r}")
            levels = int(levels)
        precision = float(precision)
        if not 0.0 < precision < 1.0:
            raise ValueError(f"precision must lie in (0, 1), got {precision!r}")
        self.penalty = check_penalty(penalty)
        self.construction = resolve_construction(construction, mesh.n)
        self.mesh, self.n = mesh, mesh.n
        self.operator, self.levels, self.precision = operator, levels, precision
        build_params, build_levels = None, levels
        if operator == "mesh":
            self.params = {"time": None if time is None else float(time)}
            #: the finest diffusion time t and the level count m (heat operator)
            self.time, m = heat_schedule(mesh, time, levels, precision)
            # the tree merges the levels finer than the finest local resolved band; the
            # kernel's per-vertex weights merge the rest where the mesh is coarser (heat.py)
            res = local_resolution(mesh)
            build_params, build_levels = {"time": self.time, "levels": m,
                                          "resolution": float(res.max())}, None
        elif operator == "mesh-linear":
            self.params = {"tau": None if tau is None else float(tau)}
        else:
            self.params = {"k": int(k), "sigma": None if sigma is None else float(sigma)}
        self.tree = _tree if _tree is not None else _build_tree(
            mesh, operator, build_params or self.params, precision, build_levels, progress,
            self.construction)
        if operator == "mesh" and _tree is None:
            _check_heat_levels(self.tree, mesh, self.time, m,
                               explicit=time is not None or levels is not None)
        if self.tree.n != mesh.n:
            raise ValueError(f"wavelet tree has {self.tree.n} functions, mesh has {mesh.n} vertices")
        self.n_levels = self.tree.n_levels
        #: (m + 1,) kernel weights 1/μ of W_1 .. W_m, V_m
        self.weights = level_weights(self.n_levels, self.penalty)
        #: (n,) diagonal of the scaling s (M^{-1/2}, or ones)
        self.scale = 1.0 / np.sqrt(mesh.mass) if operator in MESH_OPERATORS else np.ones(mesh.n)
        dims = np.asarray(self.tree.level_dims())
        #: a sparse tree has no stored blocks: its kernel products go through the tree
        self._sparse = bool(getattr(self.tree, "sparse", False))
        self._last = None  # (H, K[:, H]) of a sparse tree
        self._blocks = [] if self._sparse else [(self.tree.block(b), self.weights[b])
                                                 for b in range(dims.size) if dims[b]]
        #: (n,) the level ``j_r(x)`` holding each vertex's resolved band when it is not one
        #: level everywhere (``None``: one level, the plain merge; :mod:`.heat`)
        self.resolved = None
        self._d = [None] * len(self._blocks)
        if operator == "mesh":
            jr = resolved_levels(heat_cutoffs(self.time, self.n_levels, precision), res)
            if jr.min() != jr.max():
                self.resolved = jr
                lev = [min(b + 1, self.n_levels) for b in range(dims.size) if dims[b]]
                self._d = [self._vertex_factor(j) for j in lev]

    # ------------------------------------------------- the per-vertex resolved band
    def _vertex_factor(self, j):
        """(n,) ``√(w_{max(j, j_r(x))} / w_j)`` of level ``j`` (``None`` where it is 1 at
        every vertex): the per-vertex merge of :mod:`arap_gle.kernels.heat`."""
        w = self.weights[:self.n_levels]
        d = np.sqrt(w[np.maximum(j, self.resolved) - 1] / w[j - 1])
        return None if np.all(d == 1.0) else d

    def _pair_weights(self, r, q) -> np.ndarray:
        """(m + 1,) level weights ``√(w_{max(j, r)} w_{max(j, q)})`` between the vertices of
        resolved level ``r`` and those of ``q``."""
        m = self.n_levels
        w = self.weights[:m]
        j = np.minimum(np.arange(1, m + 2), m)
        return np.sqrt(w[np.maximum(j, r) - 1] * w[np.maximum(j, q) - 1])

    def _classes(self):
        return [(int(r), np.flatnonzero(self.resolved == r)) for r in np.unique(self.resolved)]

    def _vertex_columns(self, H) -> np.ndarray:
        """``Σ_j w_j D_j B_j B_j[H]ᵀ D_j[H]`` (before the scaling ``s``): per pair of resolved
        levels of a row and a handle one tree product with the pair's weights."""
        C = np.empty((self.n, H.size))
        jH = self.resolved[H]
        for q in np.unique(jH):
            cols = np.flatnonzero(jH == q)
            for r, rows in self._classes():
                C[np.ix_(rows, cols)] = self.tree.kernel_columns(self._pair_weights(r, q), H[cols])[rows]
        return C

    def _vertex_apply_full(self, Y) -> np.ndarray:
        """``Σ_j w_j D_j B_j B_jᵀ D_j Y`` (before the scaling) by pairs of resolved levels."""
        out = np.zeros_like(Y)
        classes = self._classes()
        for q, cols in classes:
            Yq = np.zeros_like(Y)
            Yq[cols] = Y[cols]
            for r, rows in classes:
                out[rows] += self.tree.apply_kernel(self._pair_weights(r, q), Yq)[rows]
        return out

    # ---------------------------------------------------------------- structure
    def with_penalty(self, penalty):
        """The same tree (no construction, no disk access) with other penalties."""
        return WaveletKernel(self.mesh, self.operator, self.levels, penalty, self.precision,
                             progress=False, construction=self.construction, _tree=self.tree,
                             **self.params)

    @property
    def null_space(self):
        """Empty (n, 0): every μ > 0."""
        return np.zeros((self.n, 0))

    def level_of_columns(self) -> np.ndarray:
        """(n,) level ``j`` of every column of :meth:`basis` (``V_m`` → ``m``)."""
        return self.tree.levels()

    @property
    def mu(self) -> np.ndarray:
        """(n,) penalty of every column of :meth:`basis`."""
        return 1.0 / np.repeat(self.weights, self.tree.level_dims())

    def basis(self) -> np.ndarray:
        """The dense (n, n) basis ``E`` (``M^{-1/2} B`` or ``B``); for tests and plots."""
        return self.scale[:, None] * self.tree.basis()

    #: protocol capability: the level penalties make the correction step minimise no energy
    truncated = True

    @property
    def has_basis(self) -> bool:
        """Protocol capability: the basis functions can be handed over, which needs the dense
        n × n basis (within the memory budget; a sparse tree forms it only up to
        :data:`solvers.diffusion_wavelets_sparse.BASIS_MAX_N` vertices)."""
        return 8.0 * self.n * self.n <= budget_bytes() and (not self._sparse or self.n <= BASIS_MAX_N)
    #: basis functions :meth:`basis_functions` hands over by default
    default_rank = 300

    def basis_functions(self, rank=None) -> np.ndarray:
        """(n, r) the ``rank`` basis functions of smallest penalty (default
        :attr:`default_rank`; the coarsest levels, whose span is that of the top
        eigenvectors of the diffusion operator), for the editor's subspace step. Needs the
        dense n × n basis (checked against the memory budget)."""
        r = min(self.n, int(rank or self.default_rank))
        check_memory(8.0 * self.n * self.n, f"the dense wavelet basis of {self.n} vertices "
                     "(n × n) for the subspace step", "use a spectral kernel for the subspace step")
        order = np.argsort(np.asarray(self.mu), kind="stable")[:r]
        return np.ascontiguousarray(self.basis()[:, order])

    # ---------------------------------------------------------------- protocol
    def columns(self, H) -> np.ndarray:
        """``K[:, H] = s Σ_j w_j B_j B_j[H]ᵀ s_H`` (``tree.kernel_columns``).

        A sparse tree evaluates a whole series per call, so its last columns are kept:
        ``block(H)``, ``columns(H)`` and ``apply(H, ·)`` of one handle set cost one
        evaluation together."""
        H = np.asarray(H, dtype=np.int64).ravel()
        if self._sparse and self._last is not None and np.array_equal(self._last[0], H):
            return self._last[1]
        C = self.tree.kernel_columns(self.weights, H) if self.resolved is None else \
            self._vertex_columns(H)
        C = self.scale[:, None] * C * self.scale[H][None, :]
        if self._sparse:
            C.flags.writeable = False
            self._last = (H.copy(), C)
        return C

    def block(self, H) -> np.ndarray:
        """``K[H, H] = s_H (Σ_j w_j B_j[H] B_j[H]ᵀ) s_H``, O(n·l²)."""
        H = np.asarray(H, dtype=np.int64).ravel()
        if self._sparse:
            out = self.columns(H)[H]
            return 0.5 * (out + out.T)
        out = np.zeros((H.size, H.size))
        for (Bk, w), d in zip(self._blocks, self._d):
            BH = Bk[H] if d is None else d[H][:, None] * Bk[H]
            out += w * (BH @ BH.T)
        sH = self.scale[H]
        out = sH[:, None] * out * sH[None, :]
        return 0.5 * (out + out.T)

    def apply(self, H, a) -> np.ndarray:
        """``K[:, H] a = s Σ_j w_j B_j (B_j[H]ᵀ (s_H a))`` without forming the columns."""
        H = np.asarray(H, dtype=np.int64).ravel()
        a = np.asarray(a, dtype=np.float64)
        vec = a.ndim == 1
        a2 = (a[:, None] if vec else a) * self.scale[H][:, None]
        if self._sparse:
            if self._last is not None and np.array_equal(self._last[0], H):
                out = tall_matmul(self._last[1], a[:, None] if vec else a)  # kept K[:, H]
            elif self.resolved is not None:
                out = tall_matmul(self.columns(H), a[:, None] if vec else a)
            else:
                out = self.tree.apply_columns(self.weights, H, a2) * self.scale[:, None]
            return out[:, 0] if vec else out
        out = np.zeros((self.n, a2.shape[1]))
        for (Bk, w), d in zip(self._blocks, self._d):
            if d is None:
                out += Bk @ (w * (Bk[H].T @ a2))
            else:
                out += d[:, None] * (Bk @ (w * ((d[H][:, None] * Bk[H]).T @ a2)))
        out *= self.scale[:, None]
        return out[:, 0] if vec else out

    def block_factor(self, H) -> np.ndarray:
        """``B`` (l × n) with ``K[H, H] = B Bᵀ``: ``s_H [√w_1 B_1[H] | … | √w_m B_m[H]]``
        (dense tree; ``None`` for a sparse one, which has no explicit basis; see
        :meth:`arap_gle.kernels.BasisKernel.block_factor`)."""
        if self._sparse:
            return None
        H = np.asarray(H, dtype=np.int64).ravel()
        B = np.hstack([np.sqrt(w) * (Bk[H] if d is None else d[H][:, None] * Bk[H])
                       for (Bk, w), d in zip(self._blocks, self._d)])
        return self.scale[H][:, None] * B

    def apply_factor(self, y) -> np.ndarray:
        """``s Σ_j √w_j B_j y_j`` for coefficients ``y`` (n × k) of :meth:`block_factor`."""
        y = np.asarray(y, dtype=np.float64)
        out = np.zeros((self.n, y.shape[1]))
        off = 0
        for (Bk, w), f in zip(self._blocks, self._d):
            d = Bk.shape[1]
            part = Bk @ (np.sqrt(w) * y[off:off + d])
            out += part if f is None else f[:, None] * part
            off += d
        return self.scale[:, None] * out

    def apply_full(self, Y) -> np.ndarray:
        """``K Y`` for any (n, k) ``Y`` (``tree.apply_kernel``)."""
        Y = np.asarray(Y, dtype=np.float64)
        s = self.scale if Y.ndim == 1 else self.scale[:, None]
        if self.resolved is not None:
            sY = s * Y
            out = self._vertex_apply_full(sY[:, None] if Y.ndim == 1 else sY)
            return s * (out[:, 0] if Y.ndim == 1 else out)
        return s * self.tree.apply_kernel(self.weights, s * Y)

    def __repr__(self):
        return (f"WaveletKernel(n={self.n}, operator={self.operator!r}, levels={self.n_levels}, "
                f"penalty={self.penalty}, dims={self.tree.level_dims()}, "
                f"construction={self.construction!r})")


