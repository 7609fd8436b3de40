"""``arap-gle bench roi``: regions of interest, side by side with libigl, peak memory per case.

Three tables, every case in its own subprocess (so that its peak resident memory is its own;
ours is read before libigl runs, the process's after):

1. **Handle-set change with a fixed region**: the bottom cap (``z < −0.9``) fixed and 40
   moving handles on the icospheres (41k, 164k). Ours: the cap is the ROI's boundary (the ROI
   and its factorisation are made once for the fixed region); a new set of 40 handles plus
   the first solve is ``K[H, H]`` of the ROI kernel, a 40 × 40 system and one iteration.
   libigl: ``arap_precomputation`` with ``b = cap ∪ handles`` plus one ``arap_solve``
   iteration. Also the editor without an ROI, the cap as handles (so many that it eliminates
   them: a factorisation of ``A_ff`` per handle set, like libigl).
2. **A 5,000-vertex ROI** on the 164k icosphere and on the armadillo (the 5,000 vertices
   nearest, along edges, to a seed; 30 handles at the seed): the ROI's setup (its operators
   sliced from the mesh's, the ARAP energy, the factorisation, 100 Dirichlet eigenpairs; the
   mesh's own operators, edge graph and rest rotation energies are made once per mesh,
   before) and one editor iteration,
   against the same work on a standalone mesh (the ROI's faces cut out as a mesh of their
   own: the same vertices, a free boundary; its setup includes its operators), and against
   one libigl ``arap_solve`` iteration
   on the whole mesh with ``b = handles ∪ fixed``.
3. **A scanned-size mesh**: the 655k-vertex icosphere (subdivisions 8): loading (generating
   and validating), the operators and the setup of a 5,000-vertex ROI, the peak memory, and
   an ROI iteration against the standalone 5,000-vertex mesh's.

Table 1 is measured twice per size, in one run: on the README's set-up (CHOLMOD hidden by
``ARAP_GLE_NO_CHOLMOD=1``: the ``K[H, H]`` factor is qdldl's) and, when scikit-sparse is
installed, with CHOLMOD; every row names its backend.

Targets (the issue): 1: at least 10× libigl at both sizes on both set-ups, under 4 GB at 164k; 2: setup and
iteration within 1.5× of the standalone mesh's, an iteration at least 20× faster than
libigl's; 3: under 30 s and 8 GB, the iteration within 1.5× of the standalone's.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from .harness import (BenchResult, Stopwatch, backend_label, log, markdown_table, median,
                      median_time, peak_rss_mb)

__all__ = ["bench_roi", "case"]

DEFAULT_REPEATS = 5
_MARK = "@@ROI-BENCH@@"


# --------------------------------------------------------------------------------------
# helpers (run inside the subprocesses)
# --------------------------------------------------------------------------------------
def _cap_edit(m, offset):
    """40 handles spread over the top cap (``z > 0.8``), lifted by 0.3 and twisted."""
    z = m.V[:, 2]
    top = np.flatnonzero(z > 0.8)
    H = top[np.linspace(offset, top.size - 1 - (3 - offset), 40).astype(int)]
    c, s = np.cos(0.6), np.sin(0.6)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    ctr = m.V[top].mean(0)
    return H, (m.V[H] - ctr) @ Rz.T + ctr + [0, 0, 0.3]


def _nearest_roi(m, seed, count):
    """The ``count`` vertices nearest (along edges) to ``seed``, as ``ROI.within`` with the
    distance that gives them (found beforehand, outside the timings)."""
    from scipy.sparse.csgraph import dijkstra

    from ..mesh.roi import edge_graph
    d = dijkstra(edge_graph(m), directed=True, indices=[seed])[0]
    order = np.argsort(d, kind="stable")
    return float(d[order[count - 1]]), order


def _cutout(m, R, seed):
    """The ROI's faces (all three corners in ``R``) as a standalone mesh, the component that
    holds ``seed``; returns ``(mesh, mesh ids of its vertices)``."""
    from scipy.sparse.csgraph import connected_components
    import scipy.sparse as sp

    from ..mesh.mesh import Mesh
    inside = np.zeros(m.n, bool)
    inside[R] = True
    F = m.F[inside[m.F].all(axis=1)]
    used = np.unique(F)
    pos = np.full(m.n, -1, np.int64)
    pos[used] = np.arange(used.size)
    Fl = pos[F]
    G = sp.coo_matrix((np.ones(Fl.size), (Fl[:, [0, 1, 2]].ravel(), Fl[:, [1, 2, 0]].ravel())),
                      shape=(used.size, used.size))
    _, lab = connected_components(G, directed=False)
    keep = lab[Fl[:, 0]] == lab[pos[seed]]
    F = F[keep]
    used = np.unique(F)
    pos[:] = -1
    pos[used] = np.arange(used.size)
    return Mesh(m.V[used], pos[F], name=f"cut-out of {m.name} ({used.size} vertices)"), used


def _mesh_operators(m):
    """What is made once per mesh, whatever the ROI: the cotangent and mass matrices, the edge
    graph (ROI growth, distances) and the rest energy of every rotation."""
    from ..mesh.roi import edge_graph
    from ..methods.roi_energy import rest_rotation_energies
    m.L, m.A, m.M, m.mass
    edge_graph(m)
    rest_rotation_energies(m)


def _case_change(subdivisions, repeats):
    import igl

    from ..mesh.roi import ROI
    from ..mesh.shapes import icosphere
    from ..methods.editor import Editor
    from ..methods.libigl_arap import libigl_arap_data

    m = icosphere(subdivisions)
    cap = np.flatnonzero(m.V[:, 2] < -0.9)
    H1, C1 = _cap_edit(m, 0)
    H2, C2 = _cap_edit(m, 2)
    log(f"roi change: icosphere {m.n}, cap {cap.size}, 40 moving handles")
    with Stopwatch() as sw:
        roi = ROI.complement(m, cap)
        ed = Editor(m, roi=roi, accelerate=None)
        U = ed.solve(H1, C1, iterations=1).U
    setup = sw.seconds
    U = ed.solve(H1, C1, iterations=5, init=U).U

    def change():
        ed.reset()  # cold: nothing of the new handle set is kept
        ed.solve(H2, C2, iterations=1, init=U)
    ours = median_time(change, repeats)
    peak_ours = peak_rss_mb()
    # without an ROI: the cap as handles (2,060 or 8,109 of them: the editor eliminates them,
    # a new factorisation of A_ff per handle set, as libigl does)
    ed_old = Editor(m, accelerate=None)
    Hc, Cc = np.concatenate([cap, H2]), np.vstack([m.V[cap], C2])

    def change_old():
        ed_old.reset()
        for k in [k for k in m.cache if isinstance(k, tuple) and k[0] == "arap_free_factor"]:
            del m.cache[k]  # cold: the factorisation of this handle set is not kept
        ed_old.solve(Hc, Cc, iterations=1, init=U)
    old = median_time(change_old, max(3, repeats // 2))
    del ed_old
    Hb, Cb = np.concatenate([cap, H2]), np.vstack([m.V[cap], C2])

    def change_igl():
        d = libigl_arap_data(m, Hb)
        igl.arap_solve(Cb, d, U)
    lib = median_time(change_igl, max(3, repeats // 2))
    log(f"  new handle set + first solve {ours:.3f} s vs libigl {lib:.3f} s ({lib / ours:.1f}×)")
    return {"mesh": f"icosphere {m.n}", "backend": backend_label(), "cap": int(cap.size),
            "roi": roi.n, "setup_s": setup,
            "ours_s": ours, "old_s": old, "igl_s": lib, "speedup": lib / ours,
            "peak_ours_mb": peak_ours, "peak_mb": peak_rss_mb()}


def _local_edit(m, seed, count, lift):
    from ..mesh.roi import ROI
    d, order = _nearest_roi(m, seed, count)
    H = order[:30]
    direction = m.V[seed] - m.V.mean(axis=0)
    C = m.V[H] + lift * m.bbox_diagonal * direction / np.linalg.norm(direction)
    return d, H, C, ROI


def _setup_roi(m, seed, d, reps):
    """Median time of the ROI's setup from scratch: ROI, domain (A_RR, M_RR), ARAP energy,
    factorisation, 100 Dirichlet eigenpairs."""
    from ..kernels.eigenbasis import eigenbasis
    from ..mesh.poisson import poisson_solver
    from ..mesh.roi import ROI
    from ..methods.roi_energy import roi_arap_energy

    def setup():
        for k in [k for k in m.cache if isinstance(k, tuple) and k[0] == "roi_domain"]:
            del m.cache[k]
        roi = ROI.within(m, [seed], d)
        dom = roi.domain
        roi_arap_energy(roi)
        poisson_solver(dom)
        eigenbasis(dom, 100, cache=False, progress=False)
        return roi
    t = median_time(setup, reps)
    return t, setup()


def _setup_standalone(sm, reps):
    """The same work on a standalone mesh (fresh copies, validated outside the timing)."""
    from ..kernels.eigenbasis import eigenbasis
    from ..mesh.mesh import Mesh
    from ..mesh.poisson import poisson_solver
    from ..methods.arap_energy import arap_energy

    copies = [Mesh(sm.V, sm.F, name=sm.name) for _ in range(reps)]
    it = iter(copies)

    def setup():
        c = next(it)
        c.A, c.M, c.mass  # the operators (the ROI slices the mesh's)
        arap_energy(c)
        poisson_solver(c)
        eigenbasis(c, 100, cache=False, progress=False)
    return median_time(setup, reps)


def _iteration_pair(m, roi, H, C, sm, used, repeats):
    """Median times of one editor iteration on the ROI and on the standalone mesh, the two
    interleaved (so that a busy machine slows both alike)."""
    from ..methods.editor import Editor
    ed = Editor(m, roi=roi, accelerate=None)
    run = ed.begin(H, C, tol=0.0)
    run.step(H.size // 3 + 3)  # past l/3 iterations: K[:, H] kept, one solve per iteration
    pos = np.full(m.n, -1, np.int64)
    pos[used] = np.arange(used.size)
    eds = Editor(sm, accelerate=None)
    runs = eds.begin(pos[H], C, tol=0.0)
    runs.step(H.size // 3 + 3)
    a, b = [], []
    for _ in range(6 * repeats):  # alternated, so that both see the same machine load
        sw = Stopwatch()
        run.step(1)
        a.append(sw.lap())
        runs.step(1)
        b.append(sw.lap())
    return median(a), median(b)


def _case_local(which, repeats):
    import igl

    from ..methods.libigl_arap import libigl_arap_data

    if which == "icosphere":
        from ..mesh.shapes import icosphere
        m = icosphere(7)
        seed = int(m.V[:, 2].argmax())
    else:
        from ..mesh.io import load_mesh
        from .meshes import shared_meshes_dir
        m = load_mesh(shared_meshes_dir() / "armadillo.obj")
        seed = int(m.V[:, 0].argmin())  # the tip of one hand
    log(f"roi local: {m.name} ({m.n} vertices), a 5,000-vertex ROI")
    _mesh_operators(m)
    d, H, C, ROI = _local_edit(m, seed, 5000, 0.02)
    reps = max(3, repeats // 2)
    t_roi, roi = _setup_roi(m, seed, d, reps)
    sm, used = _cutout(m, roi.vertices, seed)
    t_sm = _setup_standalone(sm, reps)
    it_roi, it_sm = _iteration_pair(m, roi, H, C, sm, used, repeats)
    peak_ours = peak_rss_mb()
    data = libigl_arap_data(m, np.concatenate([H, roi.fixed]))
    Cb = np.vstack([C, m.V[roi.fixed]])
    st = {"U": roi.expand(np.asarray(m.V[roi.vertices]))}
    st["U"][H] = C

    def it_igl():
        st["U"] = igl.arap_solve(Cb, data, st["U"])
    it_igl()
    it_lib = median_time(it_igl, repeats)
    log(f"  setup {t_roi:.2f} s vs standalone {t_sm:.2f} s; iteration {1e3 * it_roi:.2f} ms vs "
        f"{1e3 * it_sm:.2f} ms, libigl {1e3 * it_lib:.1f} ms")
    return {"mesh": f"{'icosphere' if which == 'icosphere' else 'armadillo'} {m.n}",
            "backend": backend_label(), "roi": roi.n,
            "standalone": sm.n, "setup_s": t_roi, "sm_setup_s": t_sm, "setup_ratio": t_roi / t_sm,
            "it_ms": 1e3 * it_roi, "sm_it_ms": 1e3 * it_sm, "it_ratio": it_roi / it_sm,
            "igl_it_ms": 1e3 * it_lib, "igl_speedup": it_lib / it_roi,
            "peak_ours_mb": peak_ours, "peak_mb": peak_rss_mb()}


def _case_big(repeats):
    from ..mesh.shapes import icosphere
    from ..methods.editor import Editor

    log("roi big: icosphere, 8 subdivisions (655,362 vertices), a 5,000-vertex ROI")
    sw = Stopwatch()
    m = icosphere(8)
    t_load = sw.lap()
    _mesh_operators(m)
    t_ops = sw.lap()
    seed = int(m.V[:, 2].argmax())
    d, H, C, ROI = _local_edit(m, seed, 5000, 0.02)  # the distance (a user gives one): untimed
    from ..kernels.eigenbasis import eigenbasis
    with Stopwatch() as sw:
        roi = ROI.within(m, [seed], d)
        ed = Editor(m, roi=roi, accelerate=None)
        eigenbasis(roi.domain, 100, cache=False, progress=False)
    t_setup = sw.seconds
    total = t_load + t_ops + t_setup
    peak_setup = peak_rss_mb()
    sm, used = _cutout(m, roi.vertices, seed)
    del ed
    it_roi, it_sm = _iteration_pair(m, roi, H, C, sm, used, repeats)
    log(f"  load {t_load:.1f} s, operators {t_ops:.1f} s, ROI setup {t_setup:.1f} s; iteration "
        f"{1e3 * it_roi:.2f} ms vs standalone {1e3 * it_sm:.2f} ms")
    return {"mesh": f"icosphere {m.n}", "backend": backend_label(), "roi": roi.n,
            "standalone": sm.n, "load_s": t_load,
            "ops_s": t_ops, "setup_s": t_setup, "total_s": total, "peak_setup_mb": peak_setup,
            "it_ms": 1e3 * it_roi, "sm_it_ms": 1e3 * it_sm, "it_ratio": it_roi / it_sm,
            "peak_mb": peak_rss_mb()}


def case(spec):
    """Run one benchmark case in this process: ``("change", subdivisions, repeats)``,
    ``("local", "icosphere" | "armadillo", repeats)`` or ``("big", repeats)``."""
    from solvers.threads import single_threaded_blas
    kind = spec[0]
    with single_threaded_blas():
        if kind == "change":
            return _case_change(int(spec[1]), int(spec[2]))
        if kind == "local":
            return _case_local(spec[1], int(spec[2]))
        if kind == "big":
            return _case_big(int(spec[1]))
    raise ValueError(f"unknown ROI benchmark case {spec!r}")


def _subprocess(spec, hide_cholmod=False):
    """:func:`case` in a fresh interpreter (CHOLMOD hidden when ``hide_cholmod``: the
    README's set-up); its result (a dict) or an ``error`` row."""
    from solvers.backends import NO_CHOLMOD_ENV
    root = str(Path(__file__).resolve().parents[2])
    env = {**os.environ, "PYTHONPATH": root + os.pathsep + os.environ.get("PYTHONPATH", "")}
    if hide_cholmod:
        env[NO_CHOLMOD_ENV] = "1"
    code = (f"import json, sys\nfrom arap_gle.bench.roi import case\n"
            f"print({_MARK!r} + json.dumps(case({list(spec)!r})))\n")
    r = subprocess.run([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=None, text=True,
                       env=env)
    for line in r.stdout.splitlines()[::-1]:
        if line.startswith(_MARK):
            return json.loads(line[len(_MARK):])
    return {"mesh": f"{spec}", "backend": "no CHOLMOD" if hide_cholmod else "as installed",
            "error": f"exit status {r.returncode}"}


# --------------------------------------------------------------------------------------
# the benchmark
# --------------------------------------------------------------------------------------
def bench_roi(sizes=None, repeats=DEFAULT_REPEATS, armadillo=True, big=True):
    """The three ROI tables (module docstring); ``sizes``: icosphere subdivisions of the
    handle-change table (default 6, 7), each measured on the README's set-up (no CHOLMOD)
    and, when installed, with CHOLMOD."""
    from solvers.backends import has_cholmod
    hides = (True, False) if has_cholmod() else (True,)
    change = [_subprocess(("change", s, repeats), hide) for s in (sizes or (6, 7)) for hide in hides]
    local = [_subprocess(("local", "icosphere", repeats))]
    from .meshes import shared_meshes_dir
    shared = shared_meshes_dir()
    if armadillo and shared is not None and (shared / "armadillo.obj").exists():
        local.append(_subprocess(("local", "armadillo", repeats)))
    bigrows = [_subprocess(("big", repeats))] if big else []
    cols1 = [
        ("mesh", "mesh"), ("backend", "K[H, H] factor"), ("cap", "fixed cap"), ("roi", "ROI"),
        ("setup_s", "ROI setup (once per fixed region)", "{:.2f} s"),
        ("ours_s", "ours: new handle set + first solve", "{:.3f} s"),
        ("old_s", "editor without ROI (cap as handles)", "{:.2f} s"),
        ("igl_s", "libigl: precompute + 1 iteration", "{:.2f} s"),
        ("speedup", "speed-up vs libigl", "{:.1f}×"),
        ("peak_ours_mb", "peak RSS, ours", "{:.0f} MB"), ("peak_mb", "peak RSS, process", "{:.0f} MB"),
        ("error", "error")]
    t2 = markdown_table(local, [
        ("mesh", "mesh"), ("backend", "backend"), ("roi", "ROI"), ("standalone", "standalone mesh"),
        ("setup_s", "ROI setup", "{:.2f} s"), ("sm_setup_s", "standalone setup", "{:.2f} s"),
        ("setup_ratio", "ratio", "{:.2f}"), ("it_ms", "ROI: 1 iteration", "{:.2f} ms"),
        ("sm_it_ms", "standalone: 1 iteration", "{:.2f} ms"), ("it_ratio", "ratio", "{:.2f}"),
        ("igl_it_ms", "libigl, whole mesh: 1 iteration", "{:.1f} ms"),
        ("igl_speedup", "speed-up vs libigl", "{:.0f}×"),
        ("peak_ours_mb", "peak RSS, ours", "{:.0f} MB"), ("peak_mb", "peak RSS, process", "{:.0f} MB"),
        ("error", "error")])
    parts = ["### A 5,000-vertex ROI: setup (operators, ARAP energy, factorisation, 100 Dirichlet "
             "eigenpairs) and one editor iteration, against a standalone mesh and libigl", "", t2]
    if bigrows:
        t3 = markdown_table(bigrows, [
            ("mesh", "mesh"), ("backend", "backend"), ("roi", "ROI"), ("load_s", "loading", "{:.1f} s"),
            ("ops_s", "operators", "{:.1f} s"), ("setup_s", "ROI setup", "{:.1f} s"),
            ("total_s", "total", "{:.1f} s"), ("peak_setup_mb", "peak RSS after setup", "{:.0f} MB"),
            ("it_ms", "ROI: 1 iteration", "{:.2f} ms"),
            ("sm_it_ms", "standalone: 1 iteration", "{:.2f} ms"), ("it_ratio", "ratio", "{:.2f}")])
        parts += ["", "### The 655k-vertex icosphere: loading, operators and a 5,000-vertex ROI", "", t3]
    return BenchResult(
        f"Regions of interest (exact gradient kernel, gamma = 0), medians of {repeats}, each case in "
        "its own process\n\n### Handle-set change: bottom cap (z < -0.9) fixed, 40 moving handles",
        change, cols1, extra="\n".join(parts))
