"""Triangle meshes: the validated :class:`Mesh` with its operators, file I/O, generators
(:mod:`arap_gle.mesh.shapes`) and the grounded Poisson factorisation."""
from .io import load_mesh, read_dmat, write_mesh, write_ply
from .mesh import Mesh
from . import shapes

__all__ = ["Mesh", "load_mesh", "write_mesh", "write_ply", "read_dmat", "shapes"]
