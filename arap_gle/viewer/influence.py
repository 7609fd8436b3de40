"""The viewer's influence map of a vertex (:meth:`Session.influence`,
:meth:`App.show_influence`): a column of the current method's kernel, never an n × n matrix.

For most kernels it is ``K[:, v]``. The localised heat frame
(:class:`~arap_gle.kernels.localized.LocalWaveletKernel`, scene kernel ``"local-wavelets"``)
has no handle-independent kernel: ``K_H = Φ_H diag(w) Φ_Hᵀ`` is made of the frame of the
handle set ``H``. Its influence map is then

- for a vertex ``v`` among the session's handles: the frame's reproducing kernel at ``v``,
  ``Σ_k w_k φ_k φ_k(v)`` with ``Φ_H`` the frame the subspace edit uses
  (``kernel.frame(H)``, built once per handle set and shared with the edit), i.e. how a
  displacement of that handle spreads in the current edit; for a method that solves GLE
  with the kernel's columns (``gle``, the editor's correction step) ``Φ_H`` is the frame
  those columns are made of (``kernel.gle_frame(H)``);
- for any other vertex: its column as a one-vertex handle, ``K_{v}[:, v]``
  (``kernel.columns([v])``: one finest-level heat function, supported within a few mean
  edges of ``v``; a separate cache, the edit's frame is not rebuilt).

Cost: the frame's ``(n, r)`` functions (``r`` a few hundred at 164k), O(n r) per map.
"""
from __future__ import annotations

import numpy as np

__all__ = ["influence_column", "handle_dependent"]


def handle_dependent(kernel) -> bool:
    """Whether ``kernel``'s influence map depends on the handles (a local frame)."""
    return bool(getattr(kernel, "has_local_basis", False)) and hasattr(kernel, "frame")


def influence_column(kernel, vertex: int, handles=None, gle: bool = False) -> np.ndarray:
    """(n,) float64 influence map of ``vertex`` (module docstring).

    Parameters
    ----------
    kernel : a GLE kernel (``columns``; a local frame's ``frame`` / ``weights`` too)
    vertex : int, a vertex id in ``0..n-1`` (checked by the caller)
    handles : (l,) int array, optional: the session's handle rows
    gle : bool
        The method solves GLE with the kernel's columns (``gle``, the correction step), not
        the subspace step: a handle's map is then the column of ``K_H`` it uses, made of
        the frame's GLE frame (``kernel.gle_frame(H)``, a function at every handle vertex)

    Examples
    --------
    >>> import numpy as np, arap_gle
    >>> from arap_gle.kernels.localized import LocalWaveletKernel
    >>> mesh = arap_gle.shapes.icosphere(3)
    >>> K = LocalWaveletKernel(mesh)
    >>> w = influence_column(K, 5, handles=np.array([5, 6, 100]))
    >>> fr = K.frame([5, 6, 100])
    >>> bool(np.allclose(w, fr.Phi @ (K.weights(fr.level) * fr.Phi[5])))
    True
    """
    v = int(vertex)
    if handle_dependent(kernel) and handles is not None and np.any(np.asarray(handles) == v):
        H = np.asarray(handles, dtype=np.int64)
        if gle and hasattr(kernel, "gle_frame"):
            fr = kernel.gle_frame(H)  # what K_H[:, H] (columns, block, apply) is made of
            row = fr.Phi.tocsr()[v].toarray().ravel() if hasattr(fr.Phi, "tocsr") else fr.Phi[v]
            return np.asarray(fr.Phi @ (kernel.weights(fr.level) * row), dtype=np.float64).ravel()
        fr = kernel.frame(H)
        return np.asarray(fr.Phi @ (kernel.weights(fr.level) * fr.Phi[v]), dtype=np.float64)
    col = kernel.columns(np.array([v], dtype=np.int64))
    return np.asarray(col, dtype=np.float64)[:, 0].copy()
