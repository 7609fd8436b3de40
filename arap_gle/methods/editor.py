"""The editor: ARAP local/global iterations whose global step is GLE (NOTES.md §4).

Each iteration

1. fits the rotations ``R`` to the current positions (batched local step);
2. reconstructs ``u(R)``, the minimiser of ``E(·, R)`` with no handles at all, from one
   factorisation of the grounded cotangent matrix made once per mesh (``A u = b(R)``);
3. spreads the handle residual ``D = C − u_H`` with the GLE system of NOTES.md §2:
   ``U = u + K[:, H] a + N b``.

With the exact gradient kernel and ``γ = 0`` this *is* classic ARAP; any other kernel
(truncated eigenbasis with any penalties, bi-Laplacian, wavelets, ...) replaces the
global step, and the iteration then minimises no single energy: the ARAP energy and the
handle residual are traced at every iteration and a growing energy stops the run.

Handle sets are cheap to change: a new set costs the block ``K[H, H]`` (for the exact
gradient kernel with CHOLMOD: sparse forward solves along the elimination tree, no kernel
column) and an l×l factorisation, never an n×n one (``editor.stats``). ``K[:, H]`` is
computed once a handle set has run long enough to pay for it (:class:`CorrectionStep`).

Every global step serves one interface (:class:`GlobalStep`): made once per handle set by
:meth:`Editor.set_handles`, ``step(b, C, U)`` → the new positions from the right-hand side
``b = b(R)`` of the current rotations, the targets ``C`` and the current iterate ``U``.
:class:`EditRun` calls it and nothing else: :class:`CorrectionStep` (the GLE correction,
keeping the kernel columns once they pay), :class:`Elimination` (the exact gradient
kernel with many handles) and :class:`~arap_gle.methods.subspace.SubspaceStep`.

Two global steps (``step=``; the default ``"auto"`` takes the subspace step for a
truncated kernel, ``kernel.truncated``: an eigenbasis of fewer than n functions, any
explicit basis of fewer, diffusion wavelets; and the correction step for the exact kernels):

- ``"correction"``: 2.–3. above. With the exact gradient kernel it minimises the
  ARAP energy (plus the soft-constraint penalty when γ > 0) and the run stops on the
  energy tolerance; with any other kernel the fixed-point map minimises no single energy,
  so the run stops when the largest vertex move between iterates falls below ``tol`` (of
  the bounding-box diagonal), or, not converged, when the moves grew for several
  iterations in a row (diverging) or an iterate became non-finite.
- ``"subspace"``: the ARAP energy minimised over ``U = V + B c``, ``B`` the kernel's basis
  plus lifted and handle functions (:mod:`arap_gle.methods.subspace`, NOTES.md §4b): no
  n×n solve per iteration, O(n·k); local and global steps minimise the same energy, which
  therefore never increases, and the run stops on the energy tolerance.

The iterations are Anderson-accelerated by default (``accelerate="anderson"``, with the
energy safeguard of :mod:`solvers.local_global`; ``accelerate=None`` runs plain
iterations). A run never hands back a diverged shape: one that stops as diverging or
non-finite returns its best iterate (the lowest objective, the start when every step made
it worse) with ``result.stop`` saying why (``result.failed``).

With a region of interest (``roi=``, :class:`~arap_gle.mesh.roi.ROI`) the editor works
entirely on the ROI's local ids: the iterate is the ROI's positions (|R| × 3), the rotation
fit and ``b`` cover the ROI and its boundary (:mod:`arap_gle.methods.roi_energy`),
``u(R)`` is the Dirichlet solve ``A_RR u = b_R − A_{R,fixed} V_fixed`` and the kernel is the
ROI's (``kernel.local``); the full n × 3 positions are assembled only in ``result()`` (and
``run.U``). An iteration then costs in proportion to the ROI, not to the mesh, and the
vertices outside it stay at rest exactly. With the default kernel (the ROI's exact gradient
kernel) and γ = 0 this is classic ARAP with ``handles ∪ fixed`` as handles.
"""
from __future__ import annotations

import sys
from typing import Protocol, runtime_checkable

import numpy as np

from solvers.cholesky import count_factorizations
from solvers.local_global import LocalGlobal
from solvers.threads import single_threaded_blas

from .arap import arap_run, check_init, free_factor, hold_free, initial_guess, output_expand, resolve_start
from .boundary_run import BoundaryRun
from .arap_energy import arap_energy, default_energy, planar_edit
from .smoothed_energy import SMOOTHED, smoothed_energy
from ..gle import GLEProblem
from ..handles import FIXED_GROUPS, at_rest, check_handle_ids, check_handles, check_weights, \
    fixed_groups
from ..kernels.protocol import is_kernel
from ..kernels.roi import check_kernel_roi
from ..mesh.roi import resolve_roi
from ..memory import budget_bytes
from ..validate import check_accelerate, check_choice, check_gamma, check_number
from .roi_energy import roi_arap_energy
from .subspace import HANDLE_FUNCTIONS, REGION_SIZE, SubspaceBuilder
from .runs import LoopRun
from ..mesh.poisson import poisson_solver
from ..result import EditResult

__all__ = ["Editor", "EditRun", "GlobalStep", "CorrectionStep", "Elimination", "EnrichTrigger", "STEPS",
           "resolve_step"]

#: the editor's global steps (module docstring); ``"auto"`` picks one for the kernel
STEPS = ("auto", "correction", "subspace")

#: subspace step: enrichment rounds per handle set, and the relative energy change of a run
#: that triggers one (``Editor(enrich=, enrich_tol=)``; docs/subspace_regions.md)
ENRICH_ROUNDS, ENRICH_TOL = 30, 1e-4

#: a run stops enriching once a full-space global step from its stalled iterate would lower
#: the energy by at most this fraction (:attr:`SubspaceStep.gap`)
ENRICH_GAP = 1e-3

#: whether an enrichment clears Anderson's history (the map it extrapolated has changed).
#: Off: measured (session 9, docs/subspace_regions.md) it took the fertility bend from 62 to
#: 41 iterations but stopped after 3 rounds instead of 7 (1.0051 instead of 1.0014× classic's
#: energy) and raised the stored knight subspace cases' energies (+6e-5, +1.8e-4 relative)
ENRICH_FORGET = False

#: full-space steps per enrichment round: the correction of the stalled iterate and of the
#: next ``ENRICH_STEPS − 1`` full-space iterates (their rotations fitted anew), added in one
#: extension. Measured (session 10, docs/subspace_regions.md): 2 took the fertility's region
#: edits from 62 / 67 / 31 to 57 / 63 / 25 iterations and lowered the stored knight subspace
#: cases' energies (one round's extension is a pass over the basis whatever its width)
ENRICH_STEPS = 2

#: a round is due once the relative energy change falls to ``max(enrich_tol, ENRICH_ADAPT ×
#: the last round's shortfall)``: while the span lacks much (the last shortfall large), the
#: next round comes before the run stalls completely. Measured with 2 steps: fertility 57 /
#: 63 / 25 → 47 / 55 / 25 iterations, the stored knight cases lower still; 0.07 and 0.1
#: raised them (docs/subspace_regions.md)
ENRICH_ADAPT = 0.05


def resolve_step(step, kernel) -> str:
    """``"correction"`` or ``"subspace"`` for ``step`` (one of :data:`STEPS`) and a kernel
    (``None``: the default exact gradient kernel): ``"auto"`` is the subspace step for a
    truncated kernel that hands over its basis (``kernel.truncated`` and
    ``kernel.has_basis``), the correction step otherwise (the exact kernels; a wavelet
    kernel too large for its dense basis).

    >>> import arap_gle
    >>> m = arap_gle.shapes.icosphere(1)
    >>> resolve_step("auto", arap_gle.SpectralKernel(m, 10, progress=False)), resolve_step("auto", None)
    ('subspace', 'correction')
    """
    step = check_choice(step, STEPS, "step")
    if step != "auto":
        return step
    return "subspace" if kernel is not None and kernel.truncated and kernel.has_basis else "correction"


class Editor:
    """Rotation-aware mesh editor with a GLE global step.

    Parameters
    ----------
    mesh : Mesh or TetMesh
    kernel : kernel, optional
        Any kernel of :mod:`arap_gle.kernels` (or a wavelet / ROI kernel); default
        ``ExactKernel(mesh, "gradient")``, which makes the editor classic ARAP at γ = 0.
    energy : {"spokes_and_rims", "spokes", "elements", "smoothed", "kernel_smoothed"}, optional
        Default: spokes and rims on the cotangent Laplacian, spokes on the intrinsic one
        (:func:`~arap_gle.methods.arap_energy.default_energy`); on a
        :class:`~arap_gle.mesh.tetmesh.TetMesh` ``"elements"`` (one rotation per tet) or
        ``"spokes"``; ``"smoothed"`` / ``"kernel_smoothed"``: that energy with smoothed
        rotations, weight ``smooth_weight`` (:mod:`arap_gle.methods.smoothed_energy`).
    gamma : float ≥ 0
        Soft-constraint weight of the GLE step; 0 = hard constraints.
    accelerate : "anderson" (default) or None
        Anderson acceleration of the local/global fixed point, energy-safeguarded;
        ``None`` (or ``"none"``) runs plain iterations.
    null_space : bool
        Augmented GLE system (default) or the paper's plain one.
    roi : ROI, optional
        Region of interest (module docstring). The default kernel is then
        ``ExactKernel(mesh, "gradient", roi=roi)``; a kernel built for another ROI (or for
        the whole mesh) is a ``ValueError``.
    step : {"auto", "correction", "subspace"}
        The global step (module docstring; :func:`resolve_step`): ``"auto"`` (default) is
        ``"subspace"`` for a truncated kernel and ``"correction"`` for an exact one.
        ``"subspace"`` needs a kernel with a basis (``kernel.has_basis``; default
        ``SpectralKernel(mesh, min(100, n), "gradient", roi=roi)``).
    lifted : int ≥ 0, optional
        Subspace step: basis functions lifted to ``φ·(x, y, z)`` (default 30; at most the
        kernel's handle-independent basis size, so 0 for a kernel whose basis comes with
        the handles, ``kernel.has_local_basis``).
    handle_functions : tuple, optional
        Subspace step: handle functions per handle set, a subset of ``("columns",
        "skinning")`` (default both; none for a kernel with ``has_local_basis``, for the
        same reason).
    subspace_rank : int, optional
        Subspace step: basis functions taken from the kernel (default: all of a basis
        kernel's; 300 of smallest penalty for wavelets).
    region_size : int or None
        Subspace step, hard handles: connected handle groups of at least this many vertices
        are *regions* (default 32), represented by four functions each (``w_i·[1, x, y,
        z]``) while every other function vanishes on them, instead of one column per
        vertex (docs/subspace_regions.md); a region whose targets are not an affine image
        of its rest positions gets its columns back. ``None`` or 0: every handle its column.
    fixed_groups : {"boundary", "handles"}
        What a *fixed group* is: a connected handle group of at least :data:`REGION_SIZE`
        vertices whose targets are its rest positions (to :data:`~arap_gle.handles.FIXED_TOL`
        of the diagonal; the bottom of a model held in place). ``"boundary"`` (default), as
        a scene's unmoving groups: the edit's boundary instead of hard handles. With the
        exact gradient kernel at γ = 0 (classic ARAP) the edit runs on the region of
        interest of the other vertices (an inner editor on that ROI, kept for the next edit
        with the same fixed groups: one factorisation per fixed set, none per moving handle
        set), with the same result to round-off; in the subspace step a fixed region has no
        functions or constraint rows of its own (every function vanishes there already).
        Other kernels keep fixed groups as handles (with them ``u(R)`` and the correction
        depend on where the boundary is, so the result would change). ``"handles"``: every
        handle is a hard (or soft) handle, as before.
    init : {None, "rest", "rotations"}
        The start of a solve that is given none: the rest pose (default), or
        ``"rotations"``: rotation-aware linear editing with this editor's kernel (issue 22:
        the handle groups' rotations propagated by GLE, then one Poisson solve), which
        saves iterations on large rotations.
    dynamics : Dynamics, optional
        ARAP dynamics (:mod:`arap_gle.methods.dynamics`): every solve is one implicit time
        step from the state of ``dynamics``, which it advances. Hard handles (γ = 0); with
        the default kernel and the correction step the global step is the time step's exact
        solve (classic ARAP dynamics, iterate by iterate); with ``step="subspace"`` (a kernel
        with a basis) the inertia joins the small system
        (:func:`~arap_gle.methods.subspace_dynamics.subspace_dynamics_run`).
    smooth_weight : float ≥ 0
        α of the smoothed energies (0: the plain energy exactly).
    enrich : int ≥ 0
        Subspace step: when a run's relative energy change falls to ``enrich_tol`` (or to
        :data:`ENRICH_ADAPT` times the last round's shortfall, when larger; and is still
        above ``tol``), the next global step first adds the full-space descent directions
        of the current iterate and of the next full-space iterate to the span
        (:meth:`~arap_gle.methods.subspace.SubspaceStep.enrich`, :data:`ENRICH_STEPS`: a
        Poisson solve per step, three functions per step that vanish on the handle
        regions, one extension), at most ``enrich`` times per handle
        set (default :data:`ENRICH_ROUNDS`; 0: never), in runs with ``tol > 0`` (``tol = 0``
        runs the plain iterations; not with a kernel whose basis comes with the handles,
        ``kernel.has_local_basis``, whose edit stays local). The energy stays monotone (the span
        only grows); what the span lacked for the current rotations is what it gains
        (docs/subspace_regions.md: the armadillo's 10 % + 10 % bend and twist from 1.49× and
        1.80× classic ARAP's energy to 1.011× and 1.005×).
    enrich_tol : float ≥ 0
        The relative energy change that triggers an enrichment at least (default
        :data:`ENRICH_TOL`).

    Examples
    --------
    >>> import numpy as np, arap_gle
    >>> mesh = arap_gle.shapes.icosphere(2)
    >>> ed = arap_gle.Editor(mesh)
    >>> H = np.array([mesh.V[:, 2].argmin(), mesh.V[:, 2].argmax()])
    >>> res = ed.solve(H, mesh.V[H] + [[0, 0, 0], [0, 0, 0.5]], iterations=20)
    >>> bool(res.handle_residual < 1e-10), len(res.energies) == res.iterations
    (True, True)
    """

    def __init__(self, mesh, kernel=None, energy=None, gamma=0.0, accelerate="anderson",
                 null_space=True, roi=None, step="auto", lifted=None,
                 handle_functions=None, subspace_rank=None, region_size=REGION_SIZE,
                 init=None, fixed_groups="boundary", dynamics=None, smooth_weight=0.0,
                 enrich=ENRICH_ROUNDS, enrich_tol=ENRICH_TOL):
        roi = resolve_roi(mesh, roi)
        #: what handle groups at rest are (:data:`~arap_gle.handles.FIXED_GROUPS`)
        self.fixed_groups = check_choice(fixed_groups, FIXED_GROUPS, "fixed_groups")
        #: ARAP dynamics (a :class:`~arap_gle.methods.dynamics.Dynamics`): each solve is a time step
        self.dynamics = dynamics
        #: the smoothed-rotation energy of the runs (``"smoothed"`` / ``"kernel_smoothed"``) or None
        self.smooth = energy if energy in SMOOTHED else None
        self.smooth_weight = check_number(smooth_weight, "smooth_weight", lo=0)
        if self.smooth_weight and not self.smooth:
            raise ValueError(f"smooth_weight = {smooth_weight!r} is the weight of energy='smoothed' or "
                             f"'kernel_smoothed'; energy is {energy!r}")
        if self.smooth:
            energy = None
        if (self.smooth or dynamics is not None) and roi is not None:
            raise ValueError("smoothed rotations and dynamics run on the whole mesh: give no roi with them")
        if init is not None:
            from .arap import STARTS
            check_choice(init, STARTS, "init")
        #: the start of a solve given none: None / "rest" (the rest pose) or "rotations"
        #: (rotation-aware linear editing with this editor's kernel, issue 22)
        self.init = init
        if kernel is not None and not is_kernel(kernel):
            raise TypeError(f"kernel must serve the kernel protocol (arap_gle.kernels.protocol: "
                            f"n, null_space, columns, block, apply), got {type(kernel).__name__}")
        step = resolve_step(step, kernel)
        if dynamics is not None and (gamma or (step == "correction" and kernel is not None)):
            # the correction step's u(R) and kernel are the static operator's A⁺; the time
            # step's solve is (A + βM)⁻¹: exact only with the default kernel (classic ARAP
            # dynamics), or in a subspace, whose small system takes the inertia (β BᵀMB)
            raise ValueError("the editor's dynamics take hard handles (gamma = 0) and either the exact "
                             "gradient kernel (the default) with the correction step, or a kernel "
                             "with a basis with step='subspace' (the inertia joins its small system)")
        if kernel is None and step == "subspace":
            from ..kernels.spectral import SpectralKernel
            kernel = SpectralKernel(mesh, min(100, mesh.n if roi is None else roi.n), "gradient",
                                    roi=roi)
        elif kernel is None:
            from ..kernels.exact import ExactKernel
            kernel = ExactKernel(mesh, "gradient", roi=roi)
        if getattr(kernel, "n", mesh.n) != mesh.n:
            raise ValueError(f"kernel is for {kernel.n} vertices, mesh has {mesh.n}")
        check_kernel_roi(kernel, roi, "the editor")
        gamma = check_gamma(gamma)
        accelerate = check_accelerate(accelerate)
        self.mesh, self.kernel, self.gamma = mesh, kernel, gamma
        self.roi = roi
        #: where the iteration runs: the mesh, or the ROI's domain (local ids)
        self.domain = mesh if roi is None else roi.domain
        #: the kernel on the domain's ids (the ROI kernel's local one)
        self.local_kernel = kernel if roi is None else kernel.local
        self.accelerate = accelerate
        self.null_space = bool(null_space)
        energy = default_energy(mesh, energy)
        self._energy_kind = energy
        self.energy_name = energy
        self.energy = arap_energy(mesh, energy) if roi is None else roi_arap_energy(roi, energy)
        with count_factorizations() as made:
            self.poisson = poisson_solver(self.domain)
        self.step = step
        self.subspace = None
        if step == "subspace":
            local = getattr(self.local_kernel, "has_local_basis", False)
            if lifted is None:
                lifted = 0 if local else 30
            if handle_functions is None:
                handle_functions = () if local else HANDLE_FUNCTIONS
            lifted = check_number(lifted, "lifted", lo=0, integer=True)
            if isinstance(handle_functions, str):
                handle_functions = (handle_functions,)
            #: the handle-independent part of the subspace (basis, lifted functions)
            self.subspace = SubspaceBuilder(self.domain, self.local_kernel, self.poisson,
                                            lifted=int(lifted),
                                            handle_functions=tuple(handle_functions),
                                            rank=subspace_rank,
                                            region_size=None if not region_size else
                                            check_number(region_size, "region_size", lo=1,
                                                         integer=True))
            self.subspace.fixed_groups = self.fixed_groups == "boundary"
        #: subspace step: rounds of enrichment per handle set (:meth:`SubspaceStep.enrich`)
        #: and the relative energy change below which a run adds one
        self.enrich = check_number(enrich, "enrich", lo=0, integer=True)
        self.enrich_tol = check_number(enrich_tol, "enrich_tol", lo=0)
        self._N = self.domain.null_space
        self._MN = self.domain.mass[:, None] * self._N
        self._problem = None  # the global step of the prepared handle set
        self._key = None
        #: the inner editor on the ROI without the fixed groups (``fixed_groups="boundary"``,
        #: classic ARAP): ``(fixed vertices, editor)`` of the last fixed set, or ``None``
        self._boundary = None
        #: the editor that ran the last :meth:`begin`: this one or the inner boundary editor
        self.last_editor = self
        #: memory allowed for the kernel columns K[:, H] kept per handle set (bytes)
        self.column_budget = 2**28
        #: observable costs: handle sets seen, n×n factorisations made by this editor
        self.stats = {"handle_sets": 0, "nxn_factorizations": made.count, "gle_factorizations": 0}

    #: a run whose global step minimises no energy stops as diverging when a vertex moves
    #: more than this many bounding-box diagonals in one iteration (after the first)
    max_move = 1.0

    @property
    def minimizes(self) -> bool:
        """Whether the global step minimises the ARAP energy (plus the soft-constraint
        penalty) for fixed rotations: the subspace step, and the correction step with the
        exact gradient kernel. Such runs stop on the energy tolerance; the others on the
        vertex moves (module docstring)."""
        return self.step == "subspace" or bool(self.local_kernel.gradient_inverse and self.null_space)

    # ---------------------------------------------------------------- handles
    def reset(self):
        """Forget the prepared handle set (and the kernel's kept columns, if it keeps any;
        and the inner editor of fixed groups): the next :meth:`solve` starts cold, as for a
        handle set never seen."""
        self._problem, self._key = None, None
        self._boundary = None
        self.last_editor = self
        self.local_kernel.clear_columns()

    @property
    def global_step(self) -> "GlobalStep | None":
        """The global step of the prepared handle set (:meth:`set_handles`), or ``None``;
        after an edit with fixed groups as the boundary, the inner editor's
        (:attr:`last_editor`)."""
        if self.last_editor is not self:
            return self.last_editor.global_step
        return self._problem

    def set_handles(self, handles, weights=None, targets=None) -> "GlobalStep":
        """Prepare the global step (:class:`GlobalStep`) for a handle set (mesh ids; done by
        :meth:`solve` when needed) and return it. With an ROI its ``H`` are the handles'
        local ids. ``targets`` (l, 3), optional: the subspace step then knows the regions
        at rest (``fixed_groups="boundary"``) and gives them no functions (it finds them
        out, and rebuilds, when they move later)."""
        H = check_handle_ids(handles, self.kernel.n)
        w = check_weights(weights, H.size)
        self.last_editor = self
        rest = None
        if targets is not None and self.step == "subspace" and self.fixed_groups == "boundary":
            T = np.asarray(targets, dtype=np.float64)
            if getattr(self.mesh, "input_dim", 3) == 2 and T.ndim == 2 and T.shape[1] == 2:
                T = np.hstack([T, np.zeros((T.shape[0], 1))])  # a mesh given as n x 2, as solve's
            rest = at_rest(self.mesh.V, H, T, self.mesh.bbox_diagonal)
        key = (H.tobytes(), w.tobytes(), None if rest is None else rest.tobytes())
        if key == self._key:
            return self._problem
        with count_factorizations() as made:
            if self.step == "subspace":
                h = H if self.roi is None else self.roi.to_local(H)
                self._problem = self.subspace.step(h, w, self.gamma, handles=H, rest=rest)
            elif self._eliminate(H):
                self._problem = Elimination(self, H, w)
            else:
                self._problem = CorrectionStep(
                    GLEProblem(self.kernel, H, self.gamma, w, self.null_space), self.poisson,
                    self._N, self._MN, fuse=bool(self.local_kernel.gradient_inverse and self.null_space),
                    column_budget=self.column_budget)
                self.stats["gle_factorizations"] += 1
        self.stats["nxn_factorizations"] += made.count
        self.stats["handle_sets"] += 1
        self.stats["global_step"] = self._problem.name
        self._key = key
        return self._problem

    #: from this many hard handles on, the exact gradient kernel's global step is made by
    #: eliminating the handles (a factorisation of A_ff per handle set, as classic ARAP and
    #: libigl do) instead of the l × l GLE system: the same step, but O(n) memory and no
    #: O(l³) dense factorisation (measured at 164k vertices with a 9,686-vertex cap as
    #: handles: 471 s and 3.8 GB through the GLE system)
    elimination_handles = 1000

    def _eliminate(self, H) -> bool:
        """Whether :meth:`set_handles` takes the elimination path (:class:`Elimination`):
        the exact gradient kernel at γ = 0 with many handles, or with a GLE system that would
        not fit the memory budget."""
        if not (self.local_kernel.gradient_inverse and self.gamma == 0 and self.null_space):
            return False
        if H.size >= self.elimination_handles:
            return True
        l = H.size + self._N.shape[1]
        return 8.0 * 4 * l * l > budget_bytes()

    # ------------------------------------------------------------------ steps
    def reconstruct(self, R, like):
        """``u(R)``: ``A u = b(R)`` (with an ROI the Dirichlet problem
        ``A_RR u = b_R − A_{R,fixed} V_fixed``, on local ids); its free translation (per
        component that has one) is set to that of ``like`` so that kernels without
        unpenalised constants see a stable frame."""
        u = self.poisson.solve(self.energy.rhs(R), project=True)
        if self._N.shape[1]:
            u += self._N @ (self._MN.T @ like)
        return u

    def solve(self, handles, targets, iterations=100, tol=1e-6, init=None, weights=None) -> EditResult:
        """Edit: move ``handles`` to ``targets``.

        Parameters
        ----------
        handles : (l,) array_like of int
        targets : (l, 3) array_like of float
        iterations : int ≥ 0
            Maximum local/global iterations (a negative count is a ``ValueError``).
        tol : float
            Stop when the relative change of the objective (ARAP energy, plus the
            soft-constraint term when γ > 0) is at most ``tol`` (for a global step that
            minimises no energy, :attr:`minimizes` false: the largest vertex move, of the
            bounding-box diagonal).
        init : (n, 3), "rest" or "rotations", optional
            Warm start (default: the editor's ``init``, else the rest pose); its handle rows
            are set to the targets. ``"rotations"``: rotation-aware linear editing with the
            editor's kernel (:func:`~arap_gle.methods.rotation_editing.rotation_start`).
        weights : (l,), optional
            Handle weights of the soft constraints.

        Returns
        -------
        EditResult
            ``energies`` (ARAP energy per iteration), ``residuals`` (handle residual per
            iteration), ``moves`` (largest vertex move per iteration, relative to the
            bounding-box diagonal), ``stop`` (why it ended, :data:`arap_gle.result.STOPS`),
            ``converged``, ``failed`` and ``reason`` (in words). A failed run's ``U`` is its
            best iterate (module docstring).
        """
        return self.begin(handles, targets, iterations=iterations, tol=tol, init=init,
                          weights=weights).run()

    def begin(self, handles, targets, iterations=None, tol=1e-6, init=None, weights=None) -> "EditRun":
        """Start an edit without iterating: an :class:`EditRun` whose ``step`` advances it
        (by iterations or by a time budget) and ``result`` reports it, up to
        ``iterations`` in all (``None``: no limit). ``solve`` is ``begin(...).run()``; an
        interactive caller steps it a little per frame."""
        if iterations is None:
            iterations = sys.maxsize
        check_number(iterations, "iterations", lo=0, integer=True)
        if self.dynamics is not None:
            # one time step: the exact kernel's correction step is classic ARAP's global
            # step, which with inertia is the implicit step's solve (methods.dynamics);
            # hard handles: weights play no role, but must be valid as on every path
            H, _ = check_handles(self.mesh, handles, targets)
            check_weights(weights, H.size)
            if self.step == "subspace":
                from .subspace_dynamics import subspace_dynamics_run
                return subspace_dynamics_run(self, handles, targets, int(iterations), tol,
                                             self.init if init is None else init, trigger=EnrichTrigger)
            return arap_run(self.mesh, handles, targets, self.smooth or self.energy_name, int(iterations),
                            tol, self.init if init is None else init, self.accelerate,
                            dynamics=self.dynamics, smooth_weight=self.smooth_weight)
        inner = self._boundary_edit(handles, targets, weights)
        if inner is not None:
            ed, H, C, fix = inner
            self.last_editor = ed
            seen = ed.stats["nxn_factorizations"] if ed.stats["handle_sets"] else 0
            run = BoundaryRun(ed.begin(H[~fix], C[~fix], iterations=iterations, tol=tol, init=init),
                              self.mesh, H, fix)
            # this editor's stats say what ran: the inner editor's step and factorisations
            self.stats["handle_sets"] += 1
            self.stats["nxn_factorizations"] += ed.stats["nxn_factorizations"] - seen
            self.stats["global_step"] = ed.stats.get("global_step")
            self.stats["boundary"] = int(ed.roi.fixed.size)
            return run
        self.last_editor = self
        return EditRun(self, handles, targets, int(iterations), tol, init, weights)

    #: fixed groups (``fixed_groups="boundary"``) of at least this many connected vertices
    #: become the boundary of classic ARAP's edit: one factorisation of the rest per fixed
    #: set, where smaller groups cost a few kernel columns (point handles stay handles)
    boundary_size = REGION_SIZE

    def boundary_applies(self) -> bool:
        """Whether fixed groups become the ROI's boundary here: ``fixed_groups="boundary"``
        and classic ARAP (the exact gradient kernel, γ = 0, the correction step), where hard
        constraints and Dirichlet values are the same problem."""
        # not with smoothed rotations or dynamics: their energies run on the whole mesh
        return (self.fixed_groups == "boundary" and self.step == "correction" and self.gamma == 0
                and self.null_space and bool(self.local_kernel.gradient_inverse)
                and not self.smooth and self.dynamics is None)

    def fixed_handles(self, handles, targets) -> np.ndarray:
        """(l,) bool for validated ``handles`` and ``targets``: the handles of fixed groups
        (connected, at least :attr:`boundary_size` vertices, targets at rest:
        :func:`~arap_gle.handles.fixed_groups`)."""
        from .subspace import handle_groups
        H = np.asarray(handles, dtype=np.int64)
        rest = at_rest(self.mesh.V, H, targets, self.mesh.bbox_diagonal)
        if not rest.any():
            return rest
        return fixed_groups(handle_groups(self.mesh.A, H), rest, self.boundary_size)

    def _boundary_edit(self, handles, targets, weights):
        """``(editor, H, C, fixed)`` of the inner editor on the ROI without the fixed groups,
        the validated handles and targets and which of them are fixed, or ``None`` when fixed groups stay handles here (nothing fixed,
        nothing moving, or not :meth:`boundary_applies`)."""
        if not self.boundary_applies():
            return None
        H, C = check_handles(self.mesh, handles, targets)
        check_weights(weights, H.size)  # they play no role at γ = 0, but must be valid
        fix = self.fixed_handles(H, C)
        if not fix.any() or fix.all():
            return None
        F = np.sort(H[fix])
        if self._boundary is None or not np.array_equal(self._boundary[0], F):
            from ..kernels.exact import ExactKernel
            from ..mesh.roi import ROI
            inside = np.ones(self.mesh.n, bool)
            if self.roi is not None:
                inside[:] = False
                inside[self.roi.vertices] = True
            inside[F] = False
            roi = ROI(self.mesh, np.flatnonzero(inside))
            ed = Editor(self.mesh, ExactKernel(self.mesh, "gradient", roi=roi),
                        energy=self._energy_kind, accelerate=self.accelerate, roi=roi,
                        step="correction", init=self.init, fixed_groups="handles")
            ed.column_budget, ed.elimination_handles = self.column_budget, self.elimination_handles
            ed.max_move = self.max_move
            self._boundary = (F, ed)
        return self._boundary[1], H, C, fix


@runtime_checkable
class GlobalStep(Protocol):
    """The editor's global step for one handle set (module docstring).

    Attributes
    ----------
    name : str
        What it solves with (``editor.stats["global_step"]``): ``"elimination"``,
        ``"subspace"``, or the GLE system's solver (``"lu"``, ``"coefficient space"``,
        ``"least squares"``).
    handles : (l,) mesh ids of the handles; H : (l,) their rows of the iterate (local ids
        with an ROI); w : (l,) their weights
    """

    name: str
    handles: np.ndarray
    H: np.ndarray
    w: np.ndarray

    def step(self, b, C, U) -> np.ndarray:
        """(m, 3) new positions for the right-hand side ``b`` (m, 3) of the current
        rotations (``A u = b``), the targets ``C`` (l, 3) and the current iterate ``U``."""


class CorrectionStep:
    """The correction global step (module docstring, 2.–3.) for one handle set: ``u(R)``
    from the domain's Poisson factorisation, then the GLE correction ``K[:, H] a + N c`` of
    the handle residual ``C − u_H`` with ``problem`` (a :class:`~arap_gle.gle.GLEProblem`).

    ``K[:, H]`` is kept once it pays for itself: exact kernels then apply it as one n×l
    product instead of solves, and the gradient kernel (``fuse``) fuses the reconstruction
    with the correction (``u_H = K[:, H]ᵀ b``, ``U = K (b + Sᵀa) + N c``: one solve per
    iteration instead of two). Computing the columns costs l back-substitutions (l/3
    iterations' worth of 3-column solves), so they are made right away only when they are
    kept already, and otherwise after l/3 iterations on this handle set, which is never
    more than twice the cheaper of the two choices (a new handle set and its first
    iterations then need only ``K[H, H]``). Columns larger than ``column_budget`` bytes
    are never kept.
    """

    def __init__(self, problem, poisson, N, MN, fuse=False, column_budget=2**28):
        self.problem = problem
        self.name = problem.solver
        self.handles, self.H, self.w = problem.handles, problem.H, problem.w
        self.kernel = problem.kernel  # the kernel on the iterate's ids
        self._ps, self._N, self._MN = poisson, N, MN
        self._fuse, self._budget = bool(fuse), column_budget
        self._KH, self._fused, self._steps = None, False, 0

    @property
    def columns_kept(self) -> bool:
        """Whether ``K[:, H]`` is kept (from now on every step uses it)."""
        return self._KH is not None

    def _keep_columns(self):
        ker, H = self.kernel, self.H
        if self._KH is not None or not ker.solves or ker.n * H.size * 8 > self._budget:
            return
        if ker.has_columns(H) or 3 * self._steps >= H.size:
            self._KH = ker.columns(H)
            self._fused = self._fuse

    def step(self, b, C, U) -> np.ndarray:
        self._keep_columns()
        self._steps += 1
        prob, H, N, ps, KH = self.problem, self.H, self._N, self._ps, self._KH
        if self._fused:
            shift = self._MN.T @ U  # keep the current translation of every component
            uH = KH.T @ b + N[H] @ shift
            a, c = prob.coefficients(C - uH)
            y = b.copy()
            np.add.at(y, H, a)
            out = ps.solve(ps.project_rhs(y), project=True)
            if c.shape[0] != N.shape[1]:  # the problem dropped handle-free components
                return out + N @ shift + prob.N @ c
            return out + N @ (shift + c) if N.shape[1] else out
        # u(R), its free translation (per component that has one) that of U, so that kernels
        # without unpenalised constants see a stable frame (Editor.reconstruct)
        u = ps.solve(b, project=True)
        if N.shape[1]:
            u += N @ (self._MN.T @ U)
        if KH is not None:
            a, c = prob.coefficients(C - u[H])
            return u + KH @ a + (prob.N @ c if prob.k0 else 0.0)
        if self.kernel.solves:
            # exact kernel before its columns pay off: K[:, H] a by solves
            a, c = prob.coefficients(C - u[H])
            return u + self.kernel.apply(H, a) + (prob.N @ c if prob.k0 else 0.0)
        return u + prob.solve_local(C - u[H])


class EnrichTrigger:
    """When a subspace run enriches its span (``Editor(enrich=, enrich_tol=)``,
    :meth:`~arap_gle.methods.subspace.SubspaceStep.enrich`): a round is due once the run's
    relative energy change falls to ``max(enrich_tol, ENRICH_ADAPT × the last round's
    shortfall)``, at most ``editor.enrich`` rounds per handle set, and none once a round's
    shortfall (:attr:`SubspaceStep.gap`) is at most :data:`ENRICH_GAP` of the energy. Shared
    by static runs and time steps (:mod:`~arap_gle.methods.subspace_dynamics`).

    Use: :meth:`observe` as the loop's callback, :meth:`take` before a global step (True:
    enrich now), :meth:`done` after the round, :meth:`restart` for new targets."""

    def __init__(self, editor, step, c):
        self.editor, self.step, self.c = editor, step, float(c)
        self.restart()

    @staticmethod
    def applies(editor, step, tol) -> bool:
        """Runs to a tolerance only (``tol = 0`` runs the method's plain iterations, a fixed
        path), a step that can enrich, and not a kernel whose functions come with the
        handles (its edit stays in their supports)."""
        return bool(editor.enrich and float(tol) > 0 and getattr(step, "enrich", None) is not None
                    and not getattr(editor.local_kernel, "has_local_basis", False))

    def restart(self):
        self.due, self.seen, self.enough, self.frac = False, None, False, 0.0

    def observe(self, k, x, e):
        prev, self.seen = self.seen, e
        thr = max(self.editor.enrich_tol, ENRICH_ADAPT * self.frac)
        self.due = (prev is not None and self.step.rounds < self.editor.enrich and not self.enough
                    and abs(prev - e) <= thr * max(abs(prev), 1e-300))

    def take(self) -> bool:
        due, self.due = self.due, False
        return due

    def done(self):
        # the span is good enough once a full-space step would gain less than ENRICH_GAP of
        # the energy for the stalled iterate's rotations
        self.frac = self.c * self.step.gap / max(abs(self.seen), 1e-300)
        self.enough = self.frac <= ENRICH_GAP


class Elimination:
    """The exact gradient kernel's hard-constrained global step by eliminating the handles:
    ``A_ff U_f = b_f − A_fH C``, ``U_H = C`` (``f``: the domain's vertices that are not
    handles), which is what GLE with ``K = A⁺`` at γ = 0 computes (NOTES.md §4), made for
    many handles (:attr:`Editor.elimination_handles`). One factorisation of ``A_ff`` per
    handle set, kept on the domain; a :class:`GlobalStep`."""

    name = "elimination"

    def __init__(self, editor, handles, w):
        roi = editor.roi
        self.handles = handles
        self.H = handles if roi is None else roi.to_local(handles)
        self.w = w
        dom = editor.domain
        # components with no handle: held at rest (their rows are reset by EditRun too)
        self._held, held_at = hold_free(dom, self.H, np.zeros((self.H.size, 3)))
        self._rest_at = held_at[self.H.size:]
        self.free, self._fac, self._AfH = free_factor(dom, self._held)

    def step(self, b, C, U=None):
        """Positions with rows ``H`` at ``C`` minimising ``E(·, R)`` for ``A u = b`` (the
        current iterate ``U`` plays no role)."""
        U = np.empty((b.shape[0], 3))
        if self._held.size > self.H.size:
            C = np.vstack([C, self._rest_at])
        U[self._held] = C
        if self.free.size:
            U[self.free] = self._fac(b[self.free] - self._AfH @ C)
        return U


class EditRun(LoopRun):
    """One edit of an :class:`Editor` in progress (made by :meth:`Editor.begin`; the run
    protocol of :mod:`arap_gle.methods.runs`)."""

    def __init__(self, editor, handles, targets, iterations, tol, init, weights):
        ed = editor
        H, C = check_handles(ed.mesh, handles, targets)
        self.editor, self.H, self.C = ed, H, C
        init, start_rot = resolve_start(ed.mesh, H, C, ed.init if init is None else init,
                                        kernel=ed.kernel, roi=ed.roi, with_rotations=True)
        prob = ed.set_handles(H, weights, targets=C)
        self.problem = prob
        w = prob.w
        E = ed.energy
        #: an in-plane edit of a planar mesh: 2 x 2 rotations (PlanarArapEnergy), z = 0 kept
        self.planar = planar_edit(ed.mesh, C, init)
        if self.planar:
            E = arap_energy(ed.mesh, ed.energy_name, planar=True) if ed.roi is None else \
                roi_arap_energy(ed.roi, ed.energy_name, planar=True)
        if ed.smooth:
            E = smoothed_energy(E, ed.smooth, ed.smooth_weight)
        if ed.roi is None:
            U0 = initial_guess(ed.mesh, H, C, init)
            expand = None
        else:
            H = prob.H  # the handles' local ids: the loop runs on the ROI's positions
            U0 = check_init(ed.mesh, init)[ed.roi.vertices]
            U0[H] = C
            expand = E.expand

        def global_(aux):
            R, _, U = aux
            return prob.step(E.rhs(R), C, U)

        # components with no handle stay at rest bit for bit, whatever the global step
        rest = ed.domain.free_vertices(H)
        if rest.size:
            V_rest = ed.domain.V[rest]
            U0[rest] = V_rest
            step_ = global_

            def global_(aux):
                U = step_(aux)
                U[rest] = V_rest
                return U

        # the subspace step's enrichment: a run that stalls adds the full-space descent
        # direction of its iterate to the span before its next global step (runs to a
        # tolerance only: tol = 0 runs the method's plain iterations, a fixed path; not for
        # a kernel whose functions come with the handles, whose edit stays in their supports)
        callback = None
        if ed.step == "subspace" and EnrichTrigger.applies(ed, prob, tol):
            trig = EnrichTrigger(ed, prob, E.c)
            inner = global_

            def advance(X):
                return E.rhs(E.local(X)[0])

            def global_(aux):
                if trig.take():
                    R, _, U = aux
                    prob.enrich(E.rhs(R), U, advance=advance, steps=ENRICH_STEPS)
                    if ENRICH_FORGET:
                        loop.forget()
                    trig.done()
                return inner(aux)

            callback = trig.observe
            # new targets (retarget): the old targets' "span good enough" and stall history
            # say nothing about the new ones
            self._enrich_restart = trig.restart

        def local(U):
            R, S = E.local(U)
            return R, S, U

        # The GLE step minimises E(U, R) + (c/γ) Σ w_i ‖U_i − C_i‖² for fixed R, where c is
        # the energy's edge multiplicity (E = c·tr((U − u)ᵀA(U − u)) + const, NOTES.md §4).
        penalty = (E.c / ed.gamma) if ed.gamma > 0 else 0.0
        last = {}

        def objective(U, aux):
            e = E.value(U, aux[0], aux[1])
            last["arap"] = e
            if penalty:
                e += penalty * float(np.sum(w[:, None] * (U[H] - C) ** 2))
            return e

        def monitor(U, aux):
            # the loop evaluates the objective of this iterate just before; reuse its ARAP part
            return (last["arap"], float(np.linalg.norm(U[H] - C, axis=1).max()))

        if start_rot is not None and not ed.smooth:  # init="rotations": start from the global
            U0 = start_rot.global_start(E, lambda R: global_((R, None, U0)), U0)  # step of its rotations
        with count_factorizations() as made, single_threaded_blas():
            loop = LocalGlobal(U0, local, global_, objective, tol=float(tol), accelerate=ed.accelerate,
                               monitor=monitor, criterion="energy" if ed.minimizes else "moves",
                               stop_on_increase=False, scale=ed.mesh.bbox_diagonal,
                               max_move=ed.max_move, callback=callback)
        ed.stats["nxn_factorizations"] += made.count

        def info(out):
            d = {"objective": list(out.energies)}
            if ed.accelerate:
                d["accepted_accelerated_steps"] = out.accepted
            return d
        super().__init__(loop, H, C, iterations, info=info,
                         energies=lambda out: [m[0] for m in out.monitors],
                         residuals=lambda out: [m[1] for m in out.monitors],
                         expand=output_expand(ed.mesh, expand),
                         hard_scale=ed.mesh.bbox_diagonal if ed.gamma == 0 else None)

    def step(self, iterations=1, seconds=None, defer_local=False) -> int:
        with count_factorizations() as made, single_threaded_blas():
            ran = super().step(iterations, seconds, defer_local=defer_local)
        self.editor.stats["nxn_factorizations"] += made.count
        return ran

    def run(self) -> EditResult:
        with count_factorizations() as made, single_threaded_blas():
            out = super().run()
        self.editor.stats["nxn_factorizations"] += made.count
        return out

    # ------------------------------------------------------------ new targets
    #: how many times :meth:`retarget` gave this run new targets
    retargets = 0
    #: resets the subspace enrichment's per-run state for new targets (None: no enrichment)
    _enrich_restart = None

    @property
    def defers_local(self) -> bool:
        """Whether ``step(defer_local=True)`` defers the last local step (not with Anderson
        acceleration, whose accelerated iterate needs its local step at once)."""
        return self.editor.accelerate is None

    def mesh_handles(self) -> np.ndarray:
        """The run's handles as mesh vertex ids (validated, repeats merged; :attr:`H` are the
        iterate's rows, which with an ROI are local ids)."""
        roi = self.editor.roi
        return self.H if roi is None else roi.vertices[self.H]

    def same_handles(self, handles, weights=None, targets=None) -> bool:
        """Whether :meth:`retarget` applies to ``handles`` (mesh ids, as given to
        :meth:`Editor.begin`) with ``weights`` (``None``: this run's): the same handle set
        and weights, and the editor still holds this run's prepared system (it prepares one
        handle set at a time; after another one, begin a new run). ``targets``, when given,
        must be ones :meth:`retarget` takes: a planar edit's keep z = 0 (an out-of-plane edit
        is a new run); a run whose fixed groups are its boundary
        (:class:`~arap_gle.methods.boundary_run.BoundaryRun`) checks that they stay at rest."""
        try:
            H = check_handle_ids(handles, self.editor.mesh.n, repeats="allow")
        except ValueError:
            return False
        # repeats merged in order of first appearance, as check_handles does
        _, first = np.unique(H, return_index=True)
        H = H[np.sort(first)]
        mine = self.mesh_handles()
        if H.shape != mine.shape or not np.array_equal(H, mine):
            return False
        if weights is not None:
            w = np.asarray(weights, dtype=np.float64)
            if w.shape != self.problem.w.shape or not np.array_equal(w, self.problem.w):
                return False
        if targets is not None and self.planar:
            C = np.asarray(targets)
            if C.ndim == 2 and C.shape[1] >= 3 and np.any(C[:, 2]):
                return False  # retarget refuses it: the viewer begins a 3-D run instead
        return self.editor.global_step is self.problem

    def retarget(self, targets, handles=None, weights=None) -> None:
        """Move the run's handles to new ``targets`` and go on from the current iterate.

        The same handle set (and weights) is kept, so nothing is factored or prepared; the
        loop restarts (:meth:`solvers.local_global.LocalGlobal.restart`): it keeps the
        current positions and their last rotations (a deferred local step is made first,
        for the old targets), forgets the Anderson history and any stop, and the next
        iteration's global step moves the handles to the new targets. A finished run goes on
        again: its result's traces (energies, residuals to the new targets, moves) and
        ``iterations`` start afresh, and the iteration limit counts from here, as for a run
        begun at the current positions (which would first make their local step and set the
        handles to the targets; here the first global step does). :attr:`retargets` counts
        the calls.

        Parameters
        ----------
        targets : (l, 3) array_like of float
            One row per handle of the run (:meth:`mesh_handles`'s order), or per entry of
            ``handles`` when given.
        handles : (l,) array_like of int, optional
            The handles as given to :meth:`Editor.begin` (repeats allowed, as there); they
            must be this run's.
        weights : (l,) array_like, optional
            Must be this run's (default: they are).

        Raises
        ------
        HandleError
            Targets of the wrong shape (the message names the expected and the given
            shape), not numbers or not finite; handles or weights other than the run's.
        ValueError
            The editor has prepared another handle set since this run began.

        Nothing changes when it raises.
        """
        from ..errors import HandleError

        mesh = self.editor.mesh
        mine = self.mesh_handles()
        if handles is None:
            _, C = check_handles(mesh, mine, targets)
        else:
            H, C = check_handles(mesh, handles, targets)
            if H.shape != mine.shape or not np.array_equal(H, mine):
                raise HandleError(f"retarget keeps the run's handle set ({mine.size} handles); "
                                  f"these handles differ (begin a new run for them)")
        if weights is not None:
            w = check_weights(weights, mine.size)
            if not np.array_equal(w, self.problem.w):
                raise HandleError("retarget keeps the run's handle weights; these differ (begin a "
                                  "new run for them)")
        if self.planar and np.any(C[:, 2]):
            raise HandleError("this run is a planar edit (2 x 2 rotations): its targets keep z = 0; "
                              "begin a new run for an out-of-plane edit")
        if self.editor.global_step is not self.problem:
            raise ValueError("the editor has prepared another handle set since this run began: "
                             "begin a new run (retarget changes only the targets)")
        with single_threaded_blas():
            # first finishes a deferred local step (for the old targets); the traces and the
            # iteration count then start afresh, so the limit counts from here
            self.loop.restart(new_trace=True)
        if self._enrich_restart is not None:
            self._enrich_restart()
        # The global step, objective, monitor and result() all read this one array (the run's
        # own copy made by check_handles): updated in place, they see the new targets.
        self.C[...] = C
        self.retargets += 1
