"""Handle-group motions: 4×4 affine transforms from translate / rotate / scale keys, and
their interpolation between keys (angles linearly about a common axis, slerp otherwise)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["rotation_matrix", "trs_matrix", "Key", "interpolate_keys"]


def rotation_matrix(axis, degrees) -> np.ndarray:
    """3×3 rotation by ``degrees`` about ``axis`` (right-hand rule; Rodrigues' formula)."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.abs(a).max()  # first, so that the norm cannot overflow or underflow
    a = a / np.linalg.norm(a)
    th = math.radians(degrees)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * (K @ K)


def trs_matrix(center, translate=None, rotate=None, scale=None) -> np.ndarray:
    """4×4 affine map ``p ↦ c + R·S·(p − c) + t``: scale, then rotate (both about the
    center ``c``), then translate. ``rotate`` is ``(axis, degrees)`` or a 3×3 matrix."""
    c = np.asarray(center, dtype=np.float64)
    t = np.zeros(3) if translate is None else np.asarray(translate, dtype=np.float64)
    S = np.diag(np.ones(3) if scale is None else np.asarray(scale, dtype=np.float64))
    if rotate is None:
        R = np.eye(3)
    elif isinstance(rotate, np.ndarray) and rotate.shape == (3, 3):
        R = rotate
    else:
        R = rotation_matrix(*rotate)
    T = np.eye(4)
    T[:3, :3] = R @ S
    T[:3, 3] = c - R @ S @ c + t
    return T


def _quat(R):
    """Unit quaternion (w, x, y, z) of a rotation matrix."""
    m = R
    tr = np.trace(m)
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = math.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k]) * 2
        q = [0.0] * 4
        q[0] = (m[k, j] - m[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (m[j, i] + m[i, j]) / s
        q[1 + k] = (m[k, i] + m[i, k]) / s
    q = np.array(q)
    return q / np.linalg.norm(q)


def _quat_matrix(q):
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _slerp(Ra, Rb, s):
    qa, qb = _quat(Ra), _quat(Rb)
    d = float(np.dot(qa, qb))
    if d < 0:
        qb, d = -qb, -d
    if d > 1 - 1e-12:
        q = qa + s * (qb - qa)
    else:
        om = math.acos(min(1.0, d))
        q = (math.sin((1 - s) * om) * qa + math.sin(s * om) * qb) / math.sin(om)
    return _quat_matrix(q / np.linalg.norm(q))


@dataclass
class Key:
    """One key of a handle group's motion: the transform reached at time ``t``.

    ``rotate`` is ``(unit axis, degrees)`` or ``None``; ``matrix`` (4×4) excludes the
    other three.
    """

    t: float
    translate: np.ndarray | None = None
    rotate: tuple | None = None
    scale: np.ndarray | None = None
    matrix: np.ndarray | None = None

    @property
    def is_identity(self) -> bool:
        return self.translate is None and self.rotate is None and self.scale is None \
            and self.matrix is None

    def as_matrix(self, center) -> np.ndarray:
        if self.matrix is not None:
            return self.matrix
        return trs_matrix(center, self.translate, self.rotate, self.scale)


def _interp_rotation(ra, rb, s):
    """Rotation between ``(axis, degrees)`` keys: linear in the angle when the axes agree
    (so 0° → 180° → 360° turns all the way), the shortest arc (slerp) otherwise."""
    if ra is None or ra[1] == 0:
        return None if rb is None else (rb[0], s * rb[1])
    if rb is None or rb[1] == 0:
        return (ra[0], (1 - s) * ra[1])
    d = float(np.dot(ra[0], rb[0]))
    if d > 1 - 1e-12:
        return (ra[0], (1 - s) * ra[1] + s * rb[1])
    if d < -1 + 1e-12:
        return (ra[0], (1 - s) * ra[1] - s * rb[1])
    return _slerp(rotation_matrix(*ra), rotation_matrix(*rb), s)


def interpolate_keys(a: Key, b: Key, s: float, center) -> np.ndarray:
    """4×4 transform a fraction ``s`` ∈ [0, 1] of the way from key ``a`` to key ``b``."""
    if a.matrix is not None or b.matrix is not None:
        return (1 - s) * a.as_matrix(center) + s * b.as_matrix(center)
    ta = np.zeros(3) if a.translate is None else a.translate
    tb = np.zeros(3) if b.translate is None else b.translate
    sa = np.ones(3) if a.scale is None else a.scale
    sb = np.ones(3) if b.scale is None else b.scale
    rot = _interp_rotation(a.rotate, b.rotate, s)
    return trs_matrix(center, (1 - s) * ta + s * tb, rot, (1 - s) * sa + s * sb)
