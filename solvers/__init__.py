"""Numerical building blocks of arap-gle that know nothing about meshes.

- :mod:`solvers.backends`: which factorisation libraries are usable (CHOLMOD, qdldl detected here).
- :mod:`solvers.cholesky`: sparse Cholesky factorisations behind one interface, and the
  count of n×n factorisations.
- :mod:`solvers.triangular`: a lower Cholesky factor with its elimination tree: forward
  solves of sparse right-hand sides, blocks of the inverse.
- :mod:`solvers.ldlt`: Sylvester inertia of ``S − σI`` by sparse LDLᵀ, for many shifts.
- :mod:`solvers.eigen`: smallest generalised eigenpairs of sparse pencils (a package:
  dense path, spectrum slicing, block Lanczos, components, checks).
- :mod:`solvers.diffusion_wavelets`: Coifman–Maggioni diffusion wavelets (exact, dense).
- :mod:`solvers.diffusion_wavelets_sparse`: the same levels and kernels for large n.
- :mod:`solvers.rotations`: batched closest rotations (the ARAP local step).
- :mod:`solvers.rotation_kernels`: the per-matrix kernels behind it (quaternion, polar
  Newton, Jacobi).
- :mod:`solvers.local_step`: the fused local step (covariances + rotations, ``b(R)``) of a
  covariance scatter matrix.
- :mod:`solvers.local_global`: the local/global loop with Anderson acceleration.
- :mod:`solvers.subspace`: the constrained quadratic over a subspace given in blocks (the
  editor's subspace step).
- :mod:`solvers.dense`: tall basis × few vectors at the speed of reading the basis.
- :mod:`solvers.block_passes`: the same for a basis stored as blocks, some of them weighted
  by a row weight (the region subspace's ``ψ∘F``, never formed), serial or parallel with the
  same bits.
- :mod:`solvers.gram`: Gram matrices over a subset of rows (a handle set's region set-up).
- :mod:`solvers.threads`: BLAS threads (threadpoolctl) around many small solves, and
  the OpenMP spin count of numba's parallel loops.

The benchmarks of these are in :mod:`arap_gle.bench` (``arap-gle bench ...``).
"""
from . import threads as _threads  # noqa: F401  (first: sets the OpenMP spin count)
from .backends import available_backends, has_cholmod
from .cholesky import Factor
from .rotations import closest_rotations

__all__ = ["Factor", "available_backends", "has_cholmod", "closest_rotations"]
