"""Localised multi-scale heat functions at any mesh size (issue 21 step 4; NOTES.md §6).

The heat wavelets of :mod:`arap_gle.kernels.heat` are levels of the heat operator
``H_s = exp(−s S)``, ``S = M^{-1/2} A M^{-1/2}``, at the scales ``s_j = 2^(j−1) t``. Above a
few thousand vertices their localised orthonormal basis cannot be formed (the dense
construction's Gram–Schmidt is n × n), so this module builds, for a handle set, a
**frame** of localised functions of the same levels:

    φ_{j,c} = M^{-1/2} exp(−s_j S) e_c / ‖exp(−s_j S) e_c‖         (‖φ_{j,c}‖_M = 1),

the level's heat filter (``exp(−s_j λ)``: ε-band-limited to ``λ < Λ_j``, the frequencies of
``V_j``) applied to a point source at the centre ``c``. Per level the centres are a
farthest-point sample of the neighbourhood of each handle group with spacing
:data:`LOCAL_SPACING` × the level's diffusion length ``ℓ_j = √(2 s_j)`` (the heat kernel
decays like ``exp(−d²/(4 s_j)) = exp(−d²/(2ℓ_j²))``); the finest resolved level also has a
centre at every handle vertex, so that hard handles are met in the span (the heat kernel
matrix at the handles is positive definite).

Which levels: from the finest level the mesh resolves (``ℓ_j`` at least the mean edge length
``h``) up to the coarsest whose ``ℓ_j`` is at most :data:`LOCAL_REACH` × the group's radius
(its vertices' largest distance from their centroid), at least the finest: a group of one
vertex gets one function, a cap of radius ρ gets the scales below ρ/2. No level coarser than
the handles' own extent is taken, so an edit made with the frame stays within a few radii of
its handles with no region of interest chosen (the multi-scale answer to the paper's
"butterfly effect"); the global levels (scales of the surface) are what a global basis
(the eigenbasis) adds, and what spreads an edit. Measured choices: ``docs/wavelets.md``.

How they are computed: ``exp(−s S) Y`` by its Chebyshev series on ``[0, L]`` (``L`` a
Gershgorin bound of the largest eigenvalue of the patch's ``S``), whose coefficients are
known in closed form, ``exp(−β(u+1)) = e^{−β}(I_0(β) + 2 Σ_k (−1)^k I_k(β) T_k(u))``,
``β = sL/2`` (scaled Bessel functions, truncated below :data:`CHEB_TOL`; degree ≈
``√(2β ln(1/tol))``); three-term recurrence, sparse products only, memory O(|patch|·r). A level
is evaluated on the *patch* of vertices within ``R_j = √(4 s_j ln(1/tol_s))`` (plus one edge)
of its centres, with the Dirichlet condition outside: the heat kernel there is below
``tol_s`` of its peak, so the truncation changes the functions by less than what
:data:`SUPPORT_TOL` removes. Each function is then truncated to its support
(``|z| >= SUPPORT_TOL · max|z|`` in the symmetric coordinates ``z = M^{1/2} φ``) and
M-normalised.

The frame is not orthogonalised (an M-orthonormalisation would spread the functions over
each other's supports): :meth:`LocalFrame.frame_bounds` reports the Riesz bounds
``(a, b)``, the extreme eigenvalues of the Gram matrix ``Φᵀ M Φ``, so that
``a ‖c‖² <= ‖Φ c‖²_M <= b ‖c‖²``; the subspace step drops dependent directions itself.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree
from scipy.special import ive

from ..memory import check_memory
from .heat import heat_schedule
from .protocol import Kernel

__all__ = ["LOCAL_SPACING", "LOCAL_REACH", "SUPPORT_TOL", "CHEB_TOL", "FRAME_PRUNE", "heat_series",
           "apply_heat", "LocalFrame", "LocalHeatFrame", "LocalWaveletKernel"]

#: centre spacing per level, in units of the level's diffusion length ℓ_j = √(2 s_j)
LOCAL_SPACING = 2.0
#: coarsest level of a handle group: ℓ_j <= LOCAL_REACH × the group's radius
LOCAL_REACH = 0.5
#: handle groups of fewer vertices get a finest-level centre at each of them
POINT_GROUP = 32
#: a function is truncated to the vertices where |φ| >= SUPPORT_TOL · max |φ|
SUPPORT_TOL = 1e-6
#: the Chebyshev series of exp(−s λ) is cut where its coefficients fall below this
CHEB_TOL = 1e-13
#: :meth:`LocalFrame.independent`'s default: drop a function within √FRAME_PRUNE (M-norm)
#: of the kept span (GLE's frame prunes only when asked: ``LocalWaveletKernel(prune=...)``)
FRAME_PRUNE = 1e-2


def heat_series(s: float, L: float, tol: float = CHEB_TOL) -> np.ndarray:
    """Chebyshev coefficients of ``exp(−s x)`` on ``x ∈ [0, L]`` (in ``u = 2x/L − 1``):
    ``c_0 = e^{−β} I_0(β)``, ``c_k = 2 (−1)^k e^{−β} I_k(β)``, ``β = sL/2``, cut after the
    last ``|c_k| >= tol``.

    >>> c = heat_series(2.0, 1.0)
    >>> x = 0.3; u = 2 * x - 1
    >>> bool(abs(np.polynomial.chebyshev.chebval(u, c) - np.exp(-2 * x)) < 1e-13)
    True
    """
    beta = 0.5 * float(s) * float(L)
    kmax = int(20 + 4 * math.sqrt(beta * math.log(1.0 / tol) + 1.0))
    k = np.arange(kmax + 1)
    c = 2.0 * ive(k, beta) * np.where(k % 2, -1.0, 1.0)
    c[0] *= 0.5
    big = np.flatnonzero(np.abs(c) >= tol)
    return c[: (big[-1] + 1 if big.size else 1)]


def apply_heat(S, Y, s: float, L: float, tol: float = CHEB_TOL) -> np.ndarray:
    """``exp(−s S) Y`` for a sparse symmetric ``S`` with spectrum in ``[0, L]`` and (p, r)
    ``Y``: the Chebyshev series of :func:`heat_series`, ``len(c) − 1`` sparse products."""
    c = heat_series(s, L, tol)
    a = 2.0 / float(L)
    out = c[0] * Y
    if c.size == 1:
        return out
    Y0 = Y
    Y1 = a * (S @ Y) - Y
    out = out + c[1] * Y1
    for k in range(2, c.size):
        Y2 = 2.0 * (a * (S @ Y1) - Y1) - Y0
        out += c[k] * Y2
        Y0, Y1 = Y1, Y2
    return out


def _farthest_points(X, seeds, spacing):
    """Indices into ``X`` (p, 3): ``seeds`` then farthest-point samples until every point
    lies within ``spacing`` of a chosen one (Euclidean)."""
    p = X.shape[0]
    chosen = list(np.asarray(seeds, dtype=np.int64))
    if not chosen:
        chosen = [0]
    d = cKDTree(X[chosen]).query(X)[0] if len(chosen) > 1 else np.linalg.norm(X - X[chosen[0]], axis=1)
    while p:
        i = int(np.argmax(d))
        if d[i] < spacing:
            break
        chosen.append(i)
        d = np.minimum(d, np.linalg.norm(X - X[i], axis=1))
    return np.unique(np.asarray(chosen, dtype=np.int64))


@dataclass
class LocalFrame:
    """The localised functions of one handle set.

    Attributes
    ----------
    Phi : (n, r) the functions (M-norm 1, zero outside their supports): a dense array, or a
        ``scipy.sparse.csc_matrix`` (``frame(..., sparse=True)``, GLE's frame)
    level : (r,) level ``j`` of every function (scale ``2^(j−1) t``)
    centre : (r,) the vertex of its point source
    support : (r,) number of vertices where it is nonzero
    radius : (r,) largest distance from its centre to a vertex of its support
    scales : (m,) ``s_j`` of every level
    mass : (n,) the Voronoi mass (for the Gram matrix)
    """

    Phi: np.ndarray
    level: np.ndarray
    centre: np.ndarray
    support: np.ndarray
    radius: np.ndarray
    scales: np.ndarray
    mass: np.ndarray
    degrees: dict = field(default_factory=dict)

    @property
    def r(self) -> int:
        return int(self.Phi.shape[1])

    def gram(self) -> np.ndarray:
        """(r, r) ``Φᵀ M Φ`` (unit diagonal)."""
        if sp.issparse(self.Phi):
            G = (self.Phi.T @ (sp.diags(self.mass) @ self.Phi)).toarray()
        else:
            G = self.Phi.T @ (self.mass[:, None] * self.Phi)
        return 0.5 * (G + G.T)

    def frame_bounds(self):
        """``(a, b)``: the extreme eigenvalues of :meth:`gram`, the Riesz bounds
        ``a ‖c‖² <= ‖Φc‖²_M <= b ‖c‖²`` (``a`` > 0: the functions are independent)."""
        ev = np.linalg.eigvalsh(self.gram())
        return float(ev[0]), float(ev[-1])

    def subset(self, keep) -> "LocalFrame":
        """The frame of the functions ``keep`` (indices, in that order)."""
        keep = np.asarray(keep, dtype=np.int64)
        return LocalFrame(self.Phi[:, keep], self.level[keep], self.centre[keep],
                          self.support[keep], self.radius[keep], self.scales, self.mass,
                          self.degrees)

    def independent(self, tol: float = FRAME_PRUNE, first=None) -> np.ndarray:
        """Indices of an independent subset by pivoted Cholesky of the Gram matrix
        ``G = Φᵀ M Φ``: the functions ``first`` (kept whatever their residual, in order),
        then greedily the function farthest (in ``‖·‖_M``) from the span of those kept while
        its squared distance is at least ``tol`` (LAPACK ``dpstrf`` on the Schur complement).
        A dropped function lies within ``√tol`` of the kept span.

        >>> import arap_gle
        >>> fb = LocalHeatFrame(arap_gle.shapes.icosphere(3))
        >>> fr = fb.frame([0])
        >>> dup = fr.subset([0, 0])                      # one function twice
        >>> dup.independent().tolist()
        [0]
        """
        import scipy.linalg as sla
        from scipy.linalg.lapack import dpstrf

        G = self.gram()
        r = G.shape[0]
        first = np.zeros(0, np.int64) if first is None else np.asarray(first, dtype=np.int64)
        rest = np.setdiff1d(np.arange(r), first)
        if rest.size == 0:
            return first
        S = G[np.ix_(rest, rest)]
        if first.size:
            Lf = np.linalg.cholesky(G[np.ix_(first, first)])
            X = sla.solve_triangular(Lf, G[np.ix_(first, rest)], lower=True)
            S = S - X.T @ X
        S = 0.5 * (S + S.T)
        if float(np.max(np.diag(S), initial=0.0)) < tol:
            return first
        # dpstrf stops once the largest residual diagonal is below tol
        _, piv, rank, _ = dpstrf(np.asfortranarray(S), tol=float(tol), lower=1)
        return np.concatenate([first, rest[piv[:rank] - 1]])

    def table(self) -> list[dict]:
        """One row per level present: level, scale, diffusion length, number of functions,
        support (vertices: median, max) and support radius (median, max), Chebyshev degree."""
        rows = []
        for j in np.unique(self.level):
            sel = self.level == j
            s = float(self.scales[j - 1])
            rows.append({"level": int(j), "scale": s, "length": math.sqrt(2 * s),
                         "functions": int(sel.sum()),
                         "support_median": float(np.median(self.support[sel])),
                         "support_max": int(self.support[sel].max()),
                         "radius_median": float(np.median(self.radius[sel])),
                         "radius_max": float(self.radius[sel].max()),
                         "degree": int(self.degrees.get(int(j), 0))})
        return rows


class LocalHeatFrame:
    """The frame builder of a mesh (module docstring): the heat levels of
    :func:`~arap_gle.kernels.heat.heat_schedule` and, per handle set, :meth:`frame`.

    Parameters
    ----------
    mesh : Mesh
    time, levels, precision : as :class:`~arap_gle.kernels.wavelets.WaveletKernel`'s
        ``"mesh"`` operator (default: ``t`` from the area, 18 levels)
    spacing : centre spacing / ℓ_j (:data:`LOCAL_SPACING`)
    reach : coarsest level of a group, ℓ_j <= reach × its radius (:data:`LOCAL_REACH`)
    max_level : optional cap on the coarsest level taken (``ValueError`` outside 1..m)
    support_tol : truncation of every function (:data:`SUPPORT_TOL`)

    Examples
    --------
    >>> import arap_gle
    >>> mesh = arap_gle.shapes.icosphere(3)
    >>> fr = LocalHeatFrame(mesh).frame([0])
    >>> fr.r, bool(abs(fr.gram()[0, 0] - 1) < 1e-12)
    (1, True)
    """

    def __init__(self, mesh, time=None, levels=None, precision=1e-6, spacing=LOCAL_SPACING,
                 reach=LOCAL_REACH, max_level=None, support_tol=SUPPORT_TOL):
        self.mesh, self.n = mesh, mesh.n
        self.time, self.m = heat_schedule(mesh, time, levels, precision)
        for name, v in (("spacing", spacing), ("reach", reach)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, got {v!r}")
        if not (isinstance(support_tol, float) and 0.0 < support_tol < 1.0):
            raise ValueError(f"support_tol must lie in (0, 1), got {support_tol!r}")
        self.spacing, self.reach, self.support_tol = float(spacing), float(reach), support_tol
        #: (m,) the scales s_j = 2^(j−1) t and the diffusion lengths ℓ_j = √(2 s_j)
        self.scales = self.time * 2.0 ** np.arange(self.m)
        self.lengths = np.sqrt(2.0 * self.scales)
        V = np.asarray(mesh.V, dtype=np.float64)
        self.V = V
        A = sp.csr_matrix(mesh.A)
        C = sp.triu(A, k=1).tocoo()
        #: mean edge length: the finest resolved level has ℓ_j >= h
        self.h = float(np.mean(np.linalg.norm(V[C.row] - V[C.col], axis=1)))
        finer = np.flatnonzero(self.lengths >= self.h)
        if finer.size == 0:
            raise ValueError(
                f"the coarsest heat scale (diffusion length {self.lengths[-1]:.3g}) is finer "
                f"than the mesh's mean edge {self.h:.3g}: no level is resolved; use a larger "
                "time or more levels")
        #: the finest level (1-based) the mesh resolves
        self.finest = int(finer[0]) + 1
        if max_level is not None:
            if isinstance(max_level, bool) or int(max_level) != max_level or not 1 <= max_level <= self.m:
                raise ValueError(f"max_level must be a whole number in 1..{self.m}, got {max_level!r}")
            if max_level < self.finest:
                raise ValueError(f"max_level = {max_level} is finer than the finest level the mesh "
                                 f"resolves ({self.finest}: diffusion length >= mean edge "
                                 f"{self.h:.3g})")
        self.max_level = None if max_level is None else int(max_level)
        s = 1.0 / np.sqrt(np.asarray(mesh.mass, dtype=np.float64))
        S = sp.diags(s) @ A @ sp.diags(s)
        self.S = (0.5 * (S + S.T)).tocsr()
        self.mass = np.asarray(mesh.mass, dtype=np.float64)
        self._tree = cKDTree(V)

    # ---------------------------------------------------------------- levels
    def group_levels(self, radius: float) -> range:
        """The levels (1-based) of a handle group of the given radius (module docstring)."""
        ok = np.flatnonzero(self.lengths <= self.reach * float(radius))
        top = max(int(ok[-1]) + 1 if ok.size else self.finest, self.finest)
        if self.max_level is not None:
            top = min(top, self.max_level)
        return range(self.finest, top + 1)

    def centres(self, H, points=False):
        """``{level: centre vertices}`` for the handle rows ``H`` (module docstring); with
        ``points`` every handle vertex is a finest-level centre (not only those of groups of
        fewer than :data:`POINT_GROUP` vertices: what hard GLE constraints need)."""
        H = np.unique(np.asarray(H, dtype=np.int64).ravel())
        if H.size == 0:
            return {}
        if H.min() < 0 or H.max() >= self.n:
            raise ValueError(f"handle vertex {int(H.max() if H.max() >= self.n else H.min())} "
                             f"outside 0..{self.n - 1}")
        sub = sp.csr_matrix(self.mesh.A)[H][:, H]
        labels = connected_components(sub, directed=False)[1]
        out: dict[int, list] = {}
        for g in np.unique(labels):
            G = H[labels == g]
            X = self.V[G]
            c = X.mean(axis=0)
            rad = float(np.linalg.norm(X - c, axis=1).max())
            for j in self.group_levels(rad):
                ell = self.lengths[j - 1]
                near = np.asarray(self._tree.query_ball_point(c, rad + ell), dtype=np.int64)
                near = np.union1d(near, G)
                # the finest level has a centre at every vertex of a small group (hard point
                # handles are then met in the span); a region's motion is its own functions'
                every = j == self.finest and (points or G.size < POINT_GROUP)
                seeds = np.searchsorted(near, G) if every else \
                    np.searchsorted(near, [G[np.argmin(np.linalg.norm(X - c, axis=1))]])
                pick = _farthest_points(self.V[near], seeds, self.spacing * ell)
                out.setdefault(j, []).append(near[pick])
        return {j: np.unique(np.concatenate(v)) for j, v in sorted(out.items())}

    # ---------------------------------------------------------------- functions
    def _level_functions(self, j, cs):
        """(n, |cs|) the level-j functions at the centres ``cs`` (before normalisation on
        the patch), their patch's Chebyshev degree."""
        s = float(self.scales[j - 1])
        R = math.sqrt(4.0 * s * math.log(1.0 / self.support_tol)) + 2.0 * self.h
        d = cKDTree(self.V[cs]).query(self.V, distance_upper_bound=R)[0]
        P = np.flatnonzero(np.isfinite(d))
        SP = self.S[P][:, P].tocsr()
        L = float(np.abs(SP).sum(axis=1).max())           # Gershgorin: λ_max(S_PP) <= L
        Y = np.zeros((P.size, cs.size))
        Y[np.searchsorted(P, cs), np.arange(cs.size)] = 1.0
        Z = apply_heat(SP, Y, s, L)
        return P, Z, heat_series(s, L).size - 1

    def frame(self, H, points=False, sparse=False) -> LocalFrame:
        """The :class:`LocalFrame` of the handle rows ``H``: every level's functions at its
        centres (:meth:`centres`, ``points`` as there), truncated to their supports and
        M-normalised; ``sparse``: ``Phi`` as a CSC matrix (memory O(Σ supports), not n·r)."""
        cents = self.centres(H, points)
        r = sum(c.size for c in cents.values())
        if not sparse:
            check_memory(8.0 * self.n * r * 2, f"{r} localised heat functions on {self.n} vertices",
                         "use fewer handles, or a smaller reach")
        Phi = None if sparse else np.zeros((self.n, r))
        rows, vals = [], []
        level = np.zeros(r, np.int64)
        centre = np.zeros(r, np.int64)
        support = np.zeros(r, np.int64)
        radius = np.zeros(r)
        degrees = {}
        k = 0
        isq = 1.0 / np.sqrt(self.mass)
        for j, cs in cents.items():
            P, Z, deg = self._level_functions(j, cs)
            degrees[j] = deg
            for i, c in enumerate(cs):
                z = Z[:, i]
                keep = np.abs(z) >= self.support_tol * np.abs(z).max()
                z = np.where(keep, z, 0.0)
                z /= np.linalg.norm(z)                  # ‖M^{-1/2} z‖_M = ‖z‖
                if sparse:
                    rows.append(P[keep])
                    vals.append(isq[P[keep]] * z[keep])
                else:
                    Phi[P, k] = isq[P] * z
                level[k], centre[k], support[k] = j, c, int(keep.sum())
                radius[k] = float(np.linalg.norm(self.V[P[keep]] - self.V[c], axis=1).max())
                k += 1
        if sparse:
            cols = np.repeat(np.arange(r), [v.size for v in rows])
            Phi = sp.csc_matrix((np.concatenate(vals) if vals else np.zeros(0),
                                 (np.concatenate(rows) if rows else np.zeros(0, np.int64), cols)),
                                shape=(self.n, r))
        return LocalFrame(Phi, level, centre, support, radius, self.scales, self.mass, degrees)


class LocalWaveletKernel(Kernel):
    """GLE / subspace kernel on the localised heat frame of the handles (module docstring).

    For a handle set ``H`` the kernel is ``K_H = Φ_H diag(w) Φ_Hᵀ`` with ``Φ_H`` the
    :class:`LocalFrame` of ``H`` and ``w = j^α`` (the wavelet penalties ``μ = 1/j^α`` of
    :func:`~arap_gle.kernels.wavelets.level_weights`); its columns at the handles are the
    influence maps (supported within a few group radii). For the editor's subspace step
    it hands over no handle-independent basis (``basis_functions`` is empty) and the
    frame of each handle set through :meth:`local_basis` (the protocol's
    ``has_local_basis``), so the subspace is the handles' multi-scale neighbourhood.

    Parameters
    ----------
    mesh : Mesh
    penalty : ("alpha", α) or ("beta", β), as :class:`~arap_gle.kernels.wavelets.WaveletKernel`
    prune : float in [0, 1)
        GLE's frame (:meth:`gle_frame`) drops the functions within ``√prune`` of the others'
        span (e.g. :data:`FRAME_PRUNE`); 0 (default) keeps them all: the handle functions
        already make ``K[H, H]`` positive definite, and pruning can only lower its smallest
        eigenvalue while it drops the cheap coarse functions (at 164k it made the edit
        overshoot just outside the cap, ``docs/wavelets.md``).
    **frame : :class:`LocalHeatFrame`'s parameters (time, levels, precision, spacing, reach,
        max_level, support_tol)

    Examples
    --------
    >>> import numpy as np, arap_gle
    >>> mesh = arap_gle.shapes.icosphere(3)
    >>> K = LocalWaveletKernel(mesh)
    >>> bool(np.allclose(K.block([0, 5]), K.columns([0, 5])[[0, 5]]))
    True
    """

    has_basis = True
    has_local_basis = True
    truncated = True

    def __init__(self, mesh, penalty=("alpha", 4.0), prune=0.0, **frame):
        from .wavelets import check_penalty

        self.mesh, self.n = mesh, mesh.n
        self.penalty = check_penalty(penalty)
        if not (isinstance(prune, (int, float)) and math.isfinite(prune) and 0.0 <= prune < 1.0):
            raise ValueError(f"prune must be a number in [0, 1), got {prune!r}")
        #: :meth:`LocalFrame.independent`'s tolerance for the GLE frame (:meth:`gle_frame`)
        self.prune = float(prune)
        self.builder = LocalHeatFrame(mesh, **frame)
        self._last = None
        self._gle = {}          # a few GLE frames by handle set (the influence map's too)

    def frame(self, H) -> LocalFrame:
        """The :class:`LocalFrame` of ``H`` (the last one kept)."""
        H = np.unique(np.asarray(H, dtype=np.int64).ravel())
        if self._last is None or not np.array_equal(self._last[0], H):
            self._last = (H, self.builder.frame(H))
        return self._last[1]

    def weights(self, level) -> np.ndarray:
        """(r,) kernel weights ``1/μ`` of functions of the given levels."""
        kind, v = self.penalty
        j = np.asarray(level, dtype=np.float64)
        return j ** v if kind == "alpha" else v ** j

    def basis_functions(self, rank=None) -> np.ndarray:
        """(n, 0): no handle-independent basis (the frame comes with the handles)."""
        return np.zeros((self.n, 0))

    def local_basis(self, H) -> sp.csr_matrix:
        """(n, r) the frame of the handle rows ``H`` for the subspace step, as one sparse
        CSR matrix (:meth:`frame`'s functions; kept with it): the subspace step's products
        with it (``B c``, ``Bᵀ y``, its Gram terms) then cost O(Σ supports), not O(n r)
        (:mod:`solvers.sparse_blocks`)."""
        fr = self.frame(H)
        if getattr(self, "_last_sparse", (None,))[0] is not fr:
            from solvers.sparse_blocks import as_sparse_block

            self._last_sparse = (fr, as_sparse_block(fr.Phi))
        return self._last_sparse[1]

    def gle_frame(self, H) -> LocalFrame:
        """The frame GLE's kernel ``K_H = Φ diag(w) Φᵀ`` uses for the handle rows ``H``:
        :meth:`frame`'s with a finest-level function at *every* handle vertex (so that
        ``K_H[H, H]`` is positive definite and hard constraints are met on a region of any
        size, not only on groups of fewer than :data:`POINT_GROUP` vertices): ``K[H, H] ⪰
        w_finest Φ_pts[H] Φ_pts[H]ᵀ ≻ 0`` however dependent the frame is (a cap of 408
        handles at 10k: Riesz bounds [2.8e-13, 24], ``K[H, H]`` factored by LU). With
        :attr:`prune` > 0 it is also pruned of dependent functions
        (:meth:`LocalFrame.independent`, the handle functions first: bounds [1.1e-3, 18.5]
        there), which only lowers ``λ_min(K[H, H])`` (fewer PSD terms) and drops coarse
        functions (``docs/wavelets.md``).
        A few are kept by handle set; :meth:`frame`'s cache (the subspace step's) is not
        touched."""
        H = np.unique(np.asarray(H, dtype=np.int64).ravel())
        key = H.tobytes()
        fr = self._gle.get(key)
        if fr is None:
            full = self.builder.frame(H, points=True, sparse=True)
            first = np.flatnonzero((full.level == self.builder.finest) & np.isin(full.centre, H))
            fr = full.subset(full.independent(self.prune, first=first)) if self.prune > 0 else full
            self._gle[key] = fr
            while len(self._gle) > 4:
                self._gle.pop(next(iter(self._gle)))
        return fr

    def columns(self, H) -> np.ndarray:
        """(n, l) ``K_H[:, H] = Φ diag(w) Φ[H]ᵀ`` of :meth:`gle_frame`; for one vertex the
        viewer's influence map (supported within the finest level's reach of it)."""
        H = np.asarray(H, dtype=np.int64).ravel()
        fr = self.gle_frame(H)
        return np.asarray(fr.Phi @ (self.weights(fr.level)[:, None] * self._rows(fr, H).T))

    def block(self, H) -> np.ndarray:
        """(l, l) ``K_H[H, H] = Φ[H] diag(w) Φ[H]ᵀ`` (no n × l columns)."""
        H = np.asarray(H, dtype=np.int64).ravel()
        fr = self.gle_frame(H)
        PH = self._rows(fr, H)
        out = PH @ (self.weights(fr.level)[:, None] * PH.T)
        return 0.5 * (out + out.T)

    def apply(self, H, a) -> np.ndarray:
        H = np.asarray(H, dtype=np.int64).ravel()
        fr = self.gle_frame(H)
        a = np.asarray(a, dtype=np.float64)
        PH = self._rows(fr, H)
        w = self.weights(fr.level)
        return np.asarray(fr.Phi @ (w[:, None] * (PH.T @ a)) if a.ndim == 2 else
                          fr.Phi @ (w * (PH.T @ a)))

    @staticmethod
    def _rows(fr, H) -> np.ndarray:
        """(l, r) dense ``Φ[H]`` of a (sparse or dense) frame."""
        P = fr.Phi
        return P.tocsr()[H].toarray() if sp.issparse(P) else P[H]

    def __repr__(self):
        b = self.builder
        return (f"LocalWaveletKernel(n={self.n}, levels {b.finest}..{b.m}, t={b.time:.3g}, "
                f"penalty={self.penalty})")
