"""Numerical building blocks of arap-gle that know nothing about meshes.

- :mod:`solvers.cholesky`: sparse Cholesky factorisations behind one interface.
- :mod:`solvers.rotations`: batched closest rotations (the ARAP local step).
- :mod:`solvers.eigen`: smallest generalised eigenpairs of sparse pencils.
- :mod:`solvers.diffusion_wavelets`: Coifman–Maggioni diffusion wavelets.
- :mod:`solvers.local_global`: the local/global loop with Anderson acceleration.
- :mod:`solvers.threads`: single-threaded BLAS around many small solves.
"""
from .cholesky import Factor, available_backends
from .rotations import closest_rotations

__all__ = ["Factor", "available_backends", "closest_rotations"]
