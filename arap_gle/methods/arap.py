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

from solvers.dirichlet import hard_solve
from solvers.local_global import LocalGlobal, check_iterations

from .arap_energy import arap_energy, default_energy, planar_edit
from .smoothed_energy import SMOOTHED, smoothed_energy
from ..handles import check_handles
from ..mesh.roi import resolve_roi
from ..result import EditResult
from ..validate import check_accelerate
from .roi_energy import roi_arap_energy
from .linear import free_factor
from .runs import LoopRun

__all__ = ["arap", "arap_run", "initial_guess", "check_init", "resolve_start", "STARTS", "free_factor", "hold_free",
           "ARAP_TOL", "ARAP_ITERATIONS"]

#: classic ARAP's default tolerance on the relative energy change
ARAP_TOL = 1e-8
#: classic ARAP's default iteration budget (Anderson-accelerated; measured on the shipped
#: scenes: at most 182 iterations per frame to ARAP_TOL, on the bar's twist)
ARAP_ITERATIONS = 500


def check_init(mesh, init):
    """Validate a warm start: (n, 3) finite array (or (n, 2) on a mesh given as n x 2), or
    ``None`` for the rest pose."""
    if init is None:
        return mesh.V.copy()
    U = np.array(init, dtype=np.float64)
    if getattr(mesh, "input_dim", 3) == 2 and U.shape == (mesh.n, 2):
        U = np.hstack([U, np.zeros((mesh.n, 1))])
    if U.shape != mesh.V.shape:
        raise ValueError(f"init must have shape {mesh.V.shape}, got {U.shape}")
    bad = np.flatnonzero(~np.isfinite(U).all(axis=1))
    if bad.size:
        raise ValueError(f"init has non-finite positions at vertex {int(bad[0])}")
    return U


#: the named starts ``init`` takes besides an array: the rest pose, or the positions of
#: rotation-aware linear editing (:func:`~arap_gle.methods.rotation_editing.rotation_start`)
STARTS = ("rest", "rotations")


def resolve_start(mesh, H, C, init, kernel=None, roi=None, with_rotations=False):
    """``init`` as positions (or ``None`` for the rest pose): an array as it is, ``"rest"``
    as ``None``, ``"rotations"`` as :func:`~arap_gle.methods.rotation_editing.rotation_start`
    (the group rotations propagated by GLE with ``kernel``, default the exact gradient one,
    then one Poisson solve: a start that already turns with the handles).

    ``with_rotations``: return ``(positions, rotations)``, ``rotations`` the propagated ones
    for the first global step (a :class:`~arap_gle.methods.rotation_editing.StartRotations`)
    for ``"rotations"``, else ``None``."""
    rot = None
    if init is not None and isinstance(init, str):
        from ..validate import check_choice
        check_choice(init, STARTS, "init")
        if init == "rest":
            init = None
        else:
            from .rotation_editing import rotation_start_state
            init, rot = rotation_start_state(mesh, H, C, kernel=kernel, roi=roi)
    return (init, rot) if with_rotations else init


def initial_guess(mesh, H, C, init):
    """The starting iterate: ``init`` (or the rest pose) with the targets written into the
    handle positions — libigl's convention, so that the first rotation fit already sees
    the moved handles (NOTES.md §4)."""
    U = check_init(mesh, init)
    U[H] = C
    return U


def arap(mesh, handles, targets, energy: str | None = None, iterations: int = ARAP_ITERATIONS,
         tol: float = ARAP_TOL, init=None, accelerate="anderson", roi=None, dynamics=None,
         smooth_weight: float = 0.0) -> EditResult:
    """Classic ARAP with hard constraints.

    Parameters
    ----------
    mesh : Mesh
    handles : (l,) array_like of int
    targets : (l, 3) array_like of float
        (l, 2) on a mesh given as n x 2. On a planar mesh (``mesh.dim == 2``) an edit whose
        targets (and start) have z = 0 fits 2 × 2 rotations (libigl's ``dim = 2``) and keeps
        z = 0 exactly; the result is (n, 2) when the mesh was given as n x 2.
    energy : {"spokes_and_rims", "spokes", "elements", "smoothed", "kernel_smoothed"}, optional
        Default: spokes and rims on the cotangent Laplacian, spokes on the intrinsic one
        (:func:`~arap_gle.methods.arap_energy.default_energy`); on a
        :class:`~arap_gle.mesh.tetmesh.TetMesh` ``"elements"`` (one rotation per tet,
        libigl's elements energy) or ``"spokes"`` (one per vertex). ``"smoothed"``: SR-ARAP, that
        default energy plus ``smooth_weight`` times the rotation-smoothness term (Levi &
        Gotsman 2015); ``"kernel_smoothed"``: the local step's rotations smoothed by a GLE
        kernel (:mod:`arap_gle.methods.smoothed_energy`). Not with ``roi``.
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
    dynamics : Dynamics, optional
        ARAP dynamics (:class:`~arap_gle.methods.dynamics.Dynamics`, libigl's
        ``with_dynamics``): the call is one implicit time step from the state of
        ``dynamics`` (its positions and velocity; ``init`` defaults to its positions) and
        advances it. Not with ``roi``.
    smooth_weight : float ≥ 0
        α of ``energy="smoothed"`` / ``"kernel_smoothed"`` (0: the plain energy exactly).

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
    return arap_run(mesh, handles, targets, energy, iterations, tol, init, accelerate, roi,
                    dynamics, smooth_weight).run()


def arap_run(mesh, handles, targets, energy=None, iterations=ARAP_ITERATIONS,
             tol=ARAP_TOL, init=None, accelerate="anderson", roi=None, dynamics=None,
             smooth_weight=0.0) -> LoopRun:
    """Classic ARAP as a run in progress (:mod:`arap_gle.methods.runs`): the same as
    :func:`arap`, advanced by ``step`` until ``iterations``."""
    check_iterations(iterations)
    smooth = energy if energy in SMOOTHED else None
    if not smooth and smooth_weight:
        raise ValueError(f"smooth_weight = {smooth_weight!r} is the weight of energy='smoothed' or "
                         f"'kernel_smoothed'; energy is {energy!r}")
    energy = default_energy(mesh, None if smooth else energy)
    H, C = check_handles(mesh, handles, targets)
    roi = resolve_roi(mesh, roi)
    if smooth and roi is not None:
        raise ValueError(f"energy={smooth!r} runs on the whole mesh: give no roi with it")
    init, start_rot = resolve_start(mesh, H, C, init, roi=roi, with_rotations=True)
    if smooth:
        start_rot = None  # the smoothed energies' local steps are their own
    if dynamics is not None:
        return _dynamics_run(mesh, H, C, energy, iterations, tol, init, accelerate, roi, dynamics,
                             smooth, smooth_weight)
    if roi is not None:
        return _arap_roi_run(mesh, roi, H, C, energy, iterations, tol, init, accelerate, start_rot)
    planar = planar_edit(mesh, C, init)
    H, C = hold_free(mesh, H, C)
    E = run_energy(mesh, energy, planar, smooth, smooth_weight)
    return _hard_run(mesh, E, H, C, initial_guess(mesh, H, C, init),
                     iterations, tol, accelerate, mesh.bbox_diagonal, output_expand(mesh), start_rot)


def run_energy(mesh, energy, planar=False, smooth=None, smooth_weight=0.0):
    """The energy object of one run: the (kept) ARAP energy ``energy`` of ``mesh`` (2 × 2
    rotations when ``planar``), wrapped for ``smooth`` (``"smoothed"`` / ``"kernel_smoothed"``,
    a fresh object per run: :func:`~arap_gle.methods.smoothed_energy.smoothed_energy`)."""
    E = arap_energy(mesh, energy, planar)
    if smooth:
        E = smoothed_energy(E, smooth, smooth_weight)
    return E


def _dynamics_run(mesh, H, C, energy, iterations, tol, init, accelerate, roi, d, smooth=None,
                  smooth_weight=0.0):
    """:func:`arap_run` with ``dynamics=d``: one time step (:mod:`arap_gle.methods.dynamics`)."""
    from .dynamics import Dynamics, dynamics_run
    if not isinstance(d, Dynamics):
        raise TypeError(f"dynamics must be an arap_gle.Dynamics, got {type(d).__name__}")
    if roi is not None:
        raise ValueError("ARAP dynamics runs on the whole mesh: give no roi with dynamics")
    if init is None:
        init = d.U
    # forces out of the plane make it a 3-D step
    planar = planar_edit(mesh, C, init) and not np.any(d.forces(mesh)[:, 2])
    H, C = hold_free(mesh, H, C, d.start(mesh))
    return dynamics_run(mesh, run_energy(mesh, energy, planar, smooth, smooth_weight), H, C,
                        initial_guess(mesh, H, C, init),
                        d, iterations, tol, accelerate, output_expand(mesh), static_factor=free_factor)


def output_expand(mesh, expand=None):
    """The map from a loop's iterate to the result a caller sees: ``expand`` (an ROI's), then
    the first two columns on a mesh given as n x 2 (:meth:`Mesh.output`); ``None`` when both
    are the identity."""
    if getattr(mesh, "input_dim", 3) != 2:
        return expand
    if expand is None:
        return lambda x: x[:, :2]
    return lambda x: expand(x)[:, :2]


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


def _arap_roi_run(mesh, roi, H, C, energy, iterations, tol, init, accelerate, start_rot=None) -> LoopRun:
    """:func:`arap_run` on a region of interest: the iterate is the ROI's positions."""
    h = roi.to_local(H)
    dom = roi.domain
    h, C = hold_free(dom, h, C)
    # an in-plane edit of a planar mesh: 2 x 2 rotations, as on the whole mesh
    E = roi_arap_energy(roi, energy, planar_edit(mesh, C, init))
    x0 = check_init(mesh, init)[roi.vertices]
    x0[h] = C
    return _hard_run(dom, E, h, C, x0, iterations, tol, accelerate, mesh.bbox_diagonal,
                     output_expand(mesh, E.expand), start_rot)


def _hard_run(dom, E, H, C, x0, iterations, tol, accelerate, scale, expand=None,
              start_rot=None) -> LoopRun:
    """Local/global iterations with rows ``H`` of the iterate held at ``C`` and the others
    from ``A_ff x_f = rhs_f(R) − A_fH C`` on ``dom`` (a mesh, or an ROI's domain); the first
    global step with ``start_rot``'s rotations when given (``init="rotations"``)."""
    accelerate = check_accelerate(accelerate)
    free, fac, A_fH = free_factor(dom, H)
    fixed_rhs = A_fH @ C
    solve = hard_solve(x0, H, C, free, fac, fixed_rhs)

    def global_(aux):
        return solve(E.rhs(aux[0]))

    if getattr(E, "dim", 3) == 2:  # a planar edit: z = 0 stays, x and y solved
        fixed_plane = np.ascontiguousarray(fixed_rhs[:, :2])

        def global_(aux):
            R, _ = aux
            x = np.zeros_like(x0)
            x[H] = C
            if free.size:
                x[free, :2] = fac(E.rhs_plane(R, free, fixed_plane))
            return x

    if start_rot is not None:  # init="rotations": the global step of the propagated rotations
        x0 = start_rot.global_start(E, lambda R: global_((R, None)), x0)
    loop = LocalGlobal(x0, E.local, global_, lambda x, aux: E.value(x, aux[0], aux[1]), tol=tol,
                       accelerate=accelerate, scale=scale)
    info = (lambda out: {"accepted_accelerated_steps": out.accepted}) if accelerate else None
    return LoopRun(loop, H, C, iterations, info=info, expand=expand, hard_scale=scale)
