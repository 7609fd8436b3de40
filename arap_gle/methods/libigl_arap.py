"""libigl's ARAP (``igl.arap_precomputation`` / ``igl.arap_solve``) behind the calling
convention of :func:`arap_gle.arap`: the reference baseline."""
from __future__ import annotations

import igl
import numpy as np

from solvers.local_global import LocalGlobal, check_iterations

from ..cache import array_key, memo
from ..handles import check_handles
from ..mesh.roi import resolve_roi
from ..result import EditResult
from .arap import initial_guess
from .arap_energy import arap_energy, check_elements, check_rims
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


def libigl_arap_data(mesh, H, energy="spokes_and_rims"):
    """A fresh ``igl.ARAPData`` precomputed for handle set ``H`` (one iteration per solve call)."""
    if energy not in _TYPES:
        raise ValueError(f"unknown ARAP energy {energy!r}; expected one of {tuple(_TYPES)}")
    data = igl.ARAPData()
    data.energy = getattr(igl, _TYPES[energy])
    data.max_iter = 1
    # libigl wants int64 faces and a 1-D int32 b
    igl.arap_precomputation(mesh.V, _elements(mesh, energy).astype(np.int64), 3, np.ascontiguousarray(H, dtype=np.int32), data)
    return data


def libigl_arap(mesh, handles, targets, energy: str | None = None, iterations: int = 100,
                tol: float = 0.0, init=None, roi=None) -> EditResult:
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
    return libigl_arap_run(mesh, handles, targets, energy, iterations, tol, init, roi).run()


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
    data = memo(mesh, ("libigl_arap", energy, array_key(H)), lambda: libigl_arap_data(mesh, H, energy))
    E = arap_energy(mesh, energy)
    U0 = initial_guess(mesh, H, C, init)  # libigl crashes on an empty initial guess
    bc = np.ascontiguousarray(C)
    loop = LocalGlobal(U0, lambda U: U, lambda U: np.asarray(igl.arap_solve(bc, data, U)),
                       lambda U, aux: E(U), tol=tol, scale=mesh.bbox_diagonal)
    if roi is not None:
        return LoopRun(loop, H0, C0, iterations)
    return LoopRun(loop, H, C, iterations)
