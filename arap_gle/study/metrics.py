"""What reports and sweeps measure: the reference (classic ARAP converged with Anderson, on
the scene's region of interest), warm-started frame sequences (the one frame loop,
:func:`arap_gle.scene.solve.solve_frames`), distances relative to the bounding-box diagonal, energy
relative to the reference, and the peak memory of a run.

Examples
--------
>>> import numpy as np
>>> from arap_gle import shapes
>>> from arap_gle.study.metrics import relative_energy, vertex_distance
>>> mesh = shapes.icosphere(1)
>>> U = mesh.V.copy(); U[0] += [0.0, 0.0, mesh.bbox_diagonal / 10]
>>> d = vertex_distance(mesh, U, mesh.V)
>>> round(float(d.max()), 12), int(np.count_nonzero(d))
(0.1, 1)
>>> relative_energy(2.0, 4.0, mesh), relative_energy(2.0, 0.0, mesh)
(0.5, nan)
"""
from __future__ import annotations

import math

import numpy as np

from ..methods.arap_energy import arap_energy
from ..scene.solve import scene_solver, solve_frames, solver_for

__all__ = ["REFERENCE", "REFERENCE_LABEL", "solve_frames", "scene_reference", "vertex_distance", "relative_energy", "energy_of",
           "reference_frames", "PeakMemory", "ENERGY", "table_energy"]

#: The reference every distance and relative energy is measured against: classic ARAP
#: accelerated with Anderson, run until the relative energy change is below 1e-10 (2000
#: iterations at most; the shipped scenes need fewer than 100 per frame).
REFERENCE = {"name": "arap", "accelerate": "anderson", "iterations": 2000, "tol": 1e-10}
REFERENCE_LABEL = "classic ARAP, Anderson, converged (tol 1e-10)"
#: the energy every report and sweep shows (as ``study compare``)
ENERGY = "spokes_and_rims"

# Below this fraction of diagonal² the reference energy is round-off of a rest pose
# (frame 0 of a sequence is t = 0): a ratio of two round-offs means nothing.
_ENERGY_FLOOR = 1e-9


def reference_frames(mesh, handles, targets, params=None, roi=None):
    """The reference of every frame: :data:`REFERENCE` (or ``params``) over the warm-started
    sequence of ``targets``, on the region of interest ``roi`` when given (a scene's
    reference is on the scene's ROI: :func:`scene_reference`).

    Returns
    -------
    list of ``(EditResult, seconds)``, one per frame.
    """
    return solve_frames(solver_for(mesh, dict(params or REFERENCE), roi), handles, targets)


def scene_reference(scene, times=(1.0,)):
    """The reference of a scene's frames at ``times``: :data:`REFERENCE` with the scene's
    solver handles and targets on its ROI (:func:`arap_gle.scene.solve.scene_solver`)."""
    return solve_frames(scene_solver(scene, REFERENCE), scene.solver_handles(),
                        [scene.solver_targets(t) for t in times])


def vertex_distance(mesh, U, U_ref) -> np.ndarray:
    """(n,) distance of every vertex of ``U`` from ``U_ref``, relative to the rest mesh's
    bounding-box diagonal."""
    return np.linalg.norm(np.asarray(U) - np.asarray(U_ref), axis=1) / mesh.bbox_diagonal


def relative_energy(energy, energy_ref, mesh) -> float:
    """``energy / energy_ref``; NaN when the reference energy is below 1e-9·diagonal²
    (a rest pose, whose energy is round-off) or either is not finite."""
    e, r = float(energy), float(energy_ref)
    if not (math.isfinite(e) and math.isfinite(r)) or r <= _ENERGY_FLOOR * mesh.bbox_diagonal ** 2:
        return float("nan")
    return e / r


def table_energy(mesh) -> str:
    """The ARAP energy tables show for ``mesh``: :data:`ENERGY`, on a tet mesh the elements
    energy (one rotation per tet; spokes and rims has no tet form)."""
    from ..mesh.tetmesh import is_tet_mesh

    return "elements" if is_tet_mesh(mesh) else ENERGY


def energy_of(mesh):
    """The ARAP energy ``U -> float`` of ``mesh`` tables show (:func:`table_energy`: spokes
    and rims, elements on a tet mesh)."""
    E = arap_energy(mesh, table_energy(mesh))
    return lambda U: float(E(U))


class PeakMemory:
    """Peak resident memory of this process while the ``with`` block runs (MB).

    On Linux the kernel's high-water mark is reset on entry (``/proc/self/clear_refs``) and
    read on exit (``VmHWM``), so native allocations (factorisations, BLAS) count. Elsewhere
    it is ``getrusage``'s peak of the whole process life.
    """

    def __enter__(self):
        try:
            with open("/proc/self/clear_refs", "w") as fh:
                fh.write("5")
            self._reset = True
        except OSError:
            self._reset = False
        self.mb = float("nan")
        return self

    def __exit__(self, *exc):
        self.mb = self.now()
        return False

    @staticmethod
    def now() -> float:
        try:
            with open("/proc/self/status") as fh:
                for line in fh:
                    if line.startswith("VmHWM:"):
                        return int(line.split()[1]) / 1024.0
        except OSError:
            pass
        import resource
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
