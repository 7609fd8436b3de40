"""Numerical building blocks of arap-gle that know nothing about meshes.

- :mod:`solvers.cholesky`: sparse Cholesky factorisations behind one interface.
- :mod:`solvers.rotations`: batched closest rotations (the ARAP local step).
- :mod:`solvers.eigen`: smallest generalised eigenpairs of sparse pencils.
- :mod:`solvers.diffusion_wavelets`: Coifman–Maggioni diffusion wavelets.
- :mod:`solvers.anderson`: Anderson acceleration of fixed-point iterations.
"""
from .cholesky import Factor, available_backends
from .rotations import closest_rotations

__all__ = ["Factor", "available_backends", "closest_rotations"]
