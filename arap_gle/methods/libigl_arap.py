"""libigl's ARAP (``igl.arap_precomputation`` / ``igl.arap_solve``) behind the calling
convention of :func:`arap_gle.arap`: the reference baseline."""
from __future__ import annotations

import igl
import numpy as np

from solvers.local_global import LocalGlobal, check_iterations

from ..cache import array_key, memo
from ..handles import check_handles
from ..mesh.roi import resolve_roi
from ..result import HARD_TOL, EditResult
from .arap import initial_guess, output_expand
from .arap_energy import arap_energy, check_elements, check_rims, planar_edit
from ..mesh.tetmesh import is_tet_mesh
from .runs import LoopRun

__all__ = ["libigl_arap", "libigl_arap_run", "libigl_arap_data"]

_TYPES = {"spokes": "ARAP_ENERGY_TYPE_SPOKES", "spokes_and_rims": "ARAP_ENERGY_TYPE_SPOKES_AND_RIMS",
          "elements": "ARAP_ENERGY_TYPE_ELEMENTS"}


def _elements(mesh, energy):
    """The elements libigl is given: the tets of a tet mesh (refusing spokes and rims, which
    libigl asserts on), the triangles otherwise."""
    if is_tet_mesh(mesh):
        check_rims(mesh, energy)
        return mesh.T
    check_elements(mesh, energy)
    return mesh.F


def libigl_arap_data(mesh, H, energy="spokes_and_rims", dim=3, dynamics=None, max_iter=1):
    """A fresh ``igl.ARAPData`` precomputed for handle set ``H`` (``max_iter`` iterations per
    solve call). ``dim = 2``: libigl's planar ARAP on the mesh's x and y (an n x 2 ``V``, 2 × 2
    rotations). ``dynamics`` (``(h, ym)``): libigl's ``with_dynamics`` with time step ``h`` and
    its stiffness ``ym`` (each solve call is then one time step)."""
    if energy not in _TYPES:
        raise ValueError(f"unknown ARAP energy {energy!r}; expected one of {tuple(_TYPES)}")
    data = igl.ARAPData()
    data.energy = getattr(igl, _TYPES[energy])
    data.max_iter = int(max_iter)
    if dynamics is not None:
        data.with_dynamics = True
        data.h, data.ym = float(dynamics[0]), float(dynamics[1])
    V = np.ascontiguousarray(mesh.V[:, :2]) if dim == 2 else mesh.V
    # libigl wants int64 faces and a 1-D int32 b
    igl.arap_precomputation(V, _elements(mesh, energy).astype(np.int64), int(dim), np.ascontiguousarray(H, dtype=np.int32), data)
    return data


def libigl_arap(mesh, handles, targets, energy: str | None = None, iterations: int = 100,
                tol: float = 0.0, init=None, roi=None, dynamics=None) -> EditResult:
    """libigl's ARAP with the signature and result of :func:`arap_gle.arap`.

    ``energy``: ``"spokes_and_rims"`` (default for triangle meshes), ``"spokes"`` or, on a
    :class:`~arap_gle.mesh.tetmesh.TetMesh`, ``"elements"`` (its default: one rotation per
    tet, libigl's ``ARAP_ENERGY_TYPE_ELEMENTS``).

    The energies are this project's :class:`~arap_gle.arap_energy.ArapEnergy` evaluated on
    libigl's iterate after every iteration (libigl reports none). The precomputation is
    kept on the mesh per (handle set, energy).

    With a region of interest (``roi=``) libigl gets ``b = handles ∪ fixed`` (the fixed
    vertices at their rest positions), on the whole mesh: libigl has no ROI, so its cost
    follows the mesh. The result's handle residual is over the given handles.

    Examples
    --------
    >>> import numpy as np, arap_gle
    >>> mesh = arap_gle.shapes.icosphere(2)
    >>> H = np.array([mesh.V[:, 2].argmin(), mesh.V[:, 2].argmax()])
    >>> C = mesh.V[H] + [[0, 0, 0], [0, 0, 0.5]]
    >>> ref = arap_gle.libigl_arap(mesh, H, C, iterations=10)
    >>> ours = arap_gle.arap(mesh, H, C, iterations=10)
    >>> ref.iterations, bool(np.abs(ref.U - ours.U).max() < 1e-3 * mesh.bbox_diagonal)
    (10, True)
    """
    if dynamics is not None:
        return _libigl_dynamics_step(mesh, handles, targets, energy, iterations, init, roi, dynamics)
    return libigl_arap_run(mesh, handles, targets, energy, iterations, tol, init, roi).run()


def _libigl_dynamics_step(mesh, handles, targets, energy, iterations, init, roi, d):
    """One time step of libigl's ``with_dynamics`` ARAP (one ``arap_solve`` call of
    ``iterations`` iterations), with ``d``'s time step, stiffness (libigl's ``ym = k h²``),
    forces and state: libigl keeps the velocity in its ``ARAPData``, which is kept on ``d``
    per (mesh, handles, energy); ``d`` advances as :func:`arap`'s dynamics does."""
    import math

    from .dynamics import Dynamics
    if not isinstance(d, Dynamics):
        raise TypeError(f"dynamics must be an arap_gle.Dynamics, got {type(d).__name__}")
    if roi is not None:
        raise ValueError("libigl's ARAP dynamics runs on the whole mesh: give no roi with dynamics")
    if math.isinf(d.h):
        raise ValueError("libigl's dynamics needs a finite time step h")
    if d.mass != "voronoi":
        raise ValueError("libigl's dynamics uses the Voronoi mass matrix: mass='voronoi'")
    check_iterations(iterations)
    if energy is None:
        energy = "elements" if is_tet_mesh(mesh) else "spokes_and_rims"
    H, C = check_handles(mesh, handles, targets)
    mesh.require_pinned(H, "libigl ARAP")
    if init is None:
        init = d.U
    planar = planar_edit(mesh, C, init) and not np.any(d.forces(mesh)[:, 2])
    dim = 2 if planar else 3
    store = d.__dict__.setdefault("_libigl", {})
    key = (id(mesh), energy, array_key(H), dim)
    if key not in store:
        data = libigl_arap_data(mesh, H, energy, dim, dynamics=(d.h, d.stiffness * d.h ** 2),
                                max_iter=max(int(iterations), 1))
        store[key] = data
    data = store[key]
    data.max_iter = int(iterations)
    data.f_ext = np.ascontiguousarray(d.forces(mesh)[:, :dim])
    U0 = initial_guess(mesh, H, C, init)
    U = np.zeros_like(U0)
    U[:, :dim] = igl.arap_solve(np.ascontiguousarray(C[:, :dim]), data, np.ascontiguousarray(U0[:, :dim]))
    if not np.all(np.isfinite(U)):  # never handed back as a step: the state is not advanced
        bad = int(np.flatnonzero(~np.isfinite(U).all(axis=1))[0])
        return EditResult(U=mesh.output(U0), handle_residual=float(np.linalg.norm(U0[H] - C, axis=1).max()),
                          iterations=int(iterations), converged=False, stop="non-finite",
                          reason=f"libigl's dynamics step is not finite (vertex {bad} first); the "
                                 "result is the step's start", info={"time_step": d.steps})
    d.advance(U, mesh)
    E = arap_energy(mesh, energy, planar)
    res = float(np.linalg.norm(U[H] - C, axis=1).max())
    if not res <= HARD_TOL * mesh.bbox_diagonal:  # hard handles, as every other ARAP path
        return EditResult(U=mesh.output(U), energies=[E(U)], handle_residual=res,
                          iterations=int(iterations), converged=False, stop="handles-missed",
                          reason=f"one libigl dynamics time step: hard handles missed: the farthest is "
                                 f"{res:.3g} from its target ({res / mesh.bbox_diagonal:.2g} of the "
                                 f"diagonal, more than {HARD_TOL:g})",
                          residuals=[res], info={"time_step": d.steps})
    # libigl runs max_iter iterations per time step and has no tolerance: tol is not used here
    return EditResult(U=mesh.output(U), energies=[E(U)], handle_residual=res, iterations=int(iterations),
                      converged=True, stop="no-tolerance",
                      reason="one libigl dynamics time step (libigl's fixed iteration count; no tolerance)",
                      residuals=[res], info={"time_step": d.steps})


def libigl_arap_run(mesh, handles, targets, energy=None, iterations=100, tol=0.0,
                    init=None, roi=None) -> LoopRun:
    """:func:`libigl_arap` as a run in progress (:mod:`arap_gle.methods.runs`): each step is
    one ``igl.arap_solve`` iteration (libigl's local and global step)."""
    check_iterations(iterations)
    if energy is None:  # libigl's defaults: spokes and rims for surfaces, elements for tets
        energy = "elements" if is_tet_mesh(mesh) else "spokes_and_rims"
    H, C = check_handles(mesh, handles, targets)
    roi = resolve_roi(mesh, roi)
    if roi is not None:
        roi.to_local(H)  # a handle outside the ROI is an error naming it
        H0, C0 = H, C
        H = np.concatenate([H, roi.fixed])
        C = np.vstack([C, mesh.V[roi.fixed]])
    mesh.require_pinned(H, "libigl ARAP")
    planar = roi is None and planar_edit(mesh, C, init)
    dim = 2 if planar else 3
    data = memo(mesh, ("libigl_arap", energy, array_key(H), dim),
                lambda: libigl_arap_data(mesh, H, energy, dim))
    E = arap_energy(mesh, energy, planar)
    U0 = initial_guess(mesh, H, C, init)  # libigl crashes on an empty initial guess
    if planar:
        bc = np.ascontiguousarray(C[:, :2])

        def solve(U):  # libigl's planar iterate is n x 2; the loop's keeps z = 0
            X = np.zeros_like(U)
            X[:, :2] = igl.arap_solve(bc, data, np.ascontiguousarray(U[:, :2]))
            return X
    else:
        bc = np.ascontiguousarray(C)

        def solve(U):
            return np.asarray(igl.arap_solve(bc, data, U))
    loop = LocalGlobal(U0, lambda U: U, solve, lambda U, aux: E(U), tol=tol, scale=mesh.bbox_diagonal)
    if roi is not None:
        return LoopRun(loop, H0, C0, iterations, hard_scale=mesh.bbox_diagonal)
    return LoopRun(loop, H, C, iterations, expand=output_expand(mesh), hard_scale=mesh.bbox_diagonal)
