"""Classic as-rigid-as-possible surface modelling (Sorkine & Alexa 2007) with hard
handle constraints: local rotation fits alternating with the constrained global solve
``A_ff U_f = b_f(R) − A_fH C`` (NOTES.md §4).

With a region of interest (``roi=``) the vertices outside it are hard constraints at their
rest positions, and every iteration costs in proportion to the ROI: the rotations of the
ROI and its boundary, ``b`` of the ROI and the solve with ``A_ff``, ``f`` = ROI minus
handles (:mod:`arap_gle.methods.roi_energy`). The result equals classic ARAP with
``handles ∪ fixed`` as handles, iterate by iterate.

Converged by default: the iterations are Anderson-accelerated (energy-safeguarded,
:mod:`solvers.local_global`) and stop when the relative energy change is at most
:data:`ARAP_TOL`, within :data:`ARAP_ITERATIONS` (``accelerate=None`` runs plain iterations,
as libigl does: the iterate-by-iterate comparisons with libigl use them). A run that stops
as non-finite returns its best iterate, ``result.stop`` saying why."""
from __future__ import annotations

import numpy as np

from solvers.cholesky import cholesky
from solvers.local_global import LocalGlobal, check_iterations

from .arap_energy import arap_energy, default_energy
from ..cache import array_key, memo
from ..handles import check_handles
from ..mesh.roi import resolve_roi
from ..result import EditResult
from ..validate import check_accelerate
from .roi_energy import roi_arap_energy
from .runs import LoopRun

__all__ = ["arap", "arap_run", "initial_guess", "check_init", "resolve_start", "STARTS", "free_factor", "hold_free",
           "ARAP_TOL", "ARAP_ITERATIONS"]

#: classic ARAP's default tolerance on the relative energy change
ARAP_TOL = 1e-8
#: classic ARAP's default iteration budget (Anderson-accelerated; measured on the shipped
#: scenes: at most 182 iterations per frame to ARAP_TOL, on the bar's twist)
ARAP_ITERATIONS = 500


def check_init(mesh, init):
    """Validate a warm start: (n, 3) finite array, or ``None`` for the rest pose."""
    if init is None:
        return mesh.V.copy()
    U = np.array(init, dtype=np.float64)
    if U.shape != mesh.V.shape:
        raise ValueError(f"init must have shape {mesh.V.shape}, got {U.shape}")
    bad = np.flatnonzero(~np.isfinite(U).all(axis=1))
    if bad.size:
        raise ValueError(f"init has non-finite positions at vertex {int(bad[0])}")
    return U


#: the named starts ``init`` takes besides an array: the rest pose, or the positions of
#: rotation-aware linear editing (:func:`~arap_gle.methods.rotation_editing.rotation_start`)
STARTS = ("rest", "rotations")


def resolve_start(mesh, H, C, init, kernel=None, roi=None):
    """``init`` as positions (or ``None`` for the rest pose): an array as it is, ``"rest"``
    as ``None``, ``"rotations"`` as :func:`~arap_gle.methods.rotation_editing.rotation_start`
    (the group rotations propagated by GLE with ``kernel``, default the exact gradient one,
    then one Poisson solve: a start that already turns with the handles)."""
    if init is None or not isinstance(init, str):
        return init
    from ..validate import check_choice
    check_choice(init, STARTS, "init")
    if init == "rest":
        return None
    from .rotation_editing import rotation_start
    return rotation_start(mesh, H, C, kernel=kernel, roi=roi)


def initial_guess(mesh, H, C, init):
    """The starting iterate: ``init`` (or the rest pose) with the targets written into the
    handle positions — libigl's convention, so that the first rotation fit already sees
    the moved handles (NOTES.md §4)."""
    U = check_init(mesh, init)
    U[H] = C
    return U


def free_factor(mesh, H):
    """``(free, factor of A_ff, A_fH)`` for handle rows ``H`` of ``mesh`` (a mesh, or an
    ROI's domain with local ids), kept on it per handle set."""
    def make():
        free = np.setdiff1d(np.arange(mesh.n), H)
        A = mesh.A
        return free, cholesky(A[free][:, free]), A[free][:, H].tocsr()
    return memo(mesh, ("arap_free_factor", array_key(H)), make)


def arap(mesh, handles, targets, energy: str | None = None, iterations: int = ARAP_ITERATIONS,
         tol: float = ARAP_TOL, init=None, accelerate="anderson", roi=None) -> EditResult:
    """Classic ARAP with hard constraints.

    Parameters
    ----------
    mesh : Mesh
    handles : (l,) array_like of int
    targets : (l, 3) array_like of float
    energy : {"spokes_and_rims", "spokes", "elements"}, optional
        Default: spokes and rims on the cotangent Laplacian, spokes on the intrinsic one
        (:func:`~arap_gle.methods.arap_energy.default_energy`); on a
        :class:`~arap_gle.mesh.tetmesh.TetMesh` ``"elements"`` (one rotation per tet,
        libigl's elements energy) or ``"spokes"`` (one per vertex).
    iterations : int ≥ 0
        Maximum number of local/global iterations (default :data:`ARAP_ITERATIONS`); a
        negative count is a ``ValueError``.
    tol : float
        Stop when the relative change of the ARAP energy is at most ``tol`` (default
        :data:`ARAP_TOL`; 0: run all, ``stop = "no-tolerance"``).
    init : (n, 3) array_like, "rest" or "rotations", optional
        Warm start (default: the rest pose); handle rows are replaced by the targets.
        ``"rotations"`` starts from rotation-aware linear editing (:func:`resolve_start`).
    accelerate : "anderson" (default) or None
        Anderson acceleration of the local/global fixed point (solvers.local_global);
        ``None`` (or ``"none"``) runs plain iterations.
    roi : ROI, optional
        Region of interest (module docstring); the handles must lie in it, and ``init``
        is read on the ROI only.

    Returns
    -------
    EditResult
        ``.U``, ``.energies`` (ARAP energy after every iteration), ``.handle_residual``,
        ``.iterations``, ``.converged``, ``.stop`` (why it ended), ``.reason`` (in words).

    Notes
    -----
    The factorisation of ``A_ff`` is made once per (mesh, handle set) and kept on the
    mesh, so repeated calls (frames of an animation) only back-substitute.

    Examples
    --------
    >>> import numpy as np, arap_gle
    >>> mesh = arap_gle.shapes.icosphere(2)
    >>> H = np.array([mesh.V[:, 2].argmin(), mesh.V[:, 2].argmax()])
    >>> res = arap_gle.arap(mesh, H, mesh.V[H] + [[0, 0, 0], [0, 0, 0.5]])
    >>> res.stop, bool(res.handle_residual < 1e-12)
    ('energy', True)
    >>> arap_gle.arap(mesh, H, mesh.V[H] + 0.1, iterations=3, tol=0, accelerate=None).stop
    'no-tolerance'
    """
    return arap_run(mesh, handles, targets, energy, iterations, tol, init, accelerate, roi).run()


def arap_run(mesh, handles, targets, energy=None, iterations=ARAP_ITERATIONS,
             tol=ARAP_TOL, init=None, accelerate="anderson", roi=None) -> LoopRun:
    """Classic ARAP as a run in progress (:mod:`arap_gle.methods.runs`): the same as
    :func:`arap`, advanced by ``step`` until ``iterations``."""
    check_iterations(iterations)
    energy = default_energy(mesh, energy)
    H, C = check_handles(mesh, handles, targets)
    roi = resolve_roi(mesh, roi)
    init = resolve_start(mesh, H, C, init, roi=roi)
    if roi is not None:
        return _arap_roi_run(mesh, roi, H, C, energy, iterations, tol, init, accelerate)
    H, C = hold_free(mesh, H, C)
    return _hard_run(mesh, arap_energy(mesh, energy), H, C, initial_guess(mesh, H, C, init),
                     iterations, tol, accelerate, mesh.bbox_diagonal)


def hold_free(dom, H, C, V=None):
    """``(H, C)`` with the vertices of every component that has no handle
    (``dom.free_vertices``: unreferenced vertices, handle-free components, in an ROI those
    touching no fixed vertex either) appended as hard constraints at their rest positions
    (``V``, default ``dom.V``): nothing moves them, and they stay at rest bit for bit (as in
    libigl's ARAP, where such a component keeps its rest pose)."""
    rest = dom.free_vertices(H)
    if not rest.size:
        return H, C
    V = dom.V if V is None else V
    return np.concatenate([H, rest]), np.vstack([C, V[rest]])


def _arap_roi_run(mesh, roi, H, C, energy, iterations, tol, init, accelerate) -> LoopRun:
    """:func:`arap_run` on a region of interest: the iterate is the ROI's positions."""
    h = roi.to_local(H)
    dom = roi.domain
    h, C = hold_free(dom, h, C)
    E = roi_arap_energy(roi, energy)
    x0 = check_init(mesh, init)[roi.vertices]
    x0[h] = C
    return _hard_run(dom, E, h, C, x0, iterations, tol, accelerate, mesh.bbox_diagonal, E.expand)


def _hard_run(dom, E, H, C, x0, iterations, tol, accelerate, scale, expand=None) -> LoopRun:
    """Local/global iterations with rows ``H`` of the iterate held at ``C`` and the others
    from ``A_ff x_f = rhs_f(R) − A_fH C`` on ``dom`` (a mesh, or an ROI's domain)."""
    accelerate = check_accelerate(accelerate)
    free, fac, A_fH = free_factor(dom, H)
    fixed_rhs = A_fH @ C

    def global_(aux):
        R, _ = aux
        x = np.empty_like(x0)
        x[H] = C
        if free.size:
            x[free] = fac(E.rhs(R)[free] - fixed_rhs)
        return x

    loop = LocalGlobal(x0, E.local, global_, lambda x, aux: E.value(x, aux[0], aux[1]), tol=tol,
                       accelerate=accelerate, scale=scale)
    info = (lambda out: {"accepted_accelerated_steps": out.accepted}) if accelerate else None
    return LoopRun(loop, H, C, iterations, info=info, expand=expand)
