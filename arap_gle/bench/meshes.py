"""The benchmark meshes and edits: icospheres with a lifted, twisted top cap and a fixed
bottom cap, and the real meshes of ``../shared/meshes`` when they can be found."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..mesh.io import load_mesh
from ..mesh.shapes import icosphere

__all__ = ["shared_meshes_dir", "bench_meshes", "sphere_handles", "sparse_handles"]


def shared_meshes_dir():
    """``$ARAP_GLE_SHARED_MESHES``, else ``../shared/meshes`` beside the current folder or
    beside the repository this package was loaded from; ``None`` when none exists."""
    env = os.environ.get("ARAP_GLE_SHARED_MESHES")
    candidates = [Path(env)] if env else []
    candidates += [Path.cwd().parent / "shared" / "meshes",
                   Path(__file__).resolve().parents[3] / "shared" / "meshes"]
    for c in candidates:
        if c.is_dir():
            return c
    return None


def bench_meshes(sizes=None, armadillo=True):
    """(label, Mesh) pairs: icospheres (subdivisions 4..7: 2.5k, 10k, 41k, 164k vertices)
    and the armadillo when the shared meshes are found."""
    out = [(f"icosphere {m.n}", m) for m in map(icosphere, sizes or (4, 5, 6, 7))]
    shared = shared_meshes_dir()
    if armadillo and shared is not None and (shared / "armadillo.obj").exists():
        out.append(("armadillo 43243", load_mesh(shared / "armadillo.obj")))
    return out


def sphere_handles(mesh):
    """A benchmark edit: the top cap (z within 10% of the top) lifted and twisted, the
    bottom cap fixed. Returns (handles, targets)."""
    z = mesh.V[:, 2]
    lo, hi = z.min(), z.max()
    top = np.flatnonzero(z > hi - 0.1 * (hi - lo))
    bot = np.flatnonzero(z < lo + 0.1 * (hi - lo))
    H = np.concatenate([bot, top])
    C = mesh.V[H].copy()
    c, s = np.cos(0.6), np.sin(0.6)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    ctr = mesh.V[top].mean(0)
    C[bot.size:] = (mesh.V[top] - ctr) @ Rz.T + ctr + [0, 0, 0.3 * (hi - lo)]
    return H, C


def sparse_handles(mesh, l=50):
    """``l`` handles: half spread over the bottom cap (fixed), half over the top cap (moved)."""
    H, C = sphere_handles(mesh)
    z = mesh.V[H, 2]
    bot = np.flatnonzero(z < np.median(mesh.V[:, 2]))
    top = np.flatnonzero(z >= np.median(mesh.V[:, 2]))
    pick = np.concatenate([bot[np.linspace(0, bot.size - 1, l // 2).astype(int)],
                           top[np.linspace(0, top.size - 1, l - l // 2).astype(int)]])
    return H[pick], C[pick]
