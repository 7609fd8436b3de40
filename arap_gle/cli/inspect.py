"""``arap-gle inspect MESH [--json]``: what a mesh file is and what is wrong with it.

Prints :meth:`~arap_gle.mesh.diagnosis.MeshDiagnosis.summary` (vertices, faces, connected
components, boundary loops, genus where defined, the smallest angle, the Laplacian that
``laplacian="auto"`` picks, and every finding with what the operators do about it), how
the file was read (polygons fanned, strips unrolled), and builds the operators. Exit 0
when the mesh can be edited (it loads and its operators are finite), 2 when it cannot: a
file that is not a mesh, or operators out of range (``arap-gle: error: ...``). ``--json``
prints ``{"file": MESH, **diagnosis.to_dict()}`` instead of the text.

A tet mesh (``.mesh``, ``.node`` / ``.ele``: a :class:`~arap_gle.mesh.tetmesh.TetMesh`) is
reported as one: its vertices, tets, boundary faces (the triangles of its surface, which is
what ``n_faces`` counts) and volume, with no surface-only statistics (genus, angles); the
JSON adds ``"element": "tet"``, ``n_tets``, ``n_boundary_faces``, ``n_interior_vertices``
and ``volume`` (a triangle mesh's JSON is its diagnosis alone). A planar triangle mesh (every
z 0) gets a text line saying so.
"""
from __future__ import annotations

import json
import logging

import numpy as np

__all__ = ["add_arguments", "main", "inspect_mesh"]


def add_arguments(p):
    p.add_argument("mesh", help="an .obj, .off, .ply or .stl file, or a tet mesh (.mesh, .node / .ele)")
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
    report = {"file": str(path), **mesh.diagnosis.to_dict(), **_element_report(mesh)}
    return mesh, report


def _element_report(mesh) -> dict:
    """The JSON keys that say what the elements are: triangles, or tets with their counts."""
    from ..mesh.tetmesh import is_tet_mesh, signed_volumes

    if not is_tet_mesh(mesh):
        return {}
    Fb = mesh.boundary_faces
    return {"element": "tet", "n_tets": int(mesh.m), "n_boundary_faces": int(Fb.shape[0]),
            "n_interior_vertices": int(mesh.n - np.unique(Fb).size),
            "volume": float(abs(signed_volumes(mesh.V, mesh.T).sum()))}


def tet_summary(mesh, report) -> str:
    """The text report of a tet mesh (module docstring)."""
    return "\n".join([
        f"{report['name']}: {report['n_vertices']} vertices ({report['n_interior_vertices']} interior), "
        f"{report['n_tets']} tets, {report['n_boundary_faces']} boundary faces (triangles), "
        f"{report['n_components']} component(s), volume {report['volume']:.6g}",
        "  tetrahedral mesh; clean (no inverted or zero-volume tets, indices in range: checked "
        "when read); Laplacian: cotan (volumetric, libigl's)",
        "  no findings"])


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
    elif report.get("element") == "tet":
        print(tet_summary(mesh, report))
    else:
        print(mesh.diagnosis.summary())
        if getattr(mesh, "dim", 3) == 2:
            print("  planar: every z is 0 (in-plane edits run 2-D ARAP, 2 x 2 rotations; results "
                  f"{'n x 2' if getattr(mesh, 'input_dim', 3) == 2 else 'n x 3 with z = 0'})")
        line = _read_line(mesh)
        if line:
            print(line)
    # the operators every method needs: a mesh whose operators cannot be built (coordinates
    # out of the range the numerics hold) is not editable, and says why
    _ = (mesh.L, mesh.M)
    if not args.json:
        print(f"  editable: yes ({mesh.laplacian} Laplacian and mass matrix built)")
    return 0
