"""Editing methods: the linear baselines, classic and libigl ARAP, the ARAP energy, the
editor (ARAP with a GLE global step) and the registry that names them
(:mod:`arap_gle.methods.registry`)."""
from .arap import arap
from .arap_energy import ArapEnergy, arap_energy
from .editor import Editor
from .libigl_arap import libigl_arap
from .linear import gradient_editing, naive_laplacian
from .registry import METHODS, MethodSpec, Solver, make_solver, register

__all__ = ["arap", "ArapEnergy", "arap_energy", "Editor", "libigl_arap", "gradient_editing",
           "naive_laplacian", "METHODS", "MethodSpec", "Solver", "make_solver", "register"]
