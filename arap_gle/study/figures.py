"""The paper's diffusion wavelet figures (§7, Figs. 1–3), rendered headless, and the
measurements that go with them.

``arap-gle figure fig1|fig2|fig3|roi|all [--out docs]`` writes ``fig1.png``, ``fig2.png``,
``fig3.png``, ``roi.png``; ``arap-gle figure scale [--subdivisions 7]`` writes ``scale.png``
(the butterfly effect on the 163,842-vertex icosphere, :func:`figure_scale`, with the
cap-bump rows of the localised heat frame and the eigenbasis by the subspace step,
:func:`scale_subspace_edits`); ``arap-gle figure measure`` prints markdown tables
(:func:`wavelet_measurements`, :func:`roi_measurements`).

``roi.png`` is the butterfly effect (paper §5 and §7): a small bump on the 642-vertex
icosphere with the global eigenbasis, with the Dirichlet eigenbasis of a region of interest
around the bump, and with diffusion wavelets (``scenes/butterfly_*.toml``), coloured by
displacement on one scale.

Every panel is GLE (:func:`~arap_gle.gle.gle_solve`) with a
:class:`~arap_gle.wavelets.WaveletKernel` (``m = 12`` levels, penalties ``μ = 1/j^α``) or
naive cotangent Laplacian editing (:func:`~arap_gle.linear.naive_laplacian`), under the
constraints of the shipped scenes ``scenes/paper_fig*.toml``. Constraints are hard
(``γ = 0``): the paper's figures show the handles on their targets (Fig. 2's band squeezed
to exactly half its radius), and with the paper's literal penalties at α = 16 (``1/μ`` up
to ``12^16 ≈ 2e17``) a γ of 1e-3, or even 1, gives the same result as 0 to ~1e-13; at
α = 0 (``K = I``) γ = 1e-3 would only shorten the handle moves by 0.1%.

Fig. 3 adds, next to the paper's ``m = 12``, the linear mesh operator with ``m`` chosen by
the paper's own rule (build until ``V_m`` is one-dimensional), the mesh heat operator in
physical time with its own defaults (``"mesh"``, :mod:`arap_gle.kernels.heat`, issue 21),
and a reference row with the constraints of Fig. 3b on the icosphere.

Wavelet panels are red and Laplacian panels green, as in the paper; handle vertices are
dark dots. Each wavelet panel is shown for both diffusion operators: the paper's
point-cloud kNN operator and the mesh-native cotangent operator (NOTES.md §6).
"""
from __future__ import annotations

import re
import sys
import tempfile
from pathlib import Path

import numpy as np

from ..gle import gle_solve
from ..kernels.wavelets import WaveletKernel
from ..methods.linear import naive_laplacian
from ..scene.data import shipped_scene
from ..scene.loader import load_scene
from ..scene.runner import run_scene
from ..tables import markdown_table
from ..render.frames import UP_DIRS, init_headless

__all__ = ["figure1", "figure2", "figure3", "figure_roi", "wavelet_measurements",
           "refinement_errors", "REFINEMENT_MESHES", "REFINEMENT_METHODS", "figure_scale",
           "scale_edits", "scale_measurements", "SCALE_SUBDIVISIONS", "scale_subspace_edits",
           "scale_subspace_measurements", "SCALE_BUMP_RADIUS",
           "roi_measurements", "butterfly_edits", "fig1_area_fractions", "fig3_distances",
           "ALPHAS", "LEVELS", "GAMMA", "BUTTERFLY"]

#: the α of the paper's Fig. 1
ALPHAS = (0, 1, 2, 4, 8, 16)
#: m, the number of wavelet levels (paper §7)
LEVELS = 12
#: α of Figs. 2 and 3
ALPHA_23 = 16
#: the GLE soft-constraint weight used in every panel (hard constraints)
GAMMA = 0.0

OPERATORS = ("pointcloud", "mesh")
OPERATOR_LABEL = {"pointcloud": "point-cloud kNN\noperator (paper)",
                  "mesh": "mesh heat operator\n(physical time, M-orthonormal)",
                  "mesh-linear": "mesh operator I - tau S\n(cotangent, M-orthonormal)"}
_SHORT = {"pointcloud": "point cloud", "mesh": "mesh heat", "mesh-linear": "mesh I − τS",
          "pointcloud-resampled": "point cloud, resampled"}


def _levels_for(operator, levels=LEVELS):
    """The paper's m = 12 for the point cloud and the linear mesh operator; the heat
    operator's own rule (``levels=None``: :func:`arap_gle.kernels.heat.heat_schedule`)."""
    return None if operator == "mesh" else levels
_RED = (0.86, 0.22, 0.20)
_GREEN = (0.25, 0.68, 0.30)
_HANDLE = (0.08, 0.10, 0.25)
_PANEL = 600



# --------------------------------------------------------------------------------------
# scenes and edits
# --------------------------------------------------------------------------------------
def _scene(name):
    return load_scene(shipped_scene(name))


def _scene_on_icosphere(name, subdivisions=3):
    """The scene ``name`` with its ``[mesh]`` table replaced by ``icosphere(subdivisions)``
    (same handle selections and transforms, evaluated on the icosphere)."""
    text = shipped_scene(name).read_text()
    text, k = re.subn(r"\[mesh\][\s\S]*?(?=\n\[)",
                      f'[mesh]\ngenerate = "icosphere"\nsubdivisions = {int(subdivisions)}\n', text,
                      count=1)
    if k != 1:
        raise ValueError(f"{shipped_scene(name)}: no [mesh] table to replace")
    with tempfile.TemporaryDirectory() as tmp:
        p = Path(tmp) / f"{name}_icosphere.toml"
        p.write_text(text)
        return load_scene(p)


def _constraints(scene):
    H = scene.handles()
    C = scene.targets(1.0)
    return H, C


def _kernel(mesh, operator, levels, penalty, progress, **params):
    """``WaveletKernel``, or for ``operator="pointcloud-resampled"`` the point cloud on even
    surface samples (:class:`~arap_gle.kernels.resampled.ResampledWaveletKernel`)."""
    if operator == "pointcloud-resampled":
        from ..kernels.resampled import ResampledWaveletKernel
        return ResampledWaveletKernel(mesh, levels, penalty, **params)
    return WaveletKernel(mesh, operator, levels=levels, penalty=penalty, progress=progress, **params)


def wavelet_edit(mesh, H, C, operator, alpha, levels=LEVELS, gamma=GAMMA, progress=True, **params):
    """Positions after GLE with a wavelet kernel (``μ = 1/j^α``), handles ``H`` → ``C``."""
    K = _kernel(mesh, operator, levels, ("alpha", alpha), progress, **params)
    # at α = 16, K[H, H] spans ~17 orders of magnitude on the lon-lat sphere: GLEProblem
    # then solves in coefficient space (handles met to ~1e-15)
    return mesh.V + gle_solve(K, H, C - mesh.V[H], gamma=gamma)


def laplacian_edit(mesh, H, C, gamma=GAMMA):
    """Naive cotangent Laplacian editing (the paper's green comparison)."""
    return naive_laplacian(mesh, H, C, gamma=gamma)


# --------------------------------------------------------------------------------------
# rendering
# --------------------------------------------------------------------------------------
def _polyscope(size):
    ps = init_headless(size, size)  # one headless initialisation per process
    ps.set_ground_plane_mode("none")
    try:
        ps.set_SSAA_factor(2)  # anti-aliased silhouettes and edges
    except Exception:  # pragma: no cover - older polyscope
        pass
    return ps


def _shot(ps, V, F, color, camera, points=None, point_radius=0.012, edges=True):
    """One panel as an (h, w, 3) uint8 image."""
    ps.remove_all_structures()
    ps.register_surface_mesh("mesh", np.asarray(V, dtype=np.float64), np.asarray(F), color=color,
                             smooth_shade=True, edge_width=0.5 if edges else 0.0,
                             edge_color=(0.30, 0.18, 0.16) if color == _RED else (0.15, 0.30, 0.15))
    return _points_and_screenshot(ps, points, _HANDLE, point_radius, camera)


def _points_and_screenshot(ps, points, color, radius, camera):
    """Add the handle points, look through ``camera``, take the panel's image."""
    if points is not None and len(points):
        pc = ps.register_point_cloud("handles", np.asarray(points, dtype=np.float64))
        pc.set_color(color)
        pc.set_radius(radius, relative=False)
    ps.set_up_dir(UP_DIRS[camera.get("up", "z")])
    ps.look_at(tuple(float(c) for c in camera["eye"]), tuple(float(c) for c in camera["target"]))
    img = np.asarray(ps.screenshot_to_buffer(transparent_bg=False))
    ps.remove_all_structures()
    return img[..., :3].copy()


def _crop_common(panels, margin=10):
    """Crop every panel to the union of the non-background pixels of all of them."""
    imgs = [img for r in panels for img in r if img is not None]
    bg = imgs[0][0, 0].astype(int)
    mask = np.zeros(imgs[0].shape[:2], bool)
    for img in imgs:
        mask |= np.abs(img.astype(int) - bg).sum(axis=-1) > 12
    if not mask.any():
        return panels
    ys, xs = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    y0, y1 = max(ys[0] - margin, 0), min(ys[-1] + margin + 1, mask.shape[0])
    x0, x1 = max(xs[0] - margin, 0), min(xs[-1] + margin + 1, mask.shape[1])
    return [[None if img is None else img[y0:y1, x0:x1] for img in r] for r in panels]


def _tile(panels, titles, row_labels, path, suptitle, col_titles_only=False):
    """Tile ``panels[r][c]`` (images or None) with matplotlib and write ``path``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    panels = _crop_common(panels)
    rows, cols = len(panels), max(len(r) for r in panels)
    h, w = next(img.shape[:2] for r in panels for img in r if img is not None)
    lines = max(1 + str(t).count("\n") for r in titles for t in r if t)
    pw = 2.35                          # panel width, inches
    th = 0.04 + 0.15 * lines           # title height per row
    ph = pw * h / w + th
    W, Ht = pw * cols + 0.5, ph * rows + 0.35
    fig = Figure(figsize=(W, Ht), dpi=min(200.0, 2400.0 / W))
    FigureCanvasAgg(fig)
    gs = fig.add_gridspec(rows, cols, left=0.48 / W, right=0.998, top=1 - (0.3 + th) / Ht, bottom=0.005, wspace=0.03, hspace=th / (ph - th))
    for r in range(rows):
        for c in range(cols):
            ax = fig.add_subplot(gs[r, c])
            ax.set_xticks([])
            ax.set_yticks([])
            for s in ax.spines.values():
                s.set_visible(False)
            img = panels[r][c] if c < len(panels[r]) else None
            if img is None:
                ax.set_axis_off()
                continue
            ax.imshow(img)
            t = titles[r][c]
            if t:
                ax.set_title(t, fontsize=8.5, pad=2)
            if c == 0 and row_labels[r]:
                ax.set_ylabel(row_labels[r], fontsize=8.5)
    fig.suptitle(suptitle, fontsize=10)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    return path


# --------------------------------------------------------------------------------------
# the figures
# --------------------------------------------------------------------------------------
def figure1(out="docs", size=_PANEL):
    """Paper Fig. 1: icosphere (642 vertices), south pole fixed, north pole raised by 1.

    Rows: the two operators; columns: α = 0, 1, 2, 4, 8, 16 (m = 12) and, last, naive
    cotangent Laplacian editing (green, the same in both rows).
    """
    s = _scene("paper_fig1")
    mesh, (H, C) = s.mesh, _constraints(s)
    cam = dict(s.camera or {})
    ps = _polyscope(size)
    lap = _shot(ps, laplacian_edit(mesh, H, C), mesh.F, _GREEN, cam, C, 0.04)
    panels, titles, labels = [], [], []
    for op in OPERATORS:
        row, trow = [], []
        for a in ALPHAS:
            U = wavelet_edit(mesh, H, C, op, a, levels=_levels_for(op))
            row.append(_shot(ps, U, mesh.F, _RED, cam, C, 0.04))
            trow.append(f"α = {a}")
        row.append(lap)
        trow.append("Laplacian editing")
        panels.append(row)
        titles.append(trow)
        labels.append(OPERATOR_LABEL[op])
    return _tile(panels, titles, labels, Path(out) / "fig1.png",
                 f"Fig. 1: diffusion wavelet GLE (red; m = {LEVELS}, μ = 1/j^α, γ = 0) vs naive "
                 f"Laplacian editing (green). Icosphere n = {mesh.n}: south pole fixed, north pole +1 in z")


def figure2(out="docs", size=_PANEL):
    """Paper Fig. 2: icosphere, band ``|z| < 0.1`` squeezed to half its radius, caps
    ``|z| > 0.7`` fixed; m = 12, α = 16, both operators, and Laplacian editing."""
    s = _scene("paper_fig2")
    mesh, (H, C) = s.mesh, _constraints(s)
    cam = dict(s.camera or {})
    ps = _polyscope(size)
    row, trow = [], []
    for op in OPERATORS:
        row.append(_shot(ps, wavelet_edit(mesh, H, C, op, ALPHA_23, levels=_levels_for(op)),
                         mesh.F, _RED, cam, C))
        trow.append(f"wavelets, {_SHORT[op]} operator")
    row.append(_shot(ps, laplacian_edit(mesh, H, C), mesh.F, _GREEN, cam, C))
    trow.append("Laplacian editing")
    return _tile([row], [trow], [f"icosphere, n = {mesh.n}"], Path(out) / "fig2.png",
                 f"Fig. 2: |z| < 0.1 squeezed (x, y → x/2, y/2), |z| > 0.7 fixed; "
                 f"m = {LEVELS}, α = {ALPHA_23}, γ = 0")


def figure3(out="docs", size=_PANEL):
    """Paper Fig. 3: the longitude–latitude sphere (642 vertices). Row a): the constraints
    of Fig. 2; row b): the squeezed circle through the poles (``|x| < 0.1``, caps
    ``|x| > 0.7``); a last row shows b) on the icosphere for reference. Columns: the two
    operators with m = 12 and α = 16; the mesh operator once more with the paper's rule for
    m instead of its number (build until ``V_m`` is one-dimensional: 17 levels on this
    sphere, whose tiny polar triangles make ``τ = 1/λ_max`` small, so that 12 levels stop
    at too fine a scale); and Laplacian editing."""
    rows = [("a) lon-lat sphere", _scene("paper_fig3a")),
            ("b) lon-lat sphere", _scene("paper_fig3b")),
            ("b) on the icosphere (reference)", _scene_on_icosphere("paper_fig3b"))]
    ps = _polyscope(size)
    panels, titles, labels = [], [], []
    for label, s in rows:
        mesh, (H, C) = s.mesh, _constraints(s)
        cam = dict(s.camera or {})
        row, trow = [], []
        for op, levels in (("pointcloud", LEVELS), ("pointcloud-resampled", LEVELS),
                           ("mesh-linear", LEVELS), ("mesh", None)):
            U = wavelet_edit(mesh, H, C, op, ALPHA_23, levels=levels)
            row.append(_shot(ps, U, mesh.F, _RED, cam, C))
            m = _n_levels(mesh, op, levels)
            trow.append(f"wavelets, {_SHORT[op]}, m = {m}"
                        + ("\n(default)" if op == "mesh" else "" if levels else "\n(until dim V_m = 1)"))
        row.append(_shot(ps, laplacian_edit(mesh, H, C), mesh.F, _GREEN, cam, C))
        trow.append("Laplacian editing")
        panels.append(row)
        titles.append(trow)
        labels.append(f"{label}, n = {mesh.n}")
    return _tile(panels, titles, labels, Path(out) / "fig3.png",
                 f"Fig. 3: non-uniform (longitude-latitude) sampling; α = {ALPHA_23}, γ = 0")


def _n_levels(mesh, operator, levels, **params):
    return _kernel(mesh, operator, levels, ("alpha", 1), False, **params).n_levels


# --------------------------------------------------------------------------------------
# measurements
# --------------------------------------------------------------------------------------
def fig1_area_fractions(alphas=ALPHAS, threshold=0.01, levels=LEVELS, progress=True):
    """Fig. 1: the fraction of the sphere's area (Voronoi mass) whose displacement exceeds
    ``threshold`` × the handle displacement (1), per operator and α, and for Laplacian
    editing. Returns ``{("pointcloud", α): frac, ("mesh", α): frac, ("laplacian", None): frac}``."""
    s = _scene("paper_fig1")
    mesh, (H, C) = s.mesh, _constraints(s)
    d = float(np.linalg.norm(C - mesh.V[H], axis=1).max())
    area = mesh.mass.sum()

    def frac(U):
        return float(mesh.mass[np.linalg.norm(U - mesh.V, axis=1) > threshold * d].sum() / area)

    out = {}
    for op in OPERATORS:
        for a in alphas:
            out[(op, a)] = frac(wavelet_edit(mesh, H, C, op, a, levels=_levels_for(op, levels),
                                             progress=progress))
    out[("laplacian", None)] = frac(laplacian_edit(mesh, H, C))
    return out


def _surface_distance(U1, F1, U2, F2):
    """Symmetrised mean (and max) distance between two surfaces: the mean over the
    vertices of each of the distance to the other surface, averaged over both ways."""
    import igl

    a = np.sqrt(np.maximum(igl.point_mesh_squared_distance(U1, U2, np.asarray(F2))[0], 0))
    b = np.sqrt(np.maximum(igl.point_mesh_squared_distance(U2, U1, np.asarray(F1))[0], 0))
    return 0.5 * (float(a.mean()) + float(b.mean())), max(float(a.max()), float(b.max()))


def fig3_distances(progress=True):
    """Fig. 3: distance between the deformed longitude–latitude sphere and the deformed
    icosphere under the same constraints (a: the Fig. 2 constraints, b: the circle through
    the poles), per method. Returns ``{(case, method): (mean, max, levels)}`` where
    ``levels`` is ``(m on the lon-lat sphere, m on the icosphere)`` (``None`` for the
    non-wavelet rows).

    Methods: ``rest`` (the undeformed spheres: the discretisation floor), ``laplacian``;
    wavelets with ``m = 12`` and with ``m`` chosen by the paper's rule (build until ``V_m``
    is one-dimensional, ``levels=None``), for the point-cloud operator, the linear mesh
    operator ``"mesh-linear"`` with its default ``τ = 1/λ_max`` per mesh, and the same with
    one ``τ`` for both meshes (the smaller default, the lon-lat sphere's: its tiny polar
    triangles make its ``λ_max`` ~16 times the icosphere's, which shifts every level by
    about 4); and the heat operator in physical time ``"mesh"`` with its defaults (key
    ``(case, "mesh", None)``; :mod:`arap_gle.kernels.heat`).
    """
    from ..kernels.diffusion import default_tau

    cases = {"a": (_scene("paper_fig3a"), _scene("paper_fig2")),
             "b": (_scene("paper_fig3b"), _scene_on_icosphere("paper_fig3b"))}
    out = {}
    for case, (uv, ico) in cases.items():
        tau = min(default_tau(uv.mesh), default_tau(ico.mesh))
        for name in ("rest", "laplacian"):
            edit = (lambda s: s.mesh.V) if name == "rest" else \
                (lambda s: laplacian_edit(s.mesh, *_constraints(s)))
            out[(case, name)] = _surface_distance(edit(uv), uv.mesh.F, edit(ico), ico.mesh.F) + (None,)
        for name, op, params in (("pointcloud", "pointcloud", {}),
                                 ("pointcloud-resampled", "pointcloud-resampled", {}),
                                 ("mesh-linear", "mesh-linear", {}),
                                 ("mesh-linear, common τ", "mesh-linear", {"tau": tau}),
                                 ("mesh", "mesh", {})):
            for levels in ((None,) if op == "mesh" else (LEVELS,) if op == "pointcloud-resampled"
                           else (LEVELS, None)):
                def edit(s):
                    return wavelet_edit(s.mesh, *_constraints(s), op, ALPHA_23, levels=levels,
                                        progress=progress, **params)
                m = tuple(_n_levels(s.mesh, op, levels, **params) for s in (uv, ico))
                out[(case, name, levels)] = _surface_distance(edit(uv), uv.mesh.F, edit(ico),
                                                              ico.mesh.F) + (m,)
    return out


#: the refinement study's meshes: (label, builder); the last icosphere is the reference
REFINEMENT_MESHES = (("icosphere 2", lambda: _shapes().icosphere(2)),
                     ("icosphere 3", lambda: _shapes().icosphere(3)),
                     ("icosphere 4", lambda: _shapes().icosphere(4)),
                     ("lon-lat 37×70", lambda: _shapes().uv_sphere(37, 70)),
                     ("icosphere 4, north-biased", lambda: _north_biased(_shapes().icosphere(4))),
                     ("random remesh 2500, south-dense", lambda: _random_remeshed(2500)),
                     ("icosphere 5 (reference)", lambda: _shapes().icosphere(5)))
#: the refinement study's methods: (key, label, operator or None for Laplacian editing, levels)
REFINEMENT_METHODS = (("mesh", "wavelets, mesh heat operator (default)", "mesh", None),
                      ("mesh-linear", f"wavelets, mesh I − τS, m = {LEVELS}", "mesh-linear", LEVELS),
                      ("pointcloud", f"wavelets, point cloud, m = {LEVELS}", "pointcloud", LEVELS),
                      ("laplacian", "naive Laplacian editing", None, None))


def _shapes():
    from ..mesh import shapes
    return shapes


def _north_biased(mesh):
    """The sphere ``mesh`` re-parametrised by the polar angle ``θ → π (θ/π)^1.5``: the same
    surface, vertices ~2× denser near the north pole than near the south pole."""
    from ..mesh.mesh import Mesh

    V = mesh.V / np.linalg.norm(mesh.V, axis=1, keepdims=True)
    th = np.arccos(np.clip(V[:, 2], -1, 1))
    ph = np.arctan2(V[:, 1], V[:, 0])
    th2 = np.pi * (th / np.pi) ** 1.5
    W = np.column_stack([np.sin(th2) * np.cos(ph), np.sin(th2) * np.sin(ph), np.cos(th2)])
    return Mesh(W, mesh.F, name=f"{mesh.name} (north-biased)")


def _random_remeshed(n=2500, seed=0, ratio=2.0):
    """A randomly remeshed unit sphere: ``n`` random points (seeded: deterministic) accepted in
    turn when farther than the local spacing from every accepted one (dart throwing), the
    spacing ``ratio`` × smaller in the south than in the north (smoothly in ``z``), the two
    poles first; the convex hull's triangles. Non-uniform, irregular, the same surface."""
    from scipy.spatial import ConvexHull, cKDTree

    from ..mesh.mesh import Mesh

    rng = np.random.default_rng(seed)
    # spacing h(z) = h0 (1 + (ratio − 1)(1 + z)/2): the area ∫ dA / h(z)² sets h0 for n points
    z = np.linspace(-1, 1, 2001)
    dens = 1.0 / (1.0 + (ratio - 1.0) * (1.0 + z) / 2.0) ** 2
    h0 = 0.7 * np.sqrt(2 * np.pi * np.trapezoid(dens, z) / (n * 0.866))
    P = rng.standard_normal((40 * n, 3))
    P /= np.linalg.norm(P, axis=1)[:, None]
    P = np.vstack([[[0, 0, 1.0], [0, 0, -1.0]], P])
    h = h0 * (1.0 + (ratio - 1.0) * (1.0 + P[:, 2]) / 2.0)
    kept = [0, 1]
    tree, pending = None, []
    for i in range(2, P.shape[0]):
        if len(kept) + len(pending) >= n:
            break
        if tree is not None and tree.query_ball_point(P[i], h[i], return_length=True) > 0:
            continue
        if pending and np.min(np.linalg.norm(P[pending] - P[i], axis=1)) < h[i]:
            continue
        if np.min(np.linalg.norm(P[kept[:2]] - P[i], axis=1)) < h[i]:
            continue
        pending.append(i)
        if len(pending) >= 64:   # rebuild the tree of accepted points now and then
            kept += pending
            pending = []
            tree = cKDTree(P[kept])
    kept += pending
    X = P[kept]
    F = ConvexHull(X).simplices
    # outward orientation
    nrm = np.cross(X[F[:, 1]] - X[F[:, 0]], X[F[:, 2]] - X[F[:, 0]])
    flip = (nrm * X[F].mean(axis=1)).sum(axis=1) < 0
    F[flip] = F[flip][:, ::-1]
    return Mesh(X, F, name=f"random remesh ({X.shape[0]} vertices)")


def _sample_field(mesh, U, points):
    """The displacement ``U − V`` at ``points`` (k × 3), linear on the closest triangle."""
    import igl

    F = np.asarray(mesh.F)
    _, fi, C = igl.point_mesh_squared_distance(points, mesh.V, F)
    a, b, c = (mesh.V[F[fi, k]] for k in range(3))
    v0, v1, v2 = b - a, c - a, C - a
    d00, d01, d11 = (v0 * v0).sum(1), (v0 * v1).sum(1), (v1 * v1).sum(1)
    d20, d21 = (v2 * v0).sum(1), (v2 * v1).sum(1)
    den = d00 * d11 - d01 * d01
    w1 = (d11 * d20 - d01 * d21) / den
    w2 = (d00 * d21 - d01 * d20) / den
    D = U - mesh.V
    return (1 - w1 - w2)[:, None] * D[F[fi, 0]] + w1[:, None] * D[F[fi, 1]] + w2[:, None] * D[F[fi, 2]]


def refinement_errors(progress=True, alpha=ALPHA_23):
    """Refinement (issue 21 step 3): the same physical edit (the vertex nearest the north
    pole up 0.3, the one nearest the south pole fixed; α = 16, γ = 0) on icospheres 2–4,
    a lon-lat sphere and a north-biased icosphere 4, against icosphere 5: the largest
    difference of the displacement at the 162 vertices of icosphere 2 (linear on the
    closest triangle). Returns ``{(method key, mesh label): error}``."""
    probe = _shapes().icosphere(2).V
    fields = {}
    for label, make in REFINEMENT_MESHES:
        mesh = make()
        H = np.array([np.argmax(mesh.V[:, 2]), np.argmin(mesh.V[:, 2])])
        C = mesh.V[H] + np.array([[0.0, 0.0, 0.3], [0.0, 0.0, 0.0]])
        for key, _, op, levels in REFINEMENT_METHODS:
            U = laplacian_edit(mesh, H, C) if op is None else \
                wavelet_edit(mesh, H, C, op, alpha, levels=levels, progress=progress)
            fields[(key, label)] = _sample_field(mesh, U, probe)
    ref = REFINEMENT_MESHES[-1][0]
    return {(key, label): float(np.abs(fields[(key, label)] - fields[(key, ref)]).max())
            for key, *_ in REFINEMENT_METHODS for label, _ in REFINEMENT_MESHES[:-1]}


def wavelet_measurements(print_table=True, progress=True) -> str:
    """Both measurements as markdown tables (printed unless ``print_table`` is False)."""
    fr = fig1_area_fractions(progress=progress)
    alpha_cols = [(f"a{a}", f"α = {a}", "{:.3f}") for a in ALPHAS]
    rows1 = [{"method": f"wavelets, {_SHORT[op]} operator", **{f"a{a}": fr[(op, a)] for a in ALPHAS}}
             for op in OPERATORS]
    rows1.append({"method": "naive Laplacian editing (no α)",
                  **{f"a{a}": fr[("laplacian", None)] for a in ALPHAS}})
    dist = fig3_distances(progress=progress)
    keys = [("rest", "undeformed spheres (floor)"), ("laplacian", "naive Laplacian editing")]
    for key, label in (("pointcloud", "wavelets, point-cloud operator"),
                       ("mesh-linear", "wavelets, mesh I − τS, τ = 1/λ_max per mesh"),
                       ("mesh-linear, common τ", "wavelets, mesh I − τS, common τ")):
        keys += [((key, LEVELS), f"{label}, m = {LEVELS}"),
                 ((key, None), f"{label}, m: until dim V_m = 1")]
    keys.append((("pointcloud-resampled", LEVELS), f"wavelets, point cloud on 3n even surface "
                 f"samples, interpolated (paper §7.1), m = {LEVELS}"))
    keys.append((("mesh", None), "wavelets, mesh heat operator, physical time (default)"))
    rows3 = []
    for key, label in keys:
        k = key if isinstance(key, tuple) else (key,)
        (am, ax, ma), (bm, bx, mb) = dist[("a",) + k], dist[("b",) + k]
        ms = "–" if ma is None else (f"{ma[0]}, {ma[1]}" if ma == mb else f"a: {ma}, b: {mb}")
        rows3.append({"method": label, "m": ms, "am": am, "ax": ax, "bm": bm, "bx": bx})
    f4 = "{:.4f}"
    ref = refinement_errors(progress=progress)
    cols4 = [(f"m{i}", label, f4) for i, (label, _) in enumerate(REFINEMENT_MESHES[:-1])]
    rows4 = [{"method": mlabel, **{f"m{i}": ref[(key, label)]
                                   for i, (label, _) in enumerate(REFINEMENT_MESHES[:-1])}}
             for key, mlabel, *_ in REFINEMENT_METHODS]
    table = "\n".join([
        f"### Fig. 1: area fraction moving by more than 1% of the handle displacement "
        f"(icosphere n = 642, m = {LEVELS}, γ = 0)", "",
        markdown_table(rows1, [("method", "method")] + alpha_cols), "",
        f"### Fig. 3: distance between the deformed lon-lat sphere and the deformed "
        f"icosphere, same constraints (α = {ALPHA_23}, γ = 0; unit spheres, n = 642 each)", "",
        markdown_table(rows3, [("method", "method"), ("m", "m (lon-lat, ico)"), ("am", "a) mean", f4),
                               ("ax", "a) max", f4), ("bm", "b) mean", f4), ("bx", "b) max", f4)]), "",
        "mean: average over both meshes' vertices of the distance to the other deformed "
        "surface (symmetrised); max: the larger one-sided Hausdorff distance.", "",
        f"### Refinement: largest displacement difference against {REFINEMENT_MESHES[-1][0]} "
        f"at the 162 vertices of icosphere 2 (north pole +0.3, south pole fixed, α = {ALPHA_23})",
        "", markdown_table(rows4, [("method", "method")] + cols4)])
    if print_table:
        print(table)
    return table


# --------------------------------------------------------------------------------------
# regions of interest: the butterfly effect
# --------------------------------------------------------------------------------------
#: the butterfly-effect scenes and their panel titles
BUTTERFLY = (("butterfly_global", "global eigenbasis, r = 20\n(bi-Laplacian penalties)"),
             ("butterfly_roi", "ROI Dirichlet eigenbasis, r = 20\n(ROI: within 0.8 of the bump)"),
             ("butterfly_wavelets", "diffusion wavelets\n(mesh I − τS, m = 12, α = 4)"))


def butterfly_edits():
    """``[(stem, title, scene, U)]``: the three butterfly scenes solved (their last frame)."""
    out = []
    for stem, title in BUTTERFLY:
        s = _scene(stem)
        out.append((stem, title, s, run_scene(s, progress=False).frames_U[-1]))
    return out


def _shot_scalar(ps, V, F, values, vmax, camera, points=None, point_radius=0.03):
    """One panel coloured by ``values`` (0 .. vmax, one colour map for every panel)."""
    ps.remove_all_structures()
    sm = ps.register_surface_mesh("mesh", np.asarray(V, dtype=np.float64), np.asarray(F),
                                  smooth_shade=True, edge_width=0.5, edge_color=(0.2, 0.2, 0.2))
    sm.add_scalar_quantity("displacement", np.asarray(values, dtype=np.float64), enabled=True,
                           cmap="viridis", vminmax=(0.0, float(vmax)))
    return _points_and_screenshot(ps, points, (0.9, 0.15, 0.15), point_radius, camera)


def figure_roi(out="docs", size=_PANEL):
    """The butterfly effect: a bump of 0.2 at the north pole of the 642-vertex icosphere with
    the global eigenbasis (r = 20; the south pole held), the Dirichlet eigenbasis of an ROI
    around the bump (r = 20), and diffusion wavelets; coloured by the displacement's length
    (0 .. the bump's 0.2, viridis, the same scale in every panel). Seen from the side."""
    edits = butterfly_edits()
    ps = _polyscope(size)
    vmax = max(float(np.linalg.norm(s.targets(1.0) - s.mesh.V[s.handles()], axis=1).max())
               for _, _, s, _ in edits)
    row, trow = [], []
    for stem, title, s, U in edits:
        d = np.linalg.norm(U - s.mesh.V, axis=1)
        H = s.solver_handles()
        cam = dict(s.camera or {})
        row.append(_shot_scalar(ps, U, s.mesh.F, d, vmax, cam, U[H]))
        spread = _spread(s.mesh, U, H)
        trow.append(f"{title}\nmoves {spread['beyond_90']:.0%} of the bump 90° away")
    return _tile([row], [trow], ["icosphere, n = 642"], Path(out) / "roi.png",
                 "The butterfly effect (paper §7): a bump of 0.2 at the north pole; colour = "
                 "displacement (0 .. 0.2)")


def _spread(mesh, U, H, radii=(0.5, 0.8, 1.2, np.pi / 2)):
    """How far an edit of the unit sphere spreads from its bump at vertex ``H[0]``: the
    largest displacement beyond each great-circle radius, relative to the bump's, and the
    area fraction moving by more than 1% of it."""
    d = np.linalg.norm(U - mesh.V, axis=1)
    top = mesh.V[H[0]] / np.linalg.norm(mesh.V[H[0]])
    geo = np.arccos(np.clip(mesh.V @ top / np.linalg.norm(mesh.V, axis=1), -1.0, 1.0))
    bump = float(d[H[0]])
    out = {f"beyond_{r:.2f}": float(d[geo > r].max() / bump) for r in radii}
    out["beyond_90"] = out.pop(f"beyond_{np.pi / 2:.2f}")
    out["area"] = float(mesh.mass[d > 0.01 * bump].sum() / mesh.mass.sum())
    return out


def roi_measurements(print_table=True) -> str:
    """How far each butterfly edit spreads (:func:`_spread`), as a markdown table."""
    rows = []
    for stem, title, s, U in butterfly_edits():
        rows.append({"edit": title.replace("\n", " "), "scene": f"`{stem}`",
                     **_spread(s.mesh, U, s.solver_handles())})
    pct = "{:.1%}"
    table = "\n".join([
        "### Regions of interest: how far a bump of 0.2 at the north pole spreads "
        "(icosphere n = 642, γ = 0)", "",
        markdown_table(rows, [("edit", "edit"), ("scene", "scene"),
                              ("beyond_0.50", "largest move beyond 0.5 rad", pct),
                              ("beyond_0.80", "beyond 0.8 rad (the ROI's radius)", pct),
                              ("beyond_1.20", "beyond 1.2 rad", pct),
                              ("beyond_90", "beyond 90° (southern half)", pct),
                              ("area", "area moving > 1% of the bump", pct)]), "",
        "Moves relative to the bump's 0.2; radii are great-circle angles from the bump. The ROI "
        "is within 0.8 of the bump along edges, so nothing beyond 0.8 rad can move (exactly 0)."])
    if print_table:
        print(table)
    return table


# --------------------------------------------------------------------------------------
# the butterfly effect at scale: ``arap-gle figure scale``
# --------------------------------------------------------------------------------------
#: icosphere subdivisions of ``figure scale`` (7: 163,842 vertices)
SCALE_SUBDIVISIONS = 7
#: the scale figure's panels: the butterfly scenes, the wavelets as the heat default
SCALE_PANELS = (("butterfly_global", "global eigenbasis, r = 20\n(bi-Laplacian penalties)"),
                ("butterfly_roi", "ROI Dirichlet eigenbasis, r = 20\n(ROI: within 0.8 of the bump)"),
                ("butterfly_wavelets", "diffusion wavelets,\nmesh heat operator\n(default levels, α = 4, sparse)"))
#: great-circle radii of the spread measure of ``figure scale``
SCALE_RADII = (0.1, 0.5, 1.2, np.pi / 2)


def scale_edits(subdivisions=SCALE_SUBDIVISIONS, progress=True):
    """``[(stem, title, scene, U, seconds)]``: the butterfly scenes on
    ``icosphere(subdivisions)`` (the bump: the vertex nearest the north pole up 0.2, the
    south pole held), the wavelet scene with the heat default (``operator = "mesh"``)."""
    import time

    out = []
    for stem, title in SCALE_PANELS:
        s = _scene_on_icosphere(stem, subdivisions)
        if stem == "butterfly_wavelets":
            s.method = {**dict(s.method), "kernel": {"type": "wavelets", "operator": "mesh",
                                                     "penalty": ["alpha", 4.0]}}
        t0 = time.perf_counter()
        U = run_scene(s, progress=progress).frames_U[-1]
        out.append((stem, title, s, U, time.perf_counter() - t0))
    return out


def scale_measurements(edits, print_table=True) -> str:
    """The spread (:func:`_spread` at :data:`SCALE_RADII`) of :func:`scale_edits`' results."""
    rows = []
    for stem, title, s, U, secs in edits:
        rows.append({"edit": title.replace("\n", " "), "seconds": secs,
                     **_spread(s.mesh, U, s.solver_handles(), radii=SCALE_RADII)})
    pct = "{:.2%}"
    n = edits[0][2].mesh.n
    table = "\n".join([
        f"### The butterfly effect at n = {n}: how far a bump of 0.2 at the north pole spreads "
        "(γ = 0)", "",
        markdown_table(rows, [("edit", "edit"), ("beyond_0.10", "largest move beyond 0.1 rad", pct),
                              ("beyond_0.50", "beyond 0.5 rad", pct),
                              ("beyond_1.20", "beyond 1.2 rad", pct),
                              ("beyond_90", "beyond 90°", pct),
                              ("area", "area moving > 1% of the bump", pct),
                              ("seconds", "seconds (build + solve)", "{:.1f}")]), "",
        "Moves relative to the bump's 0.2; radii are great-circle angles from the bump."])
    if print_table:
        print(table)
    return table


#: the cap bump of ``figure scale``'s subspace rows: geodesic radius ρ (rad) and height
SCALE_BUMP_RADIUS = 0.2
SCALE_BUMP_HEIGHT = 0.2
#: the held cap around the south pole (rad)
SCALE_HOLD_RADIUS = 0.05


def _cap_bump(mesh, rho=SCALE_BUMP_RADIUS, height=SCALE_BUMP_HEIGHT):
    """(geo, H, C, bump size): the cap within ``rho`` of the north pole raised by ``height``,
    the cap within :data:`SCALE_HOLD_RADIUS` of the south pole held (two regions)."""
    V = np.asarray(mesh.V, dtype=np.float64)
    geo = np.arccos(np.clip(V[:, 2] / np.linalg.norm(V, axis=1), -1.0, 1.0))
    bump = np.flatnonzero(geo <= rho)
    hold = np.flatnonzero(np.pi - geo <= SCALE_HOLD_RADIUS)
    H = np.concatenate([bump, hold])
    C = V[H].copy()
    C[:bump.size, 2] += height
    return geo, H, C, bump.size


def scale_subspace_edits(subdivisions=SCALE_SUBDIVISIONS, rho=SCALE_BUMP_RADIUS, iterations=30,
                         progress=True):
    """The cap bump (:func:`_cap_bump`, no ROI) by ARAP with the subspace step: the localised
    heat frame of the handles (:class:`~arap_gle.kernels.localized.LocalWaveletKernel`,
    issue 21 step 4; no handle columns, no lifted functions) and the global eigenbasis of
    the same size (``SpectralKernel``, the editor's default handle and lifted functions).
    ``[(label, U, row)]`` with ``row`` the spread beyond 2ρ and 3ρ (relative to the height),
    the subspace size, the seconds per iteration (the median of the run's iterations) and to
    build (frame, editor, the handle set's step), and the handle residual."""
    import time

    from ..kernels.localized import LocalWaveletKernel
    from ..kernels.spectral import SpectralKernel
    from ..methods.editor import Editor
    from ..mesh.shapes import icosphere
    from ..progress import note

    # compile the local step's kernels first (numba), so that no row pays for it
    small = icosphere(1)
    Editor(small).solve([0], small.V[[0]], iterations=1)
    mesh = icosphere(subdivisions)
    geo, H, C, nb = _cap_bump(mesh, rho)
    out = []
    t0 = time.perf_counter()
    K = LocalWaveletKernel(mesh)
    frame = K.frame(H)
    a, b = frame.frame_bounds()
    t_frame = time.perf_counter() - t0
    note(f"localised heat frame: {frame.r} functions, levels "
         f"{frame.table()[0]['level']}..{frame.table()[-1]['level']}, {t_frame:.1f} s", progress)
    for label, make in (
            ("localised heat frame (subspace step, no ROI)",
             lambda: Editor(mesh, K, step="subspace", handle_functions=(), lifted=0)),
            (f"global eigenbasis, r = {frame.r} (subspace step)",
             lambda: Editor(mesh, SpectralKernel(mesh, frame.r, "gradient"), step="subspace"))):
        t0 = time.perf_counter()
        ed = make()
        ed.set_handles(H)
        built = time.perf_counter() - t0 + (t_frame if "frame" in label else 0.0)
        # ed.solve's iterations one by one: the seconds of an iteration are the median of
        # its steps' (begin's set-up and a first step's numba compilation excluded: over 10
        # iterations against the eigenbasis's 30 they made the frame's look 4x slower)
        t0 = time.perf_counter()
        run = ed.begin(H, C, iterations=iterations)
        built += time.perf_counter() - t0
        steps = []
        while True:
            t0 = time.perf_counter()
            if not run.step(1):
                break
            steps.append(time.perf_counter() - t0)
        res = run.result()
        d = np.linalg.norm(res.U - mesh.V, axis=1)
        e = np.asarray(res.energies)
        out.append((label, res.U, {
            "edit": label, "size": int(ed.global_step.size),
            "beyond_2": float(d[geo > 2 * rho].max() / SCALE_BUMP_HEIGHT),
            "beyond_3": float(d[geo > 3 * rho].max() / SCALE_BUMP_HEIGHT),
            "per_iteration": float(np.median(steps)) if steps else 0.0,
            "iterations": int(res.iterations),
            "build": built, "residual": float(res.handle_residual),
            "monotone": bool(np.all(np.diff(e) <= 1e-12 * abs(e[0]))) if e.size else True,
            "bounds": (a, b) if "frame" in label else None}))
    return mesh, nb, out


def scale_subspace_measurements(result, print_table=True) -> str:
    """The table of :func:`scale_subspace_edits`."""
    mesh, nb, edits = result
    rows = [r for _, _, r in edits]
    table = "\n".join([
        f"### A cap bump without ROI at n = {mesh.n}: radius {SCALE_BUMP_RADIUS} rad "
        f"({nb} vertices) raised {SCALE_BUMP_HEIGHT}, the south cap held; ARAP, subspace step",
        "", markdown_table(rows, [("edit", "edit"), ("size", "subspace size"),
                                  ("beyond_2", "largest move beyond 2ρ", "{:.3%}"),
                                  ("beyond_3", "beyond 3ρ", "{:.3%}"),
                                  ("per_iteration", "s / iteration (median)", "{:.3f}"),
                                  ("iterations", "iterations"),
                                  ("build", "s to build (frame, eigenbasis, step)", "{:.1f}"),
                                  ("residual", "handle residual", "{:.1e}")]), "",
        "Moves relative to the bump's height; ρ the bump's geodesic radius. Frame bounds "
        "(Riesz, Φᵀ M Φ): " + ", ".join(f"[{r['bounds'][0]:.2g}, {r['bounds'][1]:.3g}]"
                                         for r in rows if r["bounds"]) + "."])
    if print_table:
        print(table)
    return table


def figure_scale(out="docs", size=_PANEL, subdivisions=SCALE_SUBDIVISIONS, progress=True):
    """The butterfly effect at scale (issue 21 step 5): the bump of ``scenes/butterfly_*``
    on the icosphere of ``subdivisions`` (default 163,842 vertices) with the global
    eigenbasis, an ROI's Dirichlet eigenbasis and the mesh heat wavelets, side by side,
    coloured by displacement (0 .. 0.2); writes ``scale.png`` and prints the spread."""
    edits = scale_edits(subdivisions, progress)
    scale_measurements(edits)
    local = scale_subspace_edits(subdivisions, progress=progress)
    print()
    scale_subspace_measurements(local)
    ps = _polyscope(size)
    row, trow = [], []
    for stem, title, s, U, _ in edits:
        d = np.linalg.norm(U - s.mesh.V, axis=1)
        H = s.solver_handles()
        row.append(_shot_scalar(ps, U, s.mesh.F, d, 0.2, dict(s.camera or {}), U[H]))
        spread = _spread(s.mesh, U, H, radii=SCALE_RADII)
        trow.append(f"{title}\nmoves {spread['beyond_90']:.1%} of the bump 90° away")
    mesh = local[0]
    cam = dict(edits[0][2].camera or {})
    for label, U, r in local[2]:
        d = np.linalg.norm(U - mesh.V, axis=1)
        row.append(_shot_scalar(ps, U, mesh.F, d, SCALE_BUMP_HEIGHT, cam))
        name = label.replace(" (", "\n(", 1)
        trow.append(f"cap bump (ρ = {SCALE_BUMP_RADIUS}):\n{name}\n"
                    f"moves {r['beyond_3']:.2%} of it beyond 3ρ")
    return _tile([row], [trow], [f"icosphere, n = {edits[0][2].mesh.n}"], Path(out) / "scale.png",
                 "The butterfly effect at scale: a bump of 0.2 at the north pole; colour = "
                 "displacement (0 .. 0.2)")
