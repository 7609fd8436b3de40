"""The viewer's segmentation colour mode (issue 22, step 4): the kernel segmentation of the
current method's kernel (paper §8, :func:`arap_gle.segment`), labels coloured per vertex.

Three layers, so that a script and a test reach what the panel does:

- :func:`session_segmentation` — the labels of a :class:`~arap_gle.viewer.session.Session`'s
  kernel (:meth:`Session.kernel`: the method's own, or the exact kernel a method without one
  is equivalent to), on the kernel's ROI when it has one. Kept per (kernel, k, seed): the
  k-means of a large mesh costs seconds and a colour-mode switch must not redo it. This is
  the session action ``segmentation`` (and the script action ``do = "segment"``).
- :func:`show_segmentation` — the labels as the colour quantity ``"segmentation"`` of the
  app's mesh, with the colour mode ``"segmentation"``.
- :func:`segmentation_widgets` — the panel's "segments k" field and "segment" button.

The colours are :func:`arap_gle.cli.segment.label_colors` (the same hues as
``arap-gle segment``'s PLY and picture; grey ``-1`` outside an ROI).
"""
from __future__ import annotations

import numpy as np

__all__ = ["session_segmentation", "show_segmentation", "segmentation_widgets", "QUANTITY",
           "DEFAULT_K"]

#: the polyscope colour quantity (and colour mode) of the labels
QUANTITY = "segmentation"
#: the panel's first k
DEFAULT_K = 6
#: segmentations kept per session
_KEPT = 4


def session_segmentation(session, k, seed=0) -> np.ndarray:
    """(n,) int64 labels ``0..k-1`` of the session's kernel (``-1`` outside its ROI).

    Parameters
    ----------
    session : Session
    k : int, 1 ≤ k ≤ the vertices (of the kernel's ROI)
    seed : int
        Landmarks and k-means seeding (:func:`arap_gle.segment`).

    Raises
    ------
    SceneError
        The method has no kernel to show, or ``k`` / ``seed`` out of range (the scene file
        and the action in the message).
    """
    from ..errors import SceneError
    from ..kernels.segmentation import segment
    from ..validate import is_number

    ctx = session._ctx("segmentation")
    for name, v in (("k", k), ("seed", seed)):
        if isinstance(v, bool) or not is_number(v) or float(v) != int(v) or (name == "seed" and v < 0):
            raise ctx.error(f"{name} must be a whole number{' ≥ 0' if name == 'seed' else ''}, got {v!r}")
    try:
        ker = session.kernel()
    except SceneError as exc:
        raise ctx.error(f"{exc}".split(": ", 1)[-1]) from None
    cache = session.__dict__.setdefault("_segmentations", {})
    key = (id(ker), int(k), int(seed))
    if key not in cache:
        try:
            lab = segment(session.mesh, ker, int(k), roi=getattr(ker, "roi", None), seed=int(seed))
        except ValueError as exc:
            raise ctx.error(str(exc)) from None
        cache[key] = (ker, lab)  # the kernel kept with its labels: its id stays its own
        while len(cache) > _KEPT:
            cache.pop(next(iter(cache)))
    return cache[key][1].copy()


def show_segmentation(app, k, seed=0) -> np.ndarray:
    """Colour the app's mesh by :func:`session_segmentation` and switch the colour mode to
    ``"segmentation"``; returns the labels."""
    from ..cli.segment import label_colors

    lab = session_segmentation(app.session, k, seed)
    app.view.set_colors(QUANTITY, label_colors(lab), enabled=False)
    app.segmentation = {"k": int(k), "seed": int(seed), "kernel": id(app.session.kernel()),
                        "parts": int(lab.max()) + 1}
    app.set_color_mode(QUANTITY)
    return lab


def segmentation_widgets(psim, app):
    """The panel's segmentation line: k, a "segment" button, and what is shown (said stale
    when the method's kernel changed since)."""
    k = int(getattr(app, "segment_k", DEFAULT_K))
    ch, k2 = psim.InputInt("segments k", k)
    if ch:
        app.segment_k = max(1, int(k2))
    psim.SameLine()
    if psim.Button("segment"):
        app._try(show_segmentation, app, int(getattr(app, "segment_k", k)))
    shown = getattr(app, "segmentation", None)
    if shown is not None and app.color_mode == QUANTITY:
        try:
            stale = shown["kernel"] != id(app.session.kernel())
        except ValueError:
            stale = True
        psim.TextUnformatted(f"{shown['parts']} parts (k = {shown['k']})"
                             + (", of the previous kernel: press segment" if stale else ""))
