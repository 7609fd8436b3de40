"""The run an :class:`~arap_gle.methods.editor.Editor` hands back when fixed handle groups
became the boundary of its edit (``fixed_groups="boundary"``): the inner editor's run on the
rest of the mesh, seen with the caller's handles.

The inner run knows only the moving handles; callers (the viewer dragging a handle) speak
of the whole handle set. :class:`BoundaryRun` maps between them, so that ``same_handles`` and
``retarget`` keep a drag on the same prepared system (no new factorisation per frame) as long
as the fixed groups stay at rest.
"""
from __future__ import annotations

import numpy as np

from ..errors import HandleError
from ..handles import at_rest, check_handle_ids, check_handles, check_weights

__all__ = ["BoundaryRun"]


class BoundaryRun:
    """``inner`` (an :class:`~arap_gle.methods.editor.EditRun` of the inner editor) for the
    handle set ``H`` (l,) of ``mesh`` with ``fixed`` (l,) bool marking the handles that are the
    boundary; everything but the handle-set methods is ``inner``'s."""

    def __init__(self, inner, mesh, H, fixed):
        self.inner, self.mesh = inner, mesh
        self.H_all = np.asarray(H, dtype=np.int64)
        self.fixed = np.asarray(fixed, dtype=bool)

    def __getattr__(self, name):
        # only reached for what this class does not define: the inner run's state and methods
        return getattr(self.__dict__["inner"], name)

    def mesh_handles(self) -> np.ndarray:
        """The whole handle set (mesh ids, repeats merged), fixed groups included."""
        return self.H_all

    def _split(self, handles, targets=None):
        """The moving handles (and their targets) of ``handles`` when it is this run's set
        (in its order) and, with ``targets``, the fixed ones are still at rest; else None."""
        try:
            H = check_handle_ids(handles, self.mesh.n, repeats="allow")
        except ValueError:
            return None
        _, first = np.unique(H, return_index=True)
        H = H[np.sort(first)]
        if H.shape != self.H_all.shape or not np.array_equal(H, self.H_all):
            return None
        if targets is None:
            return H[~self.fixed], None
        try:
            H, C = check_handles(self.mesh, handles, targets)
        except HandleError:  # targets no run takes (retarget raises its message)
            return None
        if not at_rest(self.mesh.V, H[self.fixed], C[self.fixed], self.mesh.bbox_diagonal).all():
            return None
        return H[~self.fixed], C[~self.fixed]

    def same_handles(self, handles, weights=None, targets=None) -> bool:
        """Whether :meth:`retarget` applies: ``handles`` is this run's whole set, the inner
        run still holds its system, and (with ``targets``) the fixed groups stay at rest."""
        split = self._split(handles, targets)
        if split is None:
            return False
        w = None
        if weights is not None:
            w = np.asarray(weights, dtype=np.float64)
            if w.shape != self.fixed.shape:  # not one per handle: not this run's
                return False
            w = w[~self.fixed]
        return bool(self.inner.same_handles(split[0], weights=w, targets=split[1]))

    def retarget(self, targets, handles=None, weights=None) -> None:
        """New targets for the whole handle set (one row per handle of :meth:`mesh_handles`,
        or per entry of ``handles``): the moving handles' go to the inner run
        (:meth:`EditRun.retarget <arap_gle.methods.editor.EditRun.retarget>`).

        Raises
        ------
        HandleError
            Other handles than the run's, or targets that move a fixed group (it is the
            boundary of this run: begin a new run). Nothing changes when it raises.
        """
        from ..errors import HandleError

        split = self._split(self.H_all if handles is None else handles, targets)
        if split is None:
            H, C = check_handles(self.mesh, self.H_all if handles is None else handles, targets)
            if H.shape == self.H_all.shape and np.array_equal(H, self.H_all):
                raise HandleError("these targets move a fixed handle group, which is the boundary of "
                                  "this run: begin a new run for them")
            raise HandleError(f"retarget keeps the run's handle set ({self.H_all.size} handles); "
                              f"these handles differ (begin a new run for them)")
        w = None if weights is None else check_weights(weights, self.H_all.size)[~self.fixed]
        self.inner.retarget(split[1], handles=split[0], weights=w)
