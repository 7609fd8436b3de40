"""arap-gle: ARAP mesh editing whose global step is Generalized Linear Editing.

Quick reference (numpy in, numpy out):

- meshes: :class:`Mesh`, :func:`load_mesh`, generators in :mod:`arap_gle.shapes`;
- baselines: :func:`naive_laplacian`, :func:`gradient_editing`, :func:`arap`, :func:`libigl_arap`;
- GLE: :class:`SpectralKernel`, :class:`ExactKernel`, :func:`gle_solve`, :func:`eigenbasis`;
- the editor: :class:`Editor` (ARAP with a GLE global step);
- scenes: :func:`load_scene`, :func:`run_scene`.
"""
from .errors import HandleError, MeshError, SceneError
from .mesh import Mesh, load_mesh
from . import shapes
from .result import EditResult
from .linear import gradient_editing, naive_laplacian
from .arap_energy import ArapEnergy, arap_energy
from .arap import arap
from .libigl_arap import libigl_arap
from .kernels import BasisKernel, ExactKernel, SpectralKernel
from .gle import GLEProblem, gle_solve
from .eigenbasis import eigenbasis
from .editor import Editor
from .wavelets import WaveletKernel
from .scene import load_scene
from .runner import run_scene

__version__ = "0.1.0"

__all__ = [
    "Mesh", "load_mesh", "MeshError", "HandleError", "SceneError", "shapes", "EditResult",
    "naive_laplacian", "gradient_editing", "arap", "libigl_arap", "ArapEnergy", "arap_energy",
    "SpectralKernel", "ExactKernel", "BasisKernel", "gle_solve", "GLEProblem", "eigenbasis",
    "Editor", "WaveletKernel", "load_scene", "run_scene",
]
