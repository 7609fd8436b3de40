"""``arap-gle inspect MESH [--json]``: what a mesh file is and what is wrong with it.

Prints :meth:`~arap_gle.mesh.diagnosis.MeshDiagnosis.summary` (vertices, faces, connected
components, boundary loops, genus where defined, the smallest angle, the Laplacian that
``laplacian="auto"`` picks, and every finding with what the operators do about it), how
the file was read (polygons fanned, strips unrolled), and builds the operators. Exit 0
when the mesh can be edited (it loads and its operators are finite), 2 when it cannot: a
file that is not a mesh, or operators out of range (``arap-gle: error: ...``). ``--json``
prints ``{"file": MESH, **diagnosis.to_dict()}`` instead of the text.
"""
from __future__ import annotations

import json
import logging

__all__ = ["add_arguments", "main", "inspect_mesh"]


def add_arguments(p):
    p.add_argument("mesh", help="an .obj, .off, .ply or .stl file")
    p.add_argument("--json", action="store_true",
                   help="print the diagnosis as JSON (with the file name) instead of text")
    return p


def inspect_mesh(path, laplacian="auto"):
    """``(mesh, report)``: the loaded mesh with its operators built, and the JSON-able
    report ``{"file": path, **mesh.diagnosis.to_dict()}``.

    Raises
    ------
    MeshError
        The file is not a mesh, or its operators cannot be built (the range stated).
    """
    from ..mesh.io import load_mesh

    logger = logging.getLogger("arap_gle")
    quiet = _DropWarnings()
    logger.addFilter(quiet)  # the summary says it all: no "arap-gle inspect for details" line
    try:
        mesh = load_mesh(path, laplacian=laplacian)
    finally:
        logger.removeFilter(quiet)
    report = {"file": str(path), **mesh.diagnosis.to_dict()}
    return mesh, report


class _DropWarnings(logging.Filter):
    def filter(self, record):
        return record.levelno > logging.WARNING


def _read_line(mesh) -> str:
    data = getattr(mesh, "file_data", None)
    parts = []
    if data is not None and data.polygons:
        parts.append(f"{data.polygons} polygon(s) triangulated as fans from their first corner")
    if data is not None and data.strips:
        parts.append(f"{data.strips} triangle strip(s) unrolled")
    return "  read: " + "; ".join(parts) if parts else ""


def main(args) -> int:
    mesh, report = inspect_mesh(args.mesh)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(mesh.diagnosis.summary())
        line = _read_line(mesh)
        if line:
            print(line)
    # the operators every method needs: a mesh whose operators cannot be built (coordinates
    # out of the range the numerics hold) is not editable, and says why
    _ = (mesh.L, mesh.M)
    if not args.json:
        print(f"  editable: yes ({mesh.laplacian} Laplacian and mass matrix built)")
    return 0
