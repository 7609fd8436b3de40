"""``arap-gle bench viewer``: latency of the editor from a gizmo move to the new positions
drawn, at 41k and 164k vertices.

For each case a session is built and warmed up (the editor has used the handle set long
enough to keep ``K[:, H]``), the mesh is registered in a headless polyscope (openGL3_egl,
1280 × 720, flat shading), and each sample is one gizmo move of the "top" group:

1. the session takes the new transform (``set_group_transform``: the editor's run goes on
   with the new targets, ``EditRun.retarget``, which first makes the local step the previous
   frame deferred; a method whose runs cannot take new targets begins a new run,
   warm-started from the current positions);
2. one frame's solve within the budget (``step(seconds=budget, defer_local=True)``, as the
   viewer's frame: at least one iteration, the last one's local step deferred);
3. the polyscope update of the positions (``update_vertex_positions``, of the ROI part only
   when the mesh view splits);
4. the local step the solve deferred, made when the result is read (the viewer's panel reads
   it in the same callback, before polyscope renders the frame).

latency = 1 + 2 + 3 + 4 (with the step deferred, the drawn positions are ready after 3, but
the frame is rendered after 4). Reported beside it: each part, the iterations made, the time per
iteration, and one full ``frame_tick`` right after (the render, which on a software
rasteriser dominates a frame but is not part of the latency target).

Cases are one line each in :data:`CASES`; a case whose method parameter the registry does
not know yet (or an ROI the solvers cannot take yet) is skipped with a note.
"""
from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np

from ..methods.registry import METHODS
from ..mesh.shapes import icosphere
from ..scene.model import HandleGroup, Scene
from .harness import BenchResult, Stopwatch, log, median, peak_rss_mb
from .meshes import sparse_handles

__all__ = ["bench_viewer", "CASES", "sphere_scene", "sphere_roi_scene"]

DEFAULT_REPEATS = 10
BUDGET = 0.020
_SIZE = (1280, 720)


def _group(name, index, mesh, ids):
    ids = np.asarray(ids, dtype=np.int64)
    return HandleGroup(name=name, index=index, ids=ids, center=mesh.V[ids].mean(axis=0),
                       selection=f"ids ({ids.size})")


def sphere_scene(subdivisions, params):
    """An icosphere with 25 fixed handles spread over the bottom cap ("bottom") and 25
    over the top cap ("top", the one moved); no ROI."""
    m = icosphere(subdivisions)
    H, _ = sparse_handles(m, 50)
    groups = [_group("bottom", 1, m, H[:25]), _group("top", 2, m, H[25:])]
    scene = Scene(path=Path(f"<bench icosphere({subdivisions})>"), mesh=m,
                  mesh_source={"generate": "icosphere", "subdivisions": subdivisions},
                  groups=groups, method=dict(params))
    return scene, None


def sphere_roi_scene(subdivisions, params, roi_vertices=5000):
    """The top group of :func:`sphere_scene` alone, and an ROI of the ``roi_vertices``
    vertices nearest its centre and the group's own (the rest fixed)."""
    from scipy.spatial import cKDTree

    scene, _ = sphere_scene(subdivisions, params)
    top = scene.groups[1]
    top.index = 1
    scene.groups = [top]
    _, near = cKDTree(scene.mesh.V).query(top.center, k=int(roi_vertices))
    ids = np.union1d(near, top.ids)  # a moving handle must lie in the ROI
    return scene, {"vertices": ids.tolist()}


#: (label, builder(params) -> (Scene, ROI spec or None), method parameters)
CASES = [
    ("41k, exact-gradient editor (columns kept)", lambda p: sphere_scene(6, p), {"name": "arap-gle"}),
    ("41k, subspace step (r = 300, float32)", lambda p: sphere_scene(6, p),
     {"name": "arap-gle", "step": "subspace",
      "kernel": {"type": "spectral", "r": 300, "penalty": "gradient", "dtype": "float32"}}),
    ("164k, exact-gradient editor (columns kept)", lambda p: sphere_scene(7, p), {"name": "arap-gle"}),
    ("164k, ROI of ~5k vertices", lambda p: sphere_roi_scene(7, p), {"name": "arap-gle"}),
]


def _skip_reason(params, roi):
    spec = METHODS.get(params["name"])
    if spec is None:
        return f"method {params['name']!r} is not registered"
    unknown = sorted(set(params) - spec.keys)
    if unknown:
        return f"method parameter {unknown[0]!r} of {params['name']!r} is not known to the registry yet"
    return None


def _gl_finish():
    try:
        fn = ctypes.CDLL("libOpenGL.so.0").glFinish
    except OSError:
        return lambda: None
    return fn


def _case(label, scene, roi, repeats, budget, defer_local=True):
    from ..viewer.app import App, open_polyscope
    from ..viewer.session import Session

    sw = Stopwatch()
    session = Session(scene)
    top = session.group("top")
    base = session.group_transform("top")
    # the group the user drags moves from now on (an override), so the groups that do not
    # move are the ROI's boundary, as in a scene (arap_gle.scene.roi)
    session.set_group_transform(top.name, base)
    if roi:
        session.set_roi(**roi)
    setup = sw.lap()
    H = session.handles()
    diag = float(session.mesh.bbox_diagonal)
    ker = session.solver.state.get("kernel")

    def kept():
        return bool(ker is not None and getattr(ker, "has_columns", lambda h: False)(H))

    def move(k):
        M = base.copy()
        M[1, 3] += 0.01 * diag * (1 + k % 2)  # a small drag, back and forth
        session.set_group_transform(top.name, M)

    # warm: moves of a few iterations until the editor keeps K[:, H] (l/3 iterations on
    # this handle set), as a user's first drags do
    sw = Stopwatch()
    for k in range(2 * H.size):
        if kept() or (ker is None and k >= 3):
            break
        move(k)
        session.step(iterations=3)
    warm = sw.lap()
    ps = open_polyscope(True, *_SIZE)
    app = App(session, budget=budget, live=False).register()
    finish = _gl_finish()
    ps.frame_tick()
    finish()
    parts = {"handle": [], "solve": [], "update": [], "deferred": [], "latency": [], "frame": [],
             "iterations": []}
    retargeted = []
    for k in range(repeats + 1):
        sw = Stopwatch()
        move(k)
        handle = sw.lap()
        session.step(seconds=budget, defer_local=defer_local)
        solve = sw.lap()
        app.draw()
        update = sw.lap()
        session.result  # as the panel does before the render: makes the deferred local step
        deferred = sw.lap()
        latency = handle + solve + update + deferred
        ps.frame_tick()
        finish()
        frame = sw.lap()
        if k == 0:
            continue  # the first move after registration
        parts["handle"].append(handle)
        parts["solve"].append(solve)
        parts["update"].append(update)
        parts["deferred"].append(deferred)
        parts["latency"].append(latency)
        parts["frame"].append(frame)
        parts["iterations"].append(session.stats["iterations"])
        retargeted.append(bool(session.stats.get("retargeted")))
    med = {k: median(v) for k, v in parts.items()}
    app.unregister()
    row = {"case": label, "vertices": session.mesh.n, "handles": int(H.size),
           "roi": "-" if session.roi is None else int(session.roi.size),
           "split": "yes" if app.view.split else "no", "kept": "yes" if kept() else "no",
           "targets_by": "retarget" if all(retargeted) else ("begin" if not any(retargeted) else "both"),
           "setup_s": setup, "warm_s": warm, "iterations": med["iterations"],
           "ms_it": 1e3 * (med["solve"] + med["deferred"]) / max(med["iterations"], 1),
           "handle_ms": 1e3 * med["handle"], "solve_ms": 1e3 * med["solve"],
           "update_ms": 1e3 * med["update"], "deferred_ms": 1e3 * med["deferred"],
           "latency_ms": 1e3 * med["latency"],
           "frame_ms": 1e3 * med["frame"], "peak_rss_mb": peak_rss_mb()}
    session.mesh.cache.clear()
    return row


def bench_viewer(sizes=None, repeats=DEFAULT_REPEATS, armadillo=False, budget=BUDGET, cases=None,
                 defer_local=True):
    """The latency table (module docstring). ``sizes``: keep only the cases whose label
    starts with one of these vertex counts in thousands (e.g. ``(41,)``) or icosphere
    subdivisions (6 → 41k, 7 → 164k). ``defer_local=False``: the frame's solve makes its
    last local step at once (for comparison)."""
    wanted = None
    if sizes:
        wanted = {f"{ {6: 41, 7: 164}.get(s, s)}k" for s in sizes}
    rows, notes = [], []
    for label, build, params in cases or CASES:
        if wanted is not None and label.split(",")[0] not in wanted:
            continue
        scene, roi = build(params)
        reason = _skip_reason(params, roi)
        if reason:
            note = f"skipped '{label}': {reason}"
            log(note)
            notes.append(note)
            continue
        log(f"{label}: {params}")
        row = _case(label, scene, roi, repeats, budget, defer_local)
        log(f"  latency {row['latency_ms']:.1f} ms = new targets {row['handle_ms']:.1f} + solve "
            f"{row['solve_ms']:.1f} ({row['iterations']:.0f} it) + update {row['update_ms']:.1f} + "
            f"deferred local step {row['deferred_ms']:.1f}; frame_tick {row['frame_ms']:.1f} ms")
        rows.append(row)
    res = BenchResult(
        f"Viewer: gizmo move → new positions drawn, budget {1e3 * budget:.0f} ms/frame, medians of "
        f"{repeats} moves (headless polyscope openGL3_egl, {_SIZE[0]}×{_SIZE[1]}, flat shading)",
        rows, [("case", "case"), ("vertices", "vertices"), ("handles", "handles"), ("roi", "ROI"),
               ("kept", "K[:, H] kept"), ("split", "ROI split"),
               ("targets_by", "new targets by"), ("handle_ms", "new targets", "{:.1f} ms"),
               ("solve_ms", "solve in budget", "{:.1f} ms"), ("iterations", "iterations", "{:.0f}"),
               ("ms_it", "per iteration", "{:.1f} ms"), ("update_ms", "polyscope update", "{:.2f} ms"),
               ("deferred_ms", "deferred local step", "{:.1f} ms"),
               ("latency_ms", "latency", "{:.1f} ms"), ("frame_ms", "frame_tick (render)", "{:.1f} ms"),
               ("setup_s", "setup", "{:.1f} s"), ("warm_s", "warm-up", "{:.1f} s"),
               ("peak_rss_mb", "peak RSS (process)", "{:.0f} MB")])
    res.notes = notes + [
        "latency = new targets (Session.set_group_transform: the run retargeted, or begun warm) "
        f"+ one frame's solve (Session.step(seconds=budget, defer_local={defer_local}): at least one "
        f"iteration{', its last local step deferred' if defer_local else ''}) + "
        "update_vertex_positions + the deferred local step, if any (made when the result is read, "
        "as the panel does before the render); "
        "frame_tick is the render after it (software rasteriser here: llvmpipe)",
        "targets: 33 ms at 41k (exact-gradient editor with K[:, H] kept; subspace step), "
        "100 ms at 164k with an ROI of about 5k vertices"]
    return res
