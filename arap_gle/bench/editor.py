"""``arap-gle bench editor``: the editor (exact gradient kernel) against libigl's
``arap_solve``: one iteration, a new handle set plus its first solve; the subspace step
(r = 300 eigenvectors + lifted + handle functions, float32 and float64) against the same
libigl run; the 10% fixed + 10% moved region edits (issue 20: the subspace step with handle
regions against classic ARAP and libigl); and Anderson acceleration against plain
local/global iterations."""
from __future__ import annotations

import igl
import numpy as np

from ..mesh.shapes import icosphere
from ..methods.editor import Editor
from ..methods.libigl_arap import libigl_arap_data
from ..scene.data import shipped_scene
from ..errors import SceneError
from ..scene.loader import load_scene
from .harness import BenchResult, log, markdown_table, median_time, peak_rss_mb
from .meshes import sparse_handles

__all__ = ["bench_editor", "anderson_table", "region_table", "region_edit"]

DEFAULT_REPEATS = 5


def bench_editor(sizes=None, repeats=DEFAULT_REPEATS, armadillo=False, anderson=True,
                 subspace=True, regions=True):
    """Editor iteration and handle-set change vs libigl; the subspace step; Anderson vs
    plain iteration counts."""
    rows, sub_rows = [], []
    for s in sizes or (6, 7):
        m = icosphere(s)
        H, C = sparse_handles(m, 50)
        log(f"editor on icosphere {m.n}, l = {H.size}")
        ed = Editor(m, accelerate=None)  # plain iterations: libigl's are
        ed.solve(H, C, iterations=1)
        # past l/3 iterations the editor keeps K[:, H] (steady state: one solve per iteration)
        U = ed.solve(H, C, iterations=H.size // 3 + 2).U
        it_ours = _iteration(ed, H, C, U, repeats)
        it_igl = _igl_iteration(C, libigl_arap_data(m, H), U)
        it_lib = median_time(it_igl, repeats)
        # a new handle set: the other 50 of a shifted selection
        H2, C2 = sparse_handles(m, 52)
        H2, C2 = H2[1:-1], C2[1:-1]

        def change_ours():
            ed.reset()  # cold: no column of the new set is kept
            ed.solve(H2, C2, iterations=1, init=U)
        t_change = median_time(change_ours, max(3, repeats // 2))

        def change_igl():
            d = libigl_arap_data(m, H2)
            igl.arap_solve(C2, d, U)
        t_change_igl = median_time(change_igl, max(3, repeats // 2))
        rows.append({"mesh": f"icosphere {m.n}", "it_ms": 1e3 * it_ours, "igl_it_ms": 1e3 * it_lib,
                     "it_ratio": it_ours / it_lib, "change_s": t_change, "igl_change_s": t_change_igl,
                     "speedup": t_change_igl / t_change, "peak_rss_mb": peak_rss_mb()})
        log(f"  iteration {1e3*it_ours:.1f} ms vs {1e3*it_lib:.1f} ms; new handles + first solve "
             f"{t_change:.2f} s vs {t_change_igl:.2f} s")
        del ed
        if subspace:
            ref = None
            for dtype in (np.float32, np.float64):
                row, ref = _subspace_row(m, H, C, H2, C2, U, it_igl, change_igl, dtype, repeats, ref)
                sub_rows.append(row)
        m.cache.clear()
    if subspace and armadillo:
        try:
            sub_rows.append(_subspace_scene_row("armadillo_arm", repeats))
        except (FileNotFoundError, SceneError) as exc:  # not a repository checkout, no ../shared
            log(f"subspace on armadillo_arm skipped: {exc}")
    res = BenchResult(
        f"Editor (exact gradient kernel, gamma = 0, 50 handles) vs libigl arap_solve, medians of {repeats}",
        rows, [("mesh", "mesh"), ("it_ms", "editor: 1 iteration", "{:.1f} ms"),
               ("igl_it_ms", "libigl: 1 iteration", "{:.1f} ms"), ("it_ratio", "ratio", "{:.2f}"),
               ("change_s", "new handle set + first solve", "{:.2f} s"),
               ("igl_change_s", "libigl: precompute + 1 iteration", "{:.2f} s"),
               ("speedup", "speed-up", "{:.1f}×"), ("peak_rss_mb", "peak RSS (process)", "{:.0f} MB")])
    extra = []
    if sub_rows:
        extra.append(
            f"Subspace step (r = {SUBSPACE_R} eigenvectors, gradient penalty; lifted = 30; handle "
            f"columns; icospheres: 50 point handles, against the libigl runs above; the armadillo "
            "arm scene: its 5,234-vertex ROI and 2,019 packed handles, against libigl with b = "
            f"handles ∪ fixed on the whole mesh), medians of {repeats}; setup = a new handle set "
            "+ its first iteration (the basis and its Gram matrices are per editor)\n\n" + markdown_table(sub_rows, [
                ("mesh", "mesh"), ("dtype", "basis"), ("k", "subspace size k"),
                ("it_ms", "1 iteration", "{:.1f} ms"), ("igl_it_ms", "libigl: 1 iteration", "{:.1f} ms"),
                ("it_ratio", "ratio", "{:.2f}"), ("setup_s", "new handle set + first iteration", "{:.3f} s"),
                ("igl_change_s", "libigl: precompute + 1 iteration", "{:.2f} s"),
                ("speedup", "speed-up", "{:.1f}×"), ("diff", "max |U32 − U64| / diag", "{}"),
                ("peak_rss_mb", "peak RSS (process)", "{:.0f} MB")]))
    if regions:
        extra.append(region_table(armadillo=armadillo, sizes=(7,) if sizes is None else sizes[-1:],
                                  hard=armadillo))
    if anderson:
        extra.append(anderson_table())
    if extra:
        res.extra = "\n\n".join(extra)
    return res


#: eigenvectors of the subspace benchmark
SUBSPACE_R = 300


def _iteration(ed, H, C, U, repeats):
    """Seconds per editor iteration from ``U``: the median of 6-iteration solves minus the
    median of 1-iteration ones, over 5 (the set-up of a run cancels)."""
    t1 = median_time(lambda: ed.solve(H, C, iterations=1, init=U), repeats)
    t6 = median_time(lambda: ed.solve(H, C, iterations=6, init=U), repeats)
    return (t6 - t1) / 5


def _igl_iteration(C, data, U):
    """One libigl ``arap_solve`` iteration per call, warm-started from the previous one (run
    once here so that its first, colder call is not timed)."""
    st = {"U": np.array(U, dtype=np.float64)}

    def it():
        st["U"] = igl.arap_solve(C, data, st["U"])
    it()
    return it


def _subspace_scene_row(name, repeats):
    """The hard case: a shipped scene's ROI and its many handles (the armadillo's arm: 2,019
    handles packed in the hand), the subspace step against libigl on the whole mesh with
    ``b = handles ∪ fixed``."""
    from ..kernels.spectral import SpectralKernel
    from ..study.rotation import scene_path
    sc = load_scene(scene_path(name))  # the repository's scenes/ (its mesh is in ../shared)
    m, roi = sc.mesh, sc.roi
    H, C = sc.solver_handles(), sc.solver_targets(1.0)
    log(f"subspace on {name}: {m.n} vertices, ROI {roi.n}, {H.size} handles")
    K = SpectralKernel(m, min(SUBSPACE_R, roi.n), "gradient", roi=roi, progress=False)
    ed = Editor(m, K, roi=roi, step="subspace", accelerate=None)
    U = ed.solve(H, C, iterations=3).U
    it = _iteration(ed, H, C, U, repeats)

    def change():
        ed.reset()
        ed.solve(H, C, iterations=1, init=U)
    t_change = median_time(change, max(3, repeats // 2))
    b = np.concatenate([H, roi.fixed])
    bc = np.vstack([C, m.V[roi.fixed]])
    it_lib = median_time(_igl_iteration(bc, libigl_arap_data(m, b), U), repeats)

    def change_igl():
        igl.arap_solve(bc, libigl_arap_data(m, b), U)
    t_igl = median_time(change_igl, max(3, repeats // 2))
    row = {"mesh": f"{name} ({m.n}, ROI {roi.n}, {H.size} handles)", "dtype": "float64",
           "k": ed._problem.size, "it_ms": 1e3 * it, "igl_it_ms": 1e3 * it_lib,
           "it_ratio": it / it_lib, "setup_s": t_change, "igl_change_s": t_igl,
           "speedup": t_igl / t_change, "diff": "-", "peak_rss_mb": peak_rss_mb()}
    log(f"  k = {row['k']}, iteration {1e3*it:.1f} ms vs {1e3*it_lib:.1f} ms; new handle set "
        f"{t_change:.3f} s vs {t_igl:.2f} s")
    return row


def _subspace_row(m, H, C, H2, C2, U, it_igl, change_igl, dtype, repeats, ref=None):
    """One subspace row: iteration and handle-set change, each timed beside libigl's; and
    the positions after 20 iterations, compared with ``ref`` (another dtype's) when given."""
    from ..kernels.spectral import SpectralKernel
    K = SpectralKernel(m, SUBSPACE_R, "gradient", dtype=dtype, progress=False)
    ed = Editor(m, K, step="subspace", accelerate=None)
    U1 = ed.solve(H, C, iterations=3, init=U).U  # the fixed Gram matrices, numba compiled
    it = _iteration(ed, H, C, U1, repeats)
    it_lib = median_time(it_igl, repeats)

    def change():
        ed.reset()
        ed.solve(H2, C2, iterations=1, init=U1)
    t_change = median_time(change, max(3, repeats // 2))
    t_igl = median_time(change_igl, max(3, repeats // 2))
    k = ed._problem.size
    out = ed.solve(H, C, iterations=20, init=U, tol=0).U
    row = {"mesh": f"icosphere {m.n}", "dtype": np.dtype(dtype).name, "k": k, "it_ms": 1e3 * it,
           "igl_it_ms": 1e3 * it_lib, "it_ratio": it / it_lib, "setup_s": t_change,
           "igl_change_s": t_igl, "speedup": t_igl / t_change, "peak_rss_mb": peak_rss_mb(),
           "diff": "-"}
    log(f"  subspace {row['dtype']}: k = {k}, iteration {1e3*it:.1f} ms vs {1e3*it_lib:.1f} ms; "
        f"new handle set {t_change:.3f} s vs {t_igl:.2f} s")
    if ref is not None:
        d = float(np.abs(ref - out).max()) / m.bbox_diagonal
        row["diff"] = f"{d:.1e}"
        log(f"  float32 vs float64 after 20 iterations: {d:.2e} of the diagonal")
    return row, out


def anderson_table(tol=1e-5) -> str:
    """Iterations to a relative energy change below ``tol``, plain vs Anderson, from rest:
    the 90° bend (bar_bend at t = 1) and a 90° twist (bar_twist at t = 0.5; the full 180°
    twist in one step can turn either way and is decided by round-off), plus the energy
    each reaches there and after 3000 iterations."""
    rows = []
    for name, t, label in (("bar_twist", 0.5, "bar_twist, 90° twist"), ("bar_bend", 1.0, "bar_bend, 90° bend")):
        sc = load_scene(shipped_scene(name))
        H, C = sc.handles(), sc.targets(t)
        res = {}
        for acc in (None, "anderson"):
            r = Editor(sc.mesh, accelerate=acc).solve(H, C, iterations=3000, tol=0.0)
            e = np.array(r.energies)
            rel = np.abs(np.diff(e)) / np.abs(e[:-1])
            k = int(np.argmax(rel < tol)) + 1 if np.any(rel < tol) else None
            res[acc] = (k, e[k] if k else float("nan"), e[-1], e)
        (pk, pe, pf, pt), (ak, ae, af, at) = res[None], res["anderson"]
        estar = min(pf, af)  # E*: the lowest energy either reached

        def reach(e):
            hit = np.flatnonzero(e <= estar * (1 + 1e-5))
            return int(hit[0]) + 1 if hit.size else None
        pr, ar = reach(pt), reach(at)
        ratio = f"{pk / ak:.1f}×" if pk and ak else "-"
        ratio2 = f"{pr / ar:.1f}×" if pr and ar else "-"
        rows.append({"edit": label, "it": f"{pk} / {ak}", "ratio": ratio, "e": f"{pe:.8g} / {ae:.8g}",
                     "reach": f"{pr} / {ar}", "ratio2": ratio2, "final": f"{pf:.10g} / {af:.10g}"})
        log(f"  {label}: plain {pk}, Anderson {ak}")
    return markdown_table(rows, [
        ("edit", "edit (from rest)"), ("it", f"iterations to rel. change < {tol:g}: plain / Anderson"),
        ("ratio", "ratio"), ("e", "energy there: plain / Anderson"),
        ("reach", "iterations to E ≤ E*(1 + 1e-5): plain / Anderson"), ("ratio2", "ratio"),
        ("final", "after 3000 iterations: plain / Anderson")])


def region_edit(m, kind, frac=0.1):
    """Handles and targets of a region edit: the lowest ``frac`` of the vertices along the
    mesh's longest axis fixed, the highest ``frac`` bent (60° about an axis across),
    twisted (90° about the long axis) or pulled (a translation of 0.2 diagonal along the
    axis and 0.1 across)."""
    from scipy.spatial.transform import Rotation
    V = m.V
    ext = V.max(axis=0) - V.min(axis=0)
    ax = int(np.argmax(ext))
    other = [a for a in range(3) if a != ax]
    o = np.argsort(V[:, ax], kind="stable")
    k = int(frac * m.n)
    F, Mv = o[:k], o[-k:]
    X, d = V[Mv], m.bbox_diagonal
    c = X.mean(axis=0)
    if kind == "pull":
        t = np.zeros(3)
        t[ax], t[other[0]] = 0.2 * d, 0.1 * d
        Y = X + t
    else:
        axis = np.zeros(3)
        axis[other[0] if kind == "bend" else ax] = 1.0
        angle = np.radians(60 if kind == "bend" else 90)
        Y = (X - c) @ Rotation.from_rotvec(angle * axis).as_matrix().T + c
    return np.concatenate([F, Mv]), np.vstack([V[F], Y])


#: iteration cap and energy tolerance of the region edits (all three solvers)
REGION_ITERATIONS, REGION_TOL = 300, 1e-6

#: the region edits also report when the subspace run's energy first came within this
#: factor of classic ARAP's converged energy (issue 20's energy target)
REGION_NEAR = 1.10


def _backend(no_cholmod):
    """Context: ``ARAP_GLE_NO_CHOLMOD`` set (``no_cholmod``) or unset for the block, and the
    backend's name for the table (CHOLMOD only when it imports)."""
    import contextlib
    import os
    from solvers.backends import NO_CHOLMOD_ENV, has_cholmod

    @contextlib.contextmanager
    def ctx():
        old = os.environ.get(NO_CHOLMOD_ENV)
        if no_cholmod:
            os.environ[NO_CHOLMOD_ENV] = "1"
        else:
            os.environ.pop(NO_CHOLMOD_ENV, None)
        try:
            yield "CHOLMOD" if has_cholmod() else "no CHOLMOD"
        finally:
            if old is None:
                os.environ.pop(NO_CHOLMOD_ENV, None)
            else:
                os.environ[NO_CHOLMOD_ENV] = old
    return ctx()


#: the region edits of the largest meshes (the 164k icosphere: one edit, minutes each)
LARGE_KINDS = ("bend",)


def region_table(armadillo=True, sizes=(7,), kinds=("bend", "twist", "pull"), repeats=3,
                 backends=(True, False), hard=True, converge=True) -> str:
    """The region edits (10% fixed, 10% moved) converged by classic ARAP (this project's
    editor, exact gradient kernel; the fixed 10% its boundary) and by the subspace step with
    handle regions (r = 300), Anderson-accelerated both, to a relative energy change of
    1e-6; per mesh also one iteration and a new handle set plus its first iteration against
    libigl's ``arap_solve`` (plain iterations), and the peak memory. Each case first with
    ``ARAP_GLE_NO_CHOLMOD=1`` (``backends``: True = without CHOLMOD), then with CHOLMOD
    when installed; icospheres (``sizes``) with :data:`LARGE_KINDS` only; ``hard``: the
    armadillo arm scene (2,019 packed handles, its ROI) too; ``converge=False``: only the
    first edit's iteration and new-handle-set columns (no converged runs: the set-up
    against libigl in minutes). Markdown."""
    from .meshes import shared_meshes_dir
    from ..mesh.io import load_mesh
    meshes = []
    shared = shared_meshes_dir()
    for name in ("fertility.off",) + (("armadillo.obj",) if armadillo else ()):
        p = shared / name if shared is not None else None
        if p is not None and p.exists():
            meshes.append((name, lambda p=p: load_mesh(p), kinds))
        else:
            log(f"region edits: {name} not found, skipped")
    for s in sizes:
        meshes.append((f"icosphere {s}", lambda s=s: icosphere(s),
                       tuple(k for k in kinds if k in LARGE_KINDS) or kinds[:1]))
    rows = []
    for name, make, ks in meshes:
        for no_cholmod in backends:
            with _backend(no_cholmod) as backend:
                rows += _region_rows(name, make, ks if converge else ks[:1], repeats, backend,
                                     converge)
    if hard:
        for no_cholmod in backends:
            with _backend(no_cholmod) as backend:
                try:
                    r = _subspace_scene_row("armadillo_arm", repeats)
                except (FileNotFoundError, SceneError) as exc:
                    log(f"hard case skipped: {exc}")
                    break
                rows.append({"mesh": r["mesh"], "backend": backend, "edit": "scene (t = 1)",
                             "k": r["k"], "it_ms": r["it_ms"], "igl_it_ms": r["igl_it_ms"],
                             "setup_s": r["setup_s"], "igl_setup_s": r["igl_change_s"],
                             "peak_rss_mb": r["peak_rss_mb"]})
    for r in rows:
        if "it_ms" in r:
            r["it_ratio"] = r["it_ms"] / r["igl_it_ms"]
            r["speedup"] = r["igl_setup_s"] / r["setup_s"]
    cols = [("mesh", "mesh"), ("backend", "backend"), ("edit", "edit"), ("l", "handles"),
            ("regions", "regions"), ("k", "k"), ("c_it", "classic: iterations"),
            ("c_s", "classic: time", "{:.2f} s"), ("s_it", "subspace: iterations"),
            ("s_s", "subspace: time (new handle set + run)", "{:.2f} s"),
            ("rounds", "subspace: enrichment rounds"),
            ("s_parts", "subspace: new handle set / enrichment / iterations",
             lambda v: v if isinstance(v, str) else "{:.2f} / {:.2f} / {:.2f} s".format(*v)),
            ("near_s", f"subspace: time to {REGION_NEAR:g}× classic's energy",
             lambda v: v if isinstance(v, str) else f"{v:.2f} s"),
            ("ratio", "energy subspace / classic", "{:.3f}"), ("res", "handles / diag", "{:.1e}"),
            ("it_ms", "subspace: 1 iteration", "{:.1f} ms"), ("igl_it_ms", "libigl: 1 iteration", "{:.1f} ms"),
            ("it_ratio", "ratio", "{:.2f}"),
            ("setup_s", "subspace: new handle set + 1 iteration", "{:.2f} s"),
            ("igl_setup_s", "libigl: precompute + 1 iteration", "{:.2f} s"),
            ("speedup", "speed-up", "{:.1f}×"),
            ("basis_s", "basis + editor (once per mesh)", "{:.1f} s"),
            ("peak_rss_mb", "peak RSS (process)", "{:.0f} MB")]
    return (f"Region edits (issue 20): lowest 10% of the vertices along the longest axis fixed, "
            f"highest 10% bent 60°, twisted 90° or pulled; classic ARAP (exact gradient kernel) "
            f"and the subspace step with handle regions (r = {SUBSPACE_R}, lifted 30), Anderson, "
            f"to a relative energy change of {REGION_TOL:g} (at most {REGION_ITERATIONS} "
            f"iterations); one iteration and a new handle set plain, against libigl's arap_solve "
            f"(b = all handles), medians of {repeats}; the hard case: the armadillo arm scene's "
            f"ROI and 2,019 packed handles against libigl with b = handles ∪ fixed\n\n"
            + markdown_table(rows, cols))


def _enrich_clock():
    """Context: a one-element list that sums the seconds spent in
    :meth:`~arap_gle.methods.subspace.SubspaceStep.enrich` inside the block (the region
    table's split of a converged subspace run into new handle set / enrichment / the rest)."""
    import contextlib
    import time
    from ..methods.subspace import SubspaceStep

    @contextlib.contextmanager
    def ctx():
        spent, orig = [0.0], SubspaceStep.enrich

        def timed(self, *a, **k):
            t = time.perf_counter()
            try:
                return orig(self, *a, **k)
            finally:
                spent[0] += time.perf_counter() - t
        SubspaceStep.enrich = timed
        try:
            yield spent
        finally:
            SubspaceStep.enrich = orig
    return ctx()


def _region_rows(name, make, kinds, repeats, backend, converge=True):
    """The rows of :func:`region_table` for one mesh and backend (``converge=False``: the
    iteration and set-up columns only)."""
    import time
    from ..kernels.spectral import SpectralKernel
    m = make()
    log(f"region edits on {name} ({m.n} vertices), {backend}")
    t = time.perf_counter()
    K = SpectralKernel(m, min(SUBSPACE_R, m.n - 1), "gradient", progress=False)
    sub = Editor(m, K, step="subspace")
    t_basis = time.perf_counter() - t
    classic = Editor(m)
    if converge:
        # the converged runs compare the methods, not the process's first calls: numba's
        # cache loads and first allocations (1 s of a 2.3 s fertility pull) go here
        H, C = region_edit(m, kinds[0])
        for ed in (classic, sub):
            ed.solve(H, C, iterations=2, tol=0)
    rows = []
    for kind in kinds:
        H, C = region_edit(m, kind)
        row = {"mesh": f"{name} ({m.n})", "backend": backend, "edit": kind, "l": H.size,
               "basis_s": t_basis}
        if converge:
            classic.reset()
            t = time.perf_counter()
            rc = classic.solve(H, C, iterations=REGION_ITERATIONS, tol=REGION_TOL)
            tc = time.perf_counter() - t
            sub.reset()
            with _enrich_clock() as spent:
                t = time.perf_counter()
                run = sub.begin(H, C, iterations=REGION_ITERATIONS, tol=REGION_TOL)
                t_set = time.perf_counter() - t
                stamps = []  # seconds since the start after every iteration (the same iterates)
                while not run.done:
                    run.step(1)
                    stamps.append(time.perf_counter() - t)
                rs = run.result()
                ts = time.perf_counter() - t
            step = sub.global_step
            # time to an energy within REGION_NEAR of classic ARAP's converged one
            near = np.flatnonzero(np.asarray(rs.energies) <= REGION_NEAR * rc.energies[-1])
            t_near = stamps[min(near[0], len(stamps) - 1)] if near.size and stamps else None
            row.update(k=step.size, regions=f"{len(step.regions)} ({len(step.fixed)} fixed)",
                       c_it=rc.iterations, c_s=tc, s_it=rs.iterations, s_s=ts,
                       ratio=rs.energies[-1] / rc.energies[-1],
                       res=rs.handle_residual / m.bbox_diagonal,
                       near_s=t_near if t_near is not None else "never", rounds=step.rounds,
                       s_parts=(t_set, spent[0], ts - t_set - spent[0]))
        if kind == kinds[0]:
            plain = Editor(m, K, step="subspace", accelerate=None)
            U = plain.solve(H, C, iterations=3).U
            it = _iteration(plain, H, C, U, repeats)

            def change():
                plain.reset()
                plain.solve(H, C, iterations=1, init=U)
            t_change = median_time(change, repeats)
            it_lib = median_time(_igl_iteration(C, libigl_arap_data(m, H), U), repeats)

            def change_igl():
                igl.arap_solve(C, libigl_arap_data(m, H), U)
            t_igl = median_time(change_igl, repeats)
            row.update(it_ms=1e3 * it, igl_it_ms=1e3 * it_lib, setup_s=t_change,
                       igl_setup_s=t_igl)
            if not converge:
                step = plain.global_step
                row.update(k=step.size, regions=f"{len(step.regions)} ({len(step.fixed)} fixed)")
            del plain
        row["peak_rss_mb"] = peak_rss_mb()
        if converge:
            log(f"  {kind}: classic {rc.iterations} it {tc:.2f} s; subspace {rs.iterations} it "
                f"{ts:.2f} s, energy ratio {row['ratio']:.3f}, k = {row['k']}")
        if "setup_s" in row:
            log(f"  {kind}: new handle set + 1 iteration {row['setup_s']:.2f} s vs libigl's "
                f"{row['igl_setup_s']:.2f} s; iteration {row['it_ms']:.1f} ms vs "
                f"{row['igl_it_ms']:.1f} ms")
        rows.append(row)
    del sub, classic, K
    m.cache.clear()
    return rows
