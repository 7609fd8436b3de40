"""Planar (2-D) meshes made in code: the jittered rectangle the planar tests and the 2-D
ARAP benchmark use, and the letter L of the shipped 2-D scene (``scenes/meshes/letter_l.obj``)
(:class:`~arap_gle.mesh.mesh.Mesh` given as n x 2)."""
from __future__ import annotations

import numpy as np

from .mesh import Mesh

__all__ = ["rectangle", "letter_l"]


def rectangle(size=(4.0, 1.0), divisions=(40, 10), jitter=0.0, seed=0, name="rectangle") -> Mesh:
    """A ``size[0] × size[1]`` rectangle, a grid of ``divisions`` cells each cut in two
    triangles (alternating diagonals, counter-clockwise), interior vertices moved by up to
    ``jitter`` of a cell (uniform, seeded): a planar mesh given as n x 2.

    >>> m = rectangle((2.0, 1.0), (4, 2))
    >>> m.n, m.m, m.dim, m.input_dim
    (15, 16, 2, 2)
    """
    nx, ny = int(divisions[0]), int(divisions[1])
    if nx < 1 or ny < 1:
        raise ValueError(f"divisions must be at least 1, got {divisions}")
    x, y = np.meshgrid(np.linspace(0.0, size[0], nx + 1), np.linspace(0.0, size[1], ny + 1))
    V = np.c_[x.ravel(), y.ravel()]
    if jitter:
        rng = np.random.default_rng(seed)
        inner = (x.ravel() > 0) & (x.ravel() < size[0]) & (y.ravel() > 0) & (y.ravel() < size[1])
        cell = np.array([size[0] / nx, size[1] / ny])
        V[inner] += rng.uniform(-jitter, jitter, (int(inner.sum()), 2)) * cell
    i, j = np.meshgrid(np.arange(nx), np.arange(ny))
    i, j = i.ravel(), j.ravel()
    a = j * (nx + 1) + i
    b, c, d = a + 1, a + nx + 1, a + nx + 2
    flip = (i + j) % 2 == 1
    F1 = np.where(flip[:, None], np.c_[a, b, c], np.c_[a, b, d])
    F2 = np.where(flip[:, None], np.c_[b, d, c], np.c_[a, d, c])
    return Mesh(V, np.vstack([F1, F2]), name=name)


def letter_l(size=(2.0, 3.0), width=0.75, cell=0.125, name="letter_l") -> Mesh:
    """The letter L: a ``size[0] × size[1]`` rectangle's grid (square cells of side ``cell``,
    :func:`rectangle`) without the cells beyond ``width`` of both the left and the bottom
    side (a stem ``width`` wide along y, a foot ``width`` high along x), vertices renumbered
    in the rectangle's order; a planar mesh given as n x 2. ``scenes/meshes/letter_l.obj``
    is this with the defaults (z = 0).

    >>> m = letter_l()
    >>> m.n, m.m, m.dim
    (245, 408, 2)
    """
    nx, ny = int(round(size[0] / cell)), int(round(size[1] / cell))
    r = rectangle(size, (nx, ny))
    V = r.V[:, :2]
    c = V[r.F].mean(axis=1)
    F = r.F[(c[:, 0] < width) | (c[:, 1] < width)]
    used = np.unique(F)
    new = np.full(r.n, -1, np.int64)
    new[used] = np.arange(used.size)
    return Mesh(V[used], new[F], name=name)
