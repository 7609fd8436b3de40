"""Test data: the shared meshes and the libigl tutorial scenes (../shared/meshes/README.md)."""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import igl
import numpy as np

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"


@lru_cache(maxsize=None)
def mesh(name):
    from arap_gle import load_mesh
    return load_mesh(SHARED / name)


def selection(name):
    return igl.readDMAT(str(SHARED / name)).ravel().astype(np.int64)


def knight_frame(anim_t=0.3):
    """libigl tutorial 405: groups 0, 1, 2 moved along circles at time ``anim_t``."""
    m = mesh("decimated-knight.off")
    S = selection("decimated-knight-selection.dmat")
    H = np.flatnonzero(S >= 0)
    mid = 0.5 * (m.V.max(0) + m.V.min(0))
    bc = m.V[H].copy()
    g = S[H]
    t = anim_t
    r0, r1 = 0.25 * mid[0], 0.15 * mid[1]
    bc[g == 0, 0] += r0 * np.sin(0.5 * t * 2 * np.pi)
    bc[g == 0, 1] -= r0 + r0 * np.cos(np.pi + 0.5 * t * 2 * np.pi)
    bc[g == 1, 1] += r1 + r1 * np.cos(np.pi + 0.15 * t * 2 * np.pi)
    bc[g == 1, 2] -= r1 * np.sin(0.15 * t * 2 * np.pi)
    bc[g == 2, 2] += r1 + r1 * np.cos(np.pi + 0.35 * t * 2 * np.pi)
    bc[g == 2, 0] += r1 * np.sin(0.35 * t * 2 * np.pi)
    return m, H, bc


def max_planck():
    """libigl tutorial 401: group 0 stays, group 1 by (0, -50, 0), group 2 by (0, 0, -25)."""
    m = mesh("decimated-max.obj")
    S = selection("decimated-max-selection.dmat")
    H = np.flatnonzero(S >= 0)
    bc = m.V[H].copy()
    bc[S[H] == 1] += [0, -50, 0]
    bc[S[H] == 2] += [0, 0, -25]
    return m, H, bc


def plate():
    """The planar test plate: a 4 x 1 rectangle of 32 x 8 jittered cells (n x 2 input)."""
    from arap_gle.mesh.planar import rectangle
    return rectangle((4.0, 1.0), (32, 8), jitter=0.25, seed=3)


def plate_bend(mesh, angle=1.0):
    """The plate's left end held, its right end turned by ``angle`` and moved: (H, C (l, 2))."""
    V = mesh.V[:, :2]
    left, right = np.flatnonzero(V[:, 0] < 1e-9), np.flatnonzero(V[:, 0] > 4 - 1e-9)
    c, s = np.cos(angle), np.sin(angle)
    C = np.r_[V[left], (V[right] - [4, 0.5]) @ np.array([[c, -s], [s, c]]).T + [3.2, 1.8]]
    return np.r_[left, right], C
