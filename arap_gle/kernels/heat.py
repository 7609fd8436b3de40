"""Heat diffusion wavelets in physical time: the sampling-independent mesh construction
(issue 21 step 1; NOTES.md §6; the paper's §9 "diffusion wavelets for triangle meshes …
resolving the issue of non-uniform sampling").

The diffusion is the heat operator of the surface in its ``M``-symmetric form,

    H_t = exp(−t S),        S = M^{-1/2} A M^{-1/2}         (A = −L cotangent, M Voronoi mass),

similar to ``exp(−t M^{-1} A)`` (``M^{1/2} exp(−t M^{-1}A) M^{-1/2} = H_t``), with ``t`` a
*physical* time (units of length²). Diffusion wavelets (Coifman–Maggioni) of ``T = H_t``
at precision ε put an eigenfunction of eigenvalue ``λ`` of ``S`` into ``V_j`` when
``T^(2^(j-1))`` keeps it above ε, ``exp(−2^(j−1) t λ) > ε``, i.e. level ``j`` is the diffusion
scale ``2^(j−1) t`` and

    V_j  <->  λ < Λ_j = ln(1/ε) / (2^(j−1) t),      W_j <-> Λ_j <= λ < Λ_{j−1}  (Λ_0 = ∞).

How ``t`` and the level count ``m`` are chosen
----------------------------------------------
From the surface's area ``a`` alone: ``t_A = a / (4π)`` (the squared radius of the round
sphere of that area). The coarsest level keeps the frequencies below

    Λ_m = κ / t_A,     κ = :data:`HEAT_KAPPA` = 1.6,

which is 0.8 × the first non-zero eigenvalue ``2/t_A`` of the round sphere; by Hersch's
inequality (``λ_1 · a <= 8π`` on every genus-0 surface) ``Λ_{m−1} = 2κ/t_A`` lies above
``λ_1`` on every such surface, so level ``m − 1`` never holds only the constants. The
number of levels is ``m = `` :data:`HEAT_LEVELS` ``= 18`` and the finest time follows,
``t = ln(1/ε) t_A / (κ 2^(m−1))``: by Weyl's law ``#{λ < Λ_1} ≈ κ 2^(m−1) ≈ 2·10^5``, so
the finest scale lies at or below the resolution of every mesh up to ~10^5 vertices and
level ``j`` is the same physical scale on all of them (their finest levels are empty).
The paper's ``m = 12`` (``#{λ < Λ_1} ≈ 3300``) puts the finest levels inside the
resolved band of ~2500-vertex meshes; ``m`` = 12 … 24 was measured on Fig. 3
(``docs/wavelets.md``), one value for every mesh. Given ``levels`` only, ``t`` follows from it the same
way (the coarsest scale stays put); given ``time`` only, ``m`` is the number of doublings
from ``t`` to the coarsest scale (rounded up); given both, both are used as they are.

Why this is independent of the sampling (up to discretisation error): the thresholds
``Λ_j`` are physical frequencies, fixed by the area (which every sampling of one surface
approximates) and by ε, not by the operator's largest eigenvalue (which the smallest
triangle sets: ``1/λ_max`` differs ~16× between a lon-lat sphere and an icosphere of the
same vertex count); the level numbering starts at the same physical scale on every mesh
(frequencies above what a coarse mesh represents leave its finest levels empty, they do
not renumber the others); and the eigenpairs of ``S`` with ``λ`` below a threshold
converge to the Laplace–Beltrami ones under refinement. The wavelets ``E = M^{-1/2} B``
are ``M``-orthonormal (``Eᵀ M E = I``).

The resolved band: a mesh of ``n`` vertices represents the frequencies below

    λ_res = ρ n / t_A,      ρ = :data:`HEAT_RESOLVED` = 1/4

(a quarter of its ``n`` modes by Weyl's law ``#{λ < Λ} ≈ t_A Λ``: half the Nyquist frequency
in each of the surface's two directions, where a P1 eigenvalue is within ``(kh)²`` of the
Laplace–Beltrami one). Its modes above ``λ_res`` are the mesh's own, not the surface's: on a
lon-lat sphere of 642 vertices its polar slivers make ~140 modes with ``λ`` up to 4800, where
the icosphere's stop at 310. With their own (finest) levels their weights ``j^α`` are up to
``(6/10)^16 ≈ 3·10^-4`` of the icosphere's top modes', so the two samplings' kernels differ in
their finest band (Fig. 3b: 0.0142 / 0.0625 against Laplacian editing's 0.0134 / 0.0606).
The levels finer than the resolved band are therefore **merged** into the level ``j_r`` that
holds ``λ_res`` (``Λ_{j_r} <= λ_res < Λ_{j_r − 1}``): ``W_1 … W_{j_r−1}`` are empty and
``W_{j_r}`` holds every ``λ >= Λ_{j_r}`` (:func:`heat_cutoffs` with ``resolution=``). The
numbering is kept (level ``j`` is still the scale ``2^(j−1) t``); coarse levels are unchanged.
Fig. 3 with the merge: 0.0063 / 0.0296 (a), 0.0112 / 0.0493 (b), below Laplacian editing's in
both; ``ρ`` from 0.2 to 0.3 gives the same levels and numbers at ``m = 16 … 20``
(``docs/wavelets.md``). The cost: a one-vertex handle inside a patch of much finer
triangles than the mesh's average (the north-biased sphere of the refinement table) gets
that patch's high frequencies at level ``j_r``'s weight, a needle (refinement error 0.0018
→ 0.12 there) — hence the per-vertex band below.

The resolved band, per vertex: a mesh finer than its average somewhere resolves more there.
At every vertex ``x``

    λ_res(x) = max(λ_res, ρ a / (m̄(x) t_A))        (:func:`local_resolution`)

with ``m̄(x)`` the mean Voronoi mass of ``x`` and its neighbours (``a / m̄(x)``: the vertex
count of a mesh that dense everywhere), and ``j_r(x)`` the level holding it
(:func:`resolved_levels`). The tree merges the levels finer than the finest of them, ``j_min
= min_x j_r(x)``, and the kernel gives a mode of level ``j`` the weight ``w_{max(j, j_r(x))}``
at ``x``, symmetrically:

    K = s Σ_j w_j D_j B_j B_jᵀ D_j s,      D_j = diag(√(w_{max(j, j_r(x))} / w_j))

(positive semidefinite; ``D_j = I`` for ``j >= j_r(x)``). On a mesh with one ``j_r`` at every
vertex (icospheres: every test and figure mesh but the non-uniform ones) this is the merge
above, bit for bit; where the mesh is locally finer its own fine levels keep their weights,
as they did before the merge. Only finer, never coarser: a locally coarse patch keeps the
global band (letting it merge more cost 0.0056 → 0.0106 on the south-dense random remesh).
Measured (``docs/wavelets.md``): the north-biased sphere 0.1228 → 0.0018, the other
refinement columns unchanged; Fig. 3 a unchanged, b 0.0112 / 0.0493 → 0.0120 / 0.0497 (the
lon-lat sphere's polar rings are finer than its average), still below Laplacian editing's
0.0134 / 0.0606.

How it is computed: ``H_t`` is never formed. ``H_t`` and the linear operator
``T_lin = I − τ S`` (τ = 1/λ_max, :func:`~arap_gle.kernels.diffusion.mesh_operator`) have
the same eigenvectors and both order them by ``λ``, so the levels of ``H_t`` are the
spectral bands of ``T_lin`` with thresholds ``θ_j = 1 − τ Λ_j`` (:func:`heat_thresholds`),
which both constructions (dense, sparse) take as ``thresholds=``.
"""
from __future__ import annotations

import math

import igl
import numpy as np
import scipy.sparse as sp

__all__ = ["HEAT_KAPPA", "HEAT_LEVELS", "HEAT_RESOLVED", "surface_time", "heat_resolution",
           "local_resolution", "resolved_levels", "heat_schedule", "heat_cutoffs",
           "heat_thresholds", "heat_operator", "heat_linear_operator"]

#: coarsest cutoff ``Λ_m = κ / t_A`` (0.8 × the round sphere's first non-zero eigenvalue)
HEAT_KAPPA = 1.6
#: default number of levels (module docstring: why 18, not the paper's 12)
HEAT_LEVELS = 18
#: the resolved band of an n-vertex mesh, ``λ < ρ n / t_A`` (a quarter of its modes)
HEAT_RESOLVED = 0.25


def surface_time(mesh) -> float:
    """``t_A = a / (4π)`` with ``a`` the surface's area (sum of the Voronoi masses): the
    squared radius of the round sphere of the same area (1 for the unit sphere).

    >>> import arap_gle
    >>> round(surface_time(arap_gle.shapes.icosphere(3)), 2)
    1.0
    """
    a = float(np.sum(mesh.mass))
    if not (np.isfinite(a) and a > 0):
        raise ValueError(f"the surface has no area ({a!r}): no physical time scale")
    return a / (4.0 * math.pi)


def heat_resolution(mesh) -> float:
    """``λ_res = ρ n / t_A`` (:data:`HEAT_RESOLVED`): the highest frequency of ``S`` the mesh
    represents as the surface's (module docstring, "The resolved band").

    >>> import arap_gle
    >>> round(heat_resolution(arap_gle.shapes.icosphere(3)))
    161
    """
    return HEAT_RESOLVED * mesh.n / surface_time(mesh)


def local_resolution(mesh) -> np.ndarray:
    """(n,) ``λ_res(x) = max(λ_res, ρ a / (m̄(x) t_A))``: the resolved band at every vertex
    (module docstring, "The resolved band, per vertex"). ``m̄(x)`` is the mean Voronoi mass
    of ``x`` and its neighbours (the area per vertex around ``x``; a boundary vertex's mass
    scaled to the whole disc, :func:`_cell_areas`), ``a / m̄(x)`` the vertex
    count of a mesh that dense everywhere; where the mesh is coarser than its average the
    global :func:`heat_resolution` stays.

    >>> import arap_gle
    >>> m = arap_gle.shapes.icosphere(3)
    >>> bool(local_resolution(m).min() == heat_resolution(m))
    True
    """
    mass = _cell_areas(mesh)
    adj = sp.csr_matrix(mesh.A, copy=True)
    adj.eliminate_zeros()
    adj.data[:] = 1.0
    adj = adj + sp.eye(mesh.n, format="csr")          # x and its neighbours, once each
    adj.data[:] = 1.0
    ring = np.asarray(adj @ mass).ravel() / np.asarray(adj.sum(axis=1)).ravel()
    a = float(np.sum(mass))
    glob = heat_resolution(mesh)
    return np.maximum(glob, HEAT_RESOLVED * a / (np.maximum(ring, 1e-300) * surface_time(mesh)))


def _cell_areas(mesh) -> np.ndarray:
    """(n,) the Voronoi mass per vertex, a boundary vertex's scaled by ``2π / θ(x)`` (θ its
    angle sum): its cell covers ``θ / 2π`` of the disc an interior vertex's does, so without
    this a uniform mesh's boundary would look twice as fine as its inside (four times at a
    square corner) and get finer levels. Closed meshes: the Voronoi mass itself. Tet meshes:
    the volume mass, a boundary vertex's scaled by ``4π / Ω(x)`` (Ω the solid angle of its
    tets, :func:`_solid_angles`) for the same reason (a Kuhn grid's face, edge and corner
    vertices: 2×, 4×, 8× their mean mass)."""
    mass = np.asarray(mesh.mass, dtype=np.float64)
    if getattr(mesh, "T", None) is not None:
        return _tet_cell_volumes(mesh, mass)
    if getattr(mesh, "F", None) is None:
        return mass
    F = np.asarray(mesh.F, dtype=np.int64)
    try:
        border = np.asarray(igl.is_border_vertex(F), dtype=bool)
    except (RuntimeError, ValueError):  # not a manifold: leave the masses
        return mass
    if border.shape != mass.shape or not border.any():
        return mass
    V = np.ascontiguousarray(mesh.V, dtype=np.float64)
    theta = np.bincount(F.ravel(), weights=igl.internal_angles(V, F).ravel(), minlength=mass.size)
    out = mass.copy()
    out[border] *= 2.0 * np.pi / np.maximum(theta[border], 1e-3)
    return out


def _solid_angles(V, T) -> np.ndarray:
    """(n,) the solid angle of the tets ``T`` (m, 4) at every vertex: per tet, the sum of the
    dihedral angles at a corner's three edges minus π (libigl's ``dihedral_angles``, edges
    in its order 30 31 32 12 20 01); 4π at an interior vertex, 2π on a flat boundary."""
    V = np.ascontiguousarray(V, dtype=np.float64)
    T = np.ascontiguousarray(T, dtype=np.int64)
    th, _ = igl.dihedral_angles(V, T)
    at = np.stack([th[:, 0] + th[:, 4] + th[:, 5], th[:, 1] + th[:, 3] + th[:, 5],
                   th[:, 2] + th[:, 3] + th[:, 4], th[:, 0] + th[:, 1] + th[:, 2]], axis=1) - np.pi
    return np.bincount(T.ravel(), weights=at.ravel(), minlength=V.shape[0])


def _tet_cell_volumes(mesh, mass) -> np.ndarray:
    """:func:`_cell_areas` of a tet mesh: boundary vertices' masses scaled by ``4π / Ω``."""
    try:
        border = np.zeros(mass.size, dtype=bool)
        border[np.unique(np.asarray(mesh.boundary_faces, dtype=np.int64))] = True
        omega = _solid_angles(mesh.V, mesh.T)
    except (AttributeError, RuntimeError, ValueError):  # no boundary surface: leave the masses
        return mass
    if not border.any() or omega.shape != mass.shape:
        return mass
    out = mass.copy()
    out[border] *= 4.0 * np.pi / np.maximum(omega[border], 1e-3)
    return out


def resolved_levels(cutoffs, resolution) -> np.ndarray:
    """Level ``j_r`` (1-based) holding each resolution ``λ_res`` (scalar or (n,)): the first
    ``j`` with ``Λ_j <= λ_res`` (``m`` when none is), the level the finer ones are merged
    into.

    >>> resolved_levels([8.0, 4.0, 2.0], [5.0, 9.0, 1.0]).tolist()
    [2, 1, 3]
    """
    lam = np.asarray(cutoffs, dtype=np.float64)
    res = np.asarray(resolution, dtype=np.float64)
    return np.minimum(1 + np.sum(lam[None, :] > res.reshape(-1, 1), axis=1), lam.size).reshape(res.shape)


def heat_schedule(mesh, time=None, levels=None, precision: float = 1e-6):
    """``(t, m)``: the finest diffusion time and the number of levels (module docstring).

    Parameters
    ----------
    mesh : Mesh (or ROI domain): its ``mass`` gives the area
    time : float, optional
        ``t`` (length²). Default: ``ln(1/ε) t_A / (κ 2^(m−1))``.
    levels : int, optional
        ``m``. Default :data:`HEAT_LEVELS` (with ``time`` given: the doublings from ``t`` to
        the coarsest scale ``ln(1/ε) t_A / κ``, at least 1).
    precision : ε

    Examples
    --------
    >>> import arap_gle
    >>> t, m = heat_schedule(arap_gle.shapes.icosphere(3))
    >>> m, heat_schedule(arap_gle.shapes.icosphere(3), time=t)[1]
    (18, 18)
    """
    eps = float(precision)
    t_coarse = math.log(1.0 / eps) * surface_time(mesh) / HEAT_KAPPA
    if levels is not None:
        if isinstance(levels, bool) or int(levels) != levels or levels < 1:
            raise ValueError(f"levels must be a whole number >= 1, got {levels!r}")
        levels = int(levels)
    if time is not None:
        time = float(time)
        if not (math.isfinite(time) and time > 0):
            raise ValueError(f"the diffusion time must be a positive number, got {time!r}")
        if levels is None:
            levels = max(1, 1 + math.ceil(math.log2(t_coarse / time) - 1e-9))
        return time, levels
    m = HEAT_LEVELS if levels is None else levels
    return t_coarse / 2.0 ** (m - 1), m


def heat_cutoffs(time: float, levels: int, precision: float, resolution=None) -> np.ndarray:
    """(m,) ``Λ_j = ln(1/ε) / (2^(j−1) t)``, ``j = 1..m`` (decreasing): ``V_j`` holds the
    eigenfunctions of ``S`` with ``λ < Λ_j``.

    With ``resolution = λ_res`` (:func:`heat_resolution`) the levels finer than the resolved
    band are merged into the level ``j_r`` holding ``λ_res`` (``Λ_{j_r} <= λ_res <
    Λ_{j_r−1}``): ``Λ_j = inf`` for ``j < j_r``, so ``W_1 … W_{j_r−1}`` are empty.

    >>> heat_cutoffs(1.0, 3, math.exp(-8)).tolist()
    [8.0, 4.0, 2.0]
    >>> heat_cutoffs(1.0, 3, math.exp(-8), resolution=5.0).tolist()
    [inf, 4.0, 2.0]
    """
    lam = math.log(1.0 / float(precision)) / (float(time) * 2.0 ** np.arange(int(levels)))
    if resolution is not None:
        # Λ_{j_r} is the first cutoff at or below λ_res (Λ_m if none is): the finer ones go
        finer = np.flatnonzero(lam > float(resolution))[: lam.size - 1]
        lam[finer] = np.inf
    return lam


def heat_thresholds(cutoffs, tau: float) -> list[float]:
    """Thresholds ``θ_j = 1 − τ Λ_j`` on ``T_lin = I − τ S`` (increasing with ``j``):
    ``λ(T_lin) > θ_j  ⟺  λ(S) < Λ_j``. A ``θ_j <= 0`` (``Λ_j`` above the mesh's ``λ_max``)
    gives an empty ``W_j``: the mesh has no frequency that fine. A merged level (``Λ_j =
    inf``, :func:`heat_cutoffs`) gets a finite ``θ_j`` below every other and below 0 (the
    constructions take finite, strictly increasing thresholds).

    >>> heat_thresholds([np.inf, np.inf, 4.0, 2.0], 0.1)
    [-2.0, -1.0, 0.6, 0.8]
    """
    c = np.asarray(cutoffs, dtype=np.float64)
    th = 1.0 - tau * c
    merged = np.flatnonzero(np.isinf(c))
    if merged.size:
        base = min(0.0, float(th[merged[-1] + 1])) if merged[-1] + 1 < c.size else 0.0
        th[merged] = base - (merged[-1] + 1 - merged)
    return [float(x) for x in th]


def heat_operator(mesh, time: float) -> np.ndarray:
    """The dense ``H_t = exp(−t M^{-1/2} A M^{-1/2})`` (n × n; small meshes, for tests and
    checks: the constructions never form it)."""
    import scipy.linalg as sla

    if mesh.n > 5000:
        raise MemoryError(f"the dense heat operator of {mesh.n} vertices is refused above 5000")
    s = sp.diags(1.0 / np.sqrt(mesh.mass))
    S = (s @ mesh.A @ s).toarray()
    lam, Q = sla.eigh(0.5 * (S + S.T))
    return (Q * np.exp(-float(time) * np.maximum(lam, 0.0))) @ Q.T


def heat_linear_operator(mesh):
    """``(T_lin = I − τ S, τ)`` with ``τ = 1/λ_max(S)`` (λ_max rounded up,
    :func:`~arap_gle.kernels.diffusion.lambda_max`): the sparse operator whose spectral
    bands are the heat levels (module docstring)."""
    from .diffusion import lambda_max

    s = sp.diags(1.0 / np.sqrt(mesh.mass))
    S = (s @ mesh.A @ s).tocsr()
    S = 0.5 * (S + S.T)
    tau = 1.0 / lambda_max(S)
    return (sp.eye(mesh.n, format="csr") - tau * S).tocsr(), tau
