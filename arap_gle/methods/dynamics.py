"""ARAP dynamics: ARAP as an implicit elastic time integrator (libigl's ``with_dynamics``).

One time step from positions ``U_t`` with velocity ``v_t`` (``U_t − U_{t−1} = h v_t``: the
previous two positions) minimises over ``u`` and the rotations ``R``

    J(u, R) = k E(u, R) + (1 / 2h²) ‖u − ũ‖²_M − ⟨f, u⟩,     ũ = U_t + h v_t = 2U_t − U_{t−1},

with ``E = ½ uᵀ A u − uᵀ b(R) + const`` the ARAP energy in libigl's normalisation (this
project's :class:`~arap_gle.methods.arap_energy.ArapEnergy` value is ``2c E``), ``M`` the lumped
mass matrix, ``f`` (n, 3) the external forces (``f_ext``, plus ``M g`` for a gravity ``g``),
``k`` the stiffness and ``h`` the time step. Local steps fit ``R`` as in static ARAP; the
global step is the hard-constrained solve

    (A + β M)_ff u_f = b_f(R) + β (M ũ)_f + f_f / k − A_fH C,      β = 1 / (k h²),

so both steps minimise ``J`` (it never increases with plain iterations) and with ``h = ∞``
(β = 0, no inertia) and no forces the step *is* static ARAP. After the step ``v ← (u − U_t)/h``.

libigl (``arap.cpp``) writes the same step as ``(A + M/ym) u = b + (M/ym)(U_t + h v) + (h²/ym) f``:
libigl's ``(h, ym)`` is this module's ``(h, k = ym / h²)`` (:meth:`Dynamics.from_libigl`),
and the tests compare the two step by step.

The reported energy of an iterate is ``2c J / k`` (``c`` the energy's edge multiplicity): the
ARAP energy the static methods report, plus the inertia and force terms in its units.

**With a GLE kernel** (``Editor(mesh, SpectralKernel(...), step="subspace", dynamics=d)``,
:func:`~arap_gle.methods.subspace_dynamics.subspace_dynamics_run`): for fixed ``R`` the time
step minimises ``uᵀ(A + βM)u − 2uᵀ(b(R) + βMũ + f/k)`` (times ``c``), so over the editor's subspace
``u = V + B c`` the inertia only adds ``β BᵀMB`` to the small system's stiffness (``β I`` in
its M-orthonormal coordinates when the dynamics' masses are the mesh's) and ``β BᵀMV`` to its
offset: no n × n solve per iteration, local and global steps still minimise ``J`` (it never
increases), and with the full eigenbasis the step is the exact one iterate by iterate
(tests/test_dynamics_subspace.py). The correction step stays exact-kernel only: its ``u(R)``
and kernel columns are the static operator's ``A⁺``, and the time step's is ``(A + βM)⁻¹``.
"""
from __future__ import annotations

import math

import igl
import numpy as np
import scipy.sparse as sp

from solvers.cholesky import cholesky
from solvers.dirichlet import hard_solve
from solvers.local_global import LocalGlobal

from ..cache import array_key, memo
from ..validate import check_accelerate, check_choice
from .runs import LoopRun

__all__ = ["Dynamics", "MASSES", "dynamics_run"]

#: the lumped mass matrices ``Dynamics(mass=...)`` takes (libigl's ``massmatrix`` types)
MASSES = ("voronoi", "barycentric")


class Dynamics:
    """The time integration of ARAP dynamics and its state (module docstring).

    A ``Dynamics`` carries the simulation: ``arap(mesh, H, C, dynamics=d)`` (or an
    :class:`~arap_gle.Editor` made with ``dynamics=d``) makes one time step from ``d``'s
    positions and velocity and advances them; the frames of a scene are its time steps.

    Parameters
    ----------
    h : float > 0
        Time step (``math.inf``: no inertia, every step is static ARAP).
    mass : {"voronoi", "barycentric"}
        The lumped mass matrix (``igl.massmatrix``; libigl's dynamics use Voronoi on
        triangles). Voronoi is the mesh's own ``M`` on the cotangent Laplacian.
    f_ext : (n, 3) array_like, optional
        External force on every vertex ((n, 2) on a mesh given as n x 2).
    gravity : (3,) array_like, optional
        An acceleration: adds the force ``M g`` (each vertex's mass times ``g``).
    stiffness : float > 0
        ``k``, the weight of the ARAP energy against inertia and forces (default 1).

    Attributes
    ----------
    U : (n, 3) ndarray or None
        Positions at the current time (``None``: the rest pose, before the first step).
    velocity : (n, 3) ndarray or None
        Velocity (``None``: at rest).
    steps : int
        Time steps made.

    Examples
    --------
    A bar held at one end sags under gravity, step by step:

    >>> import numpy as np, arap_gle
    >>> mesh = arap_gle.shapes.bar((4.0, 1.0, 1.0), (8, 2, 2))
    >>> H = np.flatnonzero(mesh.V[:, 0] == mesh.V[:, 0].min())
    >>> d = arap_gle.Dynamics(0.1, gravity=[0, 0, -9.8], stiffness=50.0)
    >>> z = [arap_gle.arap(mesh, H, mesh.V[H], dynamics=d).U[:, 2].min() for _ in range(3)]
    >>> d.steps, bool(z[0] > z[1] > z[2])
    (3, True)
    """

    def __init__(self, h, mass="voronoi", f_ext=None, gravity=None, stiffness=1.0):
        h = float(h)
        if not (h > 0) or math.isnan(h):
            raise ValueError(f"the time step h must be positive, got {h!r}")
        k = float(stiffness)
        if not (k > 0 and math.isfinite(k)):
            raise ValueError(f"stiffness must be positive and finite, got {stiffness!r}")
        self.h, self.stiffness = h, k
        self.mass = check_choice(mass, MASSES, "mass")
        self.f_ext = None if f_ext is None else np.array(f_ext, dtype=np.float64)
        if self.f_ext is not None and (self.f_ext.ndim != 2 or not np.all(np.isfinite(self.f_ext))):
            raise ValueError(f"f_ext must be a finite (n, 3) array, got shape {self.f_ext.shape}")
        self.gravity = None if gravity is None else np.array(gravity, dtype=np.float64).reshape(-1)
        if self.gravity is not None and (self.gravity.size not in (2, 3) or not np.all(np.isfinite(self.gravity))):
            raise ValueError(f"gravity must be a finite 3-vector, got {gravity!r}")
        self.reset()

    @classmethod
    def from_libigl(cls, h, ym=1.0, **kw) -> "Dynamics":
        """The integration libigl's ``ARAPData`` makes with ``with_dynamics``, time step ``h``
        and its ``ym`` (default 1): stiffness ``ym / h²`` (module docstring)."""
        return cls(h, stiffness=float(ym) / float(h) ** 2, **kw)

    def reset(self):
        """Back to the rest pose, at rest."""
        self.U = None
        self.velocity = None
        self.steps = 0

    @property
    def beta(self) -> float:
        """``β = 1 / (k h²)``, the inertia's weight in the global step (0 for ``h = ∞``)."""
        return 0.0 if math.isinf(self.h) else 1.0 / (self.stiffness * self.h ** 2)

    def masses(self, mesh) -> np.ndarray:
        """(n,) the lumped masses of ``mesh`` (``mass``; on a tet mesh libigl's tet masses of
        that type)."""
        from ..mesh.tetmesh import is_tet_mesh
        tets = is_tet_mesh(mesh)
        if not tets and self.mass == "voronoi" and getattr(mesh, "laplacian", "cotan") == "cotan":
            return mesh.mass
        kind = igl.MASSMATRIX_TYPE_VORONOI if self.mass == "voronoi" else igl.MASSMATRIX_TYPE_BARYCENTRIC
        return memo(mesh, ("dynamics_mass", self.mass),
                    lambda: igl.massmatrix(mesh.V, mesh.T if tets else mesh.F, kind).diagonal().copy())

    def forces(self, mesh) -> np.ndarray:
        """(n, 3) ``f``: ``f_ext`` plus ``M g``."""
        f = np.zeros((mesh.n, 3))
        if self.f_ext is not None:
            F = self.f_ext
            if F.shape[0] != mesh.n or F.shape[1] not in (2, 3):
                raise ValueError(f"f_ext has shape {F.shape}; the mesh has {mesh.n} vertices: expected "
                                 f"({mesh.n}, 3)")
            f[:, :F.shape[1]] += F
        if self.gravity is not None:
            f[:, :self.gravity.size] += self.masses(mesh)[:, None] * self.gravity
        return f

    def start(self, mesh) -> np.ndarray:
        """(n, 3) the positions at the current time."""
        return mesh.V.copy() if self.U is None else self.U.copy()

    def predicted(self, mesh) -> np.ndarray:
        """(n, 3) ``ũ = U_t + h v_t`` (the rest pose before the first step)."""
        U = self.start(mesh)
        if self.velocity is not None and not math.isinf(self.h):
            U += self.h * self.velocity
        return U

    def advance(self, U_new, mesh=None) -> None:
        """End a time step at ``U_new`` (n, 3): ``v ← (U_new − U_t) / h``, ``U_t ← U_new``."""
        U_new = np.array(U_new, dtype=np.float64)
        if U_new.shape[1] == 2:
            U_new = np.hstack([U_new, np.zeros((U_new.shape[0], 1))])
        U0 = self.U if self.U is not None else (U_new if mesh is None else mesh.V)
        self.velocity = np.zeros_like(U_new) if math.isinf(self.h) else (U_new - U0) / self.h
        self.U = U_new
        self.steps += 1

    def __repr__(self):
        return (f"Dynamics(h={self.h!r}, mass={self.mass!r}, stiffness={self.stiffness!r}, "
                f"steps={self.steps})")


def _dynamic_factor(mesh, H, beta, mass, masses):
    """``(free, factor of (A + βM)_ff, A_fH)``, kept on the mesh per (handles, β, mass)."""
    def make():
        free = np.setdiff1d(np.arange(mesh.n), H)
        Q = (mesh.A + beta * sp.diags(masses)).tocsc()
        return free, cholesky(Q[free][:, free]), mesh.A[free][:, H].tocsr()
    return memo(mesh, ("arap_dynamic_factor", array_key(H), float(beta), mass), make)


def dynamics_run(mesh, E, H, C, x0, d: Dynamics, iterations, tol, accelerate, expand=None,
                 static_factor=None, global_step=None, callback=None) -> LoopRun:
    """One time step of ``d`` as a run (:class:`~arap_gle.methods.runs.LoopRun`): local/global
    iterations of ``J`` (module docstring) from ``x0`` with rows ``H`` held at ``C``; ``d``
    advances when the run's :meth:`result` is taken (``run()`` included). ``static_factor``
    (``(mesh, H) → (free, factor of A_ff, A_fH)``, static ARAP's kept one) serves ``h = ∞``.
    ``global_step`` (``((n, 3) b', (n, 3) U) → (n, 3) positions``, optional): the minimiser
    of ``uᵀ(A + βM)u − 2uᵀb'`` with the handles at ``C`` some other way (the subspace's,
    :func:`~arap_gle.methods.subspace_dynamics.subspace_dynamics_run`; ``U`` is the iterate
    whose rotations made ``b'``), instead of the factorisation of ``(A + βM)_ff``.
    ``callback`` (``(k, x, J)``, optional) is called after every accepted iterate."""
    accelerate = check_accelerate(accelerate)
    beta = d.beta
    m = d.masses(mesh)
    ut = d.predicted(mesh)
    f = d.forces(mesh)
    if getattr(mesh, "input_dim", 3) == 2 and np.any(f[:, 2]):
        # its results are n x 2 (mesh.output): the z motion would be dropped, as the
        # static edits refuse targets off the plane (check_handles)
        raise ValueError(f"{mesh.name} is a planar mesh (n x 2 vertices): the dynamics' forces "
                         "have z components (gravity or f_ext), which would move it out of its "
                         "plane; give in-plane forces, or the vertices as n x 3 with z = 0")
    k, c = d.stiffness, E.c
    extra = beta * (m[:, None] * ut) + f / k
    local = E.local
    if global_step is not None:
        def local(x):
            R, S = E.local(x)
            return R, S, x

        def global_(aux):
            return global_step(E.rhs(aux[0]) + extra, aux[2])
    else:
        if beta == 0.0 and static_factor is not None:
            free, fac, A_fH = static_factor(mesh, H)
        else:
            free, fac, A_fH = _dynamic_factor(mesh, H, beta, d.mass, m)
        solve = hard_solve(x0, H, C, free, fac, A_fH @ C)

        def global_(aux):
            return solve(E.rhs(aux[0]) + extra)

    def objective(x, aux):
        e = E.value(x, aux[0], aux[1])
        if beta:
            e += c * beta * float(np.sum(m[:, None] * (x - ut) ** 2))
        if np.any(f):
            e -= 2.0 * c / k * float(np.sum(f * x))
        return e

    loop = LocalGlobal(x0, local, global_, objective, tol=tol, accelerate=accelerate,
                       scale=mesh.bbox_diagonal, callback=callback)
    # hard handles: a step that ends with one off its target is failed ('handles-missed')
    run = _StepRun(loop, H, C, iterations, expand=expand, hard_scale=mesh.bbox_diagonal)
    run.dynamics, run.mesh = d, mesh
    return run


class _StepRun(LoopRun):
    """A time step in progress: its result advances the integration once."""

    _advanced = False

    def result(self):
        out = super().result()
        if not self._advanced and self.done:
            self.dynamics.advance(self.loop.x, self.mesh)
            self._advanced = True
            out.info = {**out.info, "time_step": self.dynamics.steps}
        return out

