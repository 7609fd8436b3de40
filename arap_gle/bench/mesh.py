"""``arap-gle bench mesh``: building a mesh and its operators (issue 18), side by side.

For each mesh, four ways of making ``Mesh(V, F)`` and its ``L``, ``M`` and ``mass``, each
case in its own subprocess (so that its peak memory is its own), medians of ``repeats``:

* ``strict``: ``Mesh(V, F, strict=True)``: the refusals of before issue 18 (and the
  diagnosis they are now read from), cotangent operators;
* ``auto``: ``Mesh(V, F)``: the diagnosis, then the cotangent operators on a clean mesh;
* ``cotan``: ``Mesh(V, F, laplacian="cotan")``;
* ``intrinsic``: ``Mesh(V, F, laplacian="intrinsic")``: ``robust_laplacian``'s intrinsic
  Delaunay Laplacian and mass.

Meshes: the 164k-vertex icosphere (subdivisions 7) and a 1M-face longitude–latitude sphere
(``uv_sphere(501, 1000)``: 500,002 vertices, slivers at the poles). Their arrays are made
once in the parent and read by every case from a ``.npy`` file, so that the peak memory is
that of building the mesh and its operators (peak RSS minus the RSS with the arrays loaded).

With ``$ARAP_GLE_BENCH_BASELINE`` set to another source tree (a checkout of main before
issue 18), its ``Mesh(V, F)`` + operators are timed too, as ``baseline``.

Targets (issue 18): ``auto`` within 1.3× of today's path (``baseline``; ``strict`` runs the
same refusals), ``intrinsic`` within 3× of ``cotan``.

Usage::

    arap-gle bench mesh                 # both meshes, 3 repeats
    arap-gle bench mesh --sizes 6       # icosphere subdivisions instead of the defaults
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from .harness import BenchResult, log

__all__ = ["bench_mesh", "case", "PATHS"]

DEFAULT_REPEATS = 3
_MARK = "@@MESH-BENCH@@"

#: the ways of building a mesh and its operators (module docstring)
PATHS = {"strict": {"strict": True}, "auto": {}, "cotan": {"laplacian": "cotan"},
         "intrinsic": {"laplacian": "intrinsic"}}


#: the environment variable naming another source tree whose ``Mesh`` is timed too, as the
#: ``baseline`` path (e.g. a checkout of main before issue 18: ``Mesh(V, F)`` with its checks)
BASELINE = "ARAP_GLE_BENCH_BASELINE"

# One case, run in a fresh interpreter with the tree to time first on sys.path (this file's
# tree, or the baseline's, which has no arap_gle.bench.mesh): self-contained for that reason.
_CASE = r"""
import json, os, resource, statistics, sys, time
import numpy as np
from arap_gle.mesh.mesh import Mesh

def peak_mb():
    try:
        with open("/proc/self/status") as fh:
            return next(int(l.split()[1]) for l in fh if l.startswith("VmHWM")) / 1024.0
    except (OSError, StopIteration, ValueError):
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0

def rss_mb():
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError):
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0

label, path_npz, path, kw, repeats, mark = json.loads(sys.argv[1])
d = np.load(path_npz)
V, F = d["V"], d["F"]
# a tetrahedron first: the lazy imports (libigl, robust_laplacian, numba) are not the case's
Mesh(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]]),
     np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]), **kw).M
base = rss_mb()
try:  # reset the peak (VmHWM) to the current RSS: the peak is then the build's
    with open("/proc/self/clear_refs", "w") as fh:
        fh.write("5")
except OSError:
    pass
ts = []
for _ in range(max(1, repeats)):
    t = time.perf_counter()
    m = Mesh(V, F, name=label, **kw)
    m.L, m.M, m.mass
    ts.append(time.perf_counter() - t)
    if _ < repeats - 1:
        del m
diag = getattr(m, "diagnosis", None)
print(mark + json.dumps({
    "mesh": label, "n": int(m.n), "faces": int(m.m), "path": path,
    "laplacian": getattr(m, "laplacian", "cotan"), "seconds": statistics.median(ts),
    "peak_mb": peak_mb() - base,
    "findings": "-" if diag is None else (", ".join(f"{f.count} {f.kind}" for f in diag.findings) or "none")}))
"""


def case(label, path_npz, path, repeats) -> dict:
    """Time one path (:data:`PATHS`, or ``"baseline"``) on the arrays of ``path_npz`` in a
    subprocess; its row, or an ``error`` row."""
    root = os.environ[BASELINE] if path == "baseline" else str(Path(__file__).resolve().parents[2])
    env = {**os.environ, "PYTHONPATH": root + os.pathsep + os.environ.get("PYTHONPATH", "")}
    arg = json.dumps([label, path_npz, path, PATHS.get(path, {}), int(repeats), _MARK])
    r = subprocess.run([sys.executable, "-c", _CASE, arg], stdout=subprocess.PIPE, stderr=None,
                       text=True, env=env)
    for line in r.stdout.splitlines()[::-1]:
        if line.startswith(_MARK):
            return json.loads(line[len(_MARK):])
    return {"mesh": label, "path": path, "error": f"exit status {r.returncode}"}


def _meshes(sizes):
    """(label, V, F) of the benchmark meshes."""
    import trimesh

    out = []
    for s in sizes or (7,):
        tm = trimesh.creation.icosphere(subdivisions=int(s))
        V, F = np.asarray(tm.vertices), np.asarray(tm.faces)
        out.append((f"icosphere {V.shape[0]}", V, F))
    if sizes is None:
        from ..mesh.shapes import uv_sphere
        m = uv_sphere(501, 1000)
        out.append((f"uv_sphere {m.n} ({m.m} faces)", np.array(m.V), np.array(m.F)))
    return out


def bench_mesh(sizes=None, repeats=DEFAULT_REPEATS, armadillo=True):
    """The table of the module docstring; ``sizes``: icosphere subdivisions (default: 7 and
    the 1M-face uv sphere)."""
    rows = []
    with tempfile.TemporaryDirectory(prefix="arap-gle-bench-mesh-") as tmp:
        for label, V, F in _meshes(sizes):
            p = os.path.join(tmp, "mesh.npz")
            np.savez(p, V=V, F=F)
            got = {}
            paths = list(PATHS) + (["baseline"] if os.environ.get(BASELINE) else [])
            for path in paths:
                log(f"{label}: {path}")
                got[path] = case(label, p, path, repeats)
            for path, row in got.items():
                ref = {"auto": "strict", "intrinsic": "cotan", "baseline": "auto"}.get(path)
                if ref and "seconds" in row and "seconds" in got[ref]:
                    row["ratio"] = row["seconds"] / got[ref]["seconds"]
                rows.append(row)
    cols = [("mesh", "mesh"), ("path", "path"), ("laplacian", "Laplacian"),
            ("seconds", "Mesh + L + M", "{:.2f} s"),
            ("ratio", "ratio (auto/strict, intrinsic/cotan, baseline/auto)", "{:.2f}"),
            ("peak_mb", "peak memory", "{:.0f} MB"), ("findings", "findings"), ("error", "error")]
    return BenchResult(
        f"Building a mesh and its operators (Mesh(V, F, ...) + L + M), medians of {repeats}, each "
        "case in its own process", rows, cols,
        notes=["targets (issue 18): auto within 1.3x of today's path (baseline; strict runs its refusals); "
               "intrinsic within 3x of cotan",
               "peak memory: peak RSS of the case's process (VmHWM, reset before the first build) "
               "minus its RSS with the arrays loaded and the imports done"])
