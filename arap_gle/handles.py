"""Validation of handle sets, targets and handle weights (one convention for every method).

``handles`` is a 1-D array of ``l`` vertex indices and ``targets`` an ``l × 3`` array of
positions. A vertex listed twice with the same target counts once; with different
targets it is an error.
"""
from __future__ import annotations

import numpy as np

from .errors import HandleError

__all__ = ["check_handle_ids", "check_handles", "check_weights", "check_referenced", "at_rest",
           "fixed_groups", "FIXED_TOL", "FIXED_GROUPS"]

#: a handle is *at rest* when its target is within this fraction of the bounding-box diagonal
#: of its rest position (round-off of an identity transform, not a small move)
FIXED_TOL = 1e-12

#: what a handle group at rest is (``Editor(fixed_groups=...)``, as a scene's ``[roi]
#: fixed_groups``): the boundary of the edit (default) or hard handles like any other
FIXED_GROUPS = ("boundary", "handles")


def check_referenced(mesh, H) -> None:
    """:class:`HandleError` naming the first vertex of ``H`` that is in no face of ``mesh``
    (an unreferenced vertex: it has no neighbours for a handle to move with it, and stays
    at rest). Domains without ``unreferenced`` (an ROI's) pass."""
    unref = getattr(mesh, "unreferenced", None)
    if unref is None or not len(unref):
        return
    bad = np.flatnonzero(np.isin(np.asarray(H, dtype=np.int64), unref))
    if bad.size:
        v = int(np.asarray(H)[bad[0]])
        raise HandleError(f"{mesh.name}: vertex {v} is in no face (an unreferenced vertex) and cannot be "
                          f"a handle (handle #{int(bad[0])})"
                          + (f"; {bad.size} such handles in all" if bad.size > 1 else ""))


def check_handle_ids(handles, n: int, *, repeats: str = "error") -> np.ndarray:
    """Validate vertex ids of handles: a non-empty 1-D array of integers in ``0..n-1``.

    Parameters
    ----------
    handles : (l,) array_like of int
    n : int
        Number of vertices.
    repeats : {"error", "allow"}
        Whether a vertex may appear more than once (``check_handles`` then merges equal
        targets).

    Returns
    -------
    H : (l,) int64 array.

    Raises
    ------
    HandleError
        Not 1-D, empty, non-integer, out of range, or (``repeats="error"``) repeated.
    """
    H = np.asarray(handles)
    if H.ndim != 1:
        raise HandleError(f"handles must be a 1-D array of vertex indices, got shape {H.shape}")
    if H.size == 0:
        raise HandleError("no handles: at least one handle vertex is needed")
    if not np.issubdtype(H.dtype, np.integer):
        if np.issubdtype(H.dtype, np.floating) and np.all(np.isfinite(H)) and np.all(H == np.round(H)):
            H = H.astype(np.int64)
        else:
            raise HandleError(f"handle indices must be integers, got dtype {H.dtype}")
    H = H.astype(np.int64)
    bad = np.flatnonzero((H < 0) | (H >= n))
    if bad.size:
        raise HandleError(
            f"handle index out of range (mesh has {n} vertices): "
            f"handle #{int(bad[0])} is vertex {int(H[bad[0]])}" + (f" ({bad.size} in all)" if bad.size > 1 else ""))
    if repeats == "error":
        u, c = np.unique(H, return_counts=True)
        if np.any(c > 1):
            raise HandleError(f"vertex {int(u[c > 1][0])} appears twice among the handles")
    return H


def check_handles(mesh, handles, targets):
    """Validate and normalise a handle set.

    Parameters
    ----------
    mesh : Mesh
    handles : (l,) array_like of int
    targets : (l, 3) array_like of float
        (l, 2) on a mesh given as n x 2 (``mesh.input_dim == 2``): padded with z = 0.

    Returns
    -------
    H : (l',) int64 array, duplicates (with equal targets) removed, order of first
        appearance kept.
    C : (l', 3) float64 array of targets.

    Raises
    ------
    HandleError
        Empty handle set, non-integer or out-of-range indices, an unreferenced vertex
        (:func:`check_referenced`), targets of the wrong shape or not finite, a vertex
        repeated with conflicting targets.
    """
    H = check_handle_ids(handles, mesh.n, repeats="allow")
    check_referenced(mesh, H)
    C = np.asarray(targets)
    if getattr(mesh, "input_dim", 3) == 2 and C.ndim == 2 and C.shape == (H.size, 2):
        # a mesh given as n x 2 takes n x 2 targets (its z = 0 internally)
        C = np.hstack([C, np.zeros((C.shape[0], 1), dtype=C.dtype if C.dtype.kind == "f" else np.float64)])
    if C.shape != (H.size, 3):
        raise HandleError(f"targets must be an array of shape ({H.size}, 3) (one row per handle), "
                          f"got shape {C.shape}")
    try:
        C = C.astype(np.float64)
    except (TypeError, ValueError) as exc:
        raise HandleError(f"targets must be numbers: {exc}") from exc
    bad = np.flatnonzero(~np.isfinite(C).all(axis=1))
    if bad.size:
        raise HandleError(f"non-finite target for handle #{int(bad[0])} (vertex {int(H[bad[0]])}): "
                          f"{C[bad[0]].tolist()}")
    if getattr(mesh, "input_dim", 3) == 2 and np.any(C[:, 2]):
        k = int(np.flatnonzero(C[:, 2])[0])
        raise HandleError(f"{mesh.name} is a planar mesh (n x 2 vertices): the target of handle #{k} "
                          f"(vertex {int(H[k])}) has z = {float(C[k, 2])!r}; give (l, 2) targets or z = 0")
    uniq, first, inv = np.unique(H, return_index=True, return_inverse=True)
    if uniq.size != H.size:
        conflict = np.flatnonzero(np.abs(C - C[first][inv]).max(axis=1) > 0)
        if conflict.size:
            k = int(conflict[0])
            v = int(H[k])
            raise HandleError(
                f"vertex {v} is a handle twice with conflicting targets: "
                f"{C[first[inv[k]]].tolist()} and {C[k].tolist()}")
        keep = np.sort(first)
        H, C = H[keep], C[keep]
    return H, np.ascontiguousarray(C)


def check_weights(weights, l: int):
    """Validate handle weights ``w_i`` (``None`` → all ones); returns an (l,) float64 array.

    Raises
    ------
    HandleError
        Wrong length, non-finite or non-positive weights.
    """
    if weights is None:
        return np.ones(l)
    w = np.asarray(weights, dtype=np.float64)
    if w.shape != (l,):
        raise HandleError(f"weights must have shape ({l},) (one per handle), got {w.shape}")
    bad = np.flatnonzero(~(np.isfinite(w) & (w > 0)))
    if bad.size:
        raise HandleError(f"weights must be positive and finite: weight #{int(bad[0])} is {w[bad[0]]}")
    return w


def at_rest(V, H, C, diagonal, tol=FIXED_TOL) -> np.ndarray:
    """(l,) bool: whether handle ``H[i]``'s target ``C[i]`` is its rest position ``V[H[i]]``
    to ``tol`` times ``diagonal`` (the largest coordinate difference).

    >>> V = np.eye(3)
    >>> at_rest(V, np.array([0, 2]), np.array([[1.0, 0, 1e-15], [0, 0.5, 1]]), 1.7).tolist()
    [True, False]
    """
    H = np.asarray(H, dtype=np.int64)
    if H.size == 0:
        return np.zeros(0, bool)
    d = np.abs(np.asarray(C, dtype=np.float64) - np.asarray(V, dtype=np.float64)[H]).max(axis=1)
    return d <= tol * float(diagonal)


def fixed_groups(labels, rest, min_size=1) -> np.ndarray:
    """(l,) bool: the handles whose whole group (``labels``: a group label per handle, e.g.
    connected components) is at rest (``rest``, :func:`at_rest`) and has at least
    ``min_size`` vertices: the *fixed groups*, which an edit treats as its boundary.

    >>> fixed_groups(np.array([0, 0, 1, 1, 2]), np.array([True, True, True, False, True]),
    ...              min_size=2).tolist()
    [True, True, False, False, False]
    """
    labels = np.asarray(labels, dtype=np.int64)
    if labels.size == 0:
        return np.zeros(0, bool)
    g = int(labels.max()) + 1
    moving = np.bincount(labels, weights=~np.asarray(rest, bool), minlength=g) > 0
    size = np.bincount(labels, minlength=g)
    return ~moving[labels] & (size[labels] >= int(min_size))
