"""arap-gle: ARAP mesh editing whose global step is Generalized Linear Editing.

Quick reference (numpy in, numpy out):

- meshes: :class:`Mesh`, :class:`TetMesh` (tetrahedra), :func:`load_mesh`, :func:`write_mesh` (OBJ/OFF/PLY/STL), generators in :mod:`arap_gle.shapes`;
  regions of interest: :class:`ROI` (every method and kernel takes ``roi=``);
- baselines: :func:`naive_laplacian`, :func:`gradient_editing`, :func:`arap`, :func:`libigl_arap`;
- GLE: :class:`SpectralKernel`, :class:`ExactKernel`, :class:`WaveletKernel`,
  :class:`BasisKernel`, :func:`gle_solve`, :func:`eigenbasis`;
- the editor: :class:`Editor` (ARAP with a GLE global step);
- scenes: :func:`load_scene`, :func:`run_scene`.

The subpackages: :mod:`arap_gle.mesh`, :mod:`arap_gle.kernels`, :mod:`arap_gle.methods`,
:mod:`arap_gle.scene`, :mod:`arap_gle.viewer`, :mod:`arap_gle.study`,
:mod:`arap_gle.bench`, :mod:`arap_gle.cli`.
"""
from .errors import HandleError, MeshError, RoiError, SceneError
from .memory import MemoryBudgetError
from .mesh.mesh import Mesh
from .mesh.tetmesh import TetMesh
from .mesh.roi import ROI
from .mesh.io import load_mesh, write_mesh
from .mesh import shapes
from .result import EditResult
from .methods.linear import gradient_editing, naive_laplacian
from .methods.arap_energy import ArapEnergy, arap_energy
from .methods.arap import arap
from .methods.libigl_arap import libigl_arap
from .methods.dynamics import Dynamics
from .kernels.basis import BasisKernel
from .kernels.exact import ExactKernel
from .kernels.spectral import SpectralKernel
from .kernels.wavelets import WaveletKernel
from .kernels.localized import LocalWaveletKernel
from .kernels.eigenbasis import eigenbasis
from .gle import GLEProblem, gle_solve
from .methods.editor import Editor
from .methods.rotation_editing import rotation_editing
from .kernels.segmentation import segment
from .scene.loader import load_scene
from .scene.runner import run_scene

__version__ = "0.1.0"

__all__ = [
    "Mesh", "TetMesh", "load_mesh", "write_mesh", "MeshError", "HandleError", "SceneError", "RoiError", "MemoryBudgetError",
    "ROI", "shapes", "EditResult",
    "naive_laplacian", "gradient_editing", "arap", "libigl_arap", "ArapEnergy", "arap_energy",
    "SpectralKernel", "ExactKernel", "BasisKernel", "WaveletKernel", "LocalWaveletKernel", "gle_solve", "GLEProblem",
    "eigenbasis", "Editor", "load_scene", "run_scene", "rotation_editing", "segment",
    "Dynamics",
]
