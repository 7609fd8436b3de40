"""``arap-gle report``: comparison reports people look at (docs/report.md).

``report_scenes(SCENES, methods, out)`` runs every method on every scene (as
``study compare`` does: the final targets, from the rest pose) and ``report_sweep(DIR,
out)`` reads a finished sweep; both write into ``out``:

- ``index.html``: one self-contained page (inline style, the images beside it, no network);
- ``report.md``: the same content as markdown;
- ``data.json``: the data behind every figure and table;
- per scene ``<scene>/``: one image per method, the mesh coloured by the distance from the
  reference (classic ARAP converged with Anderson, :data:`~arap_gle.study.metrics.REFERENCE`)
  relative to the bounding-box diagonal, on one colour scale for every method of the
  scene (``colorbar.png``), and ``traces.png``, energy and handle residual per iteration.

The table of a scenes report is ``study compare``'s (:func:`~arap_gle.study.compare.compare_scene`,
same numbers); its distance column and the images measure against the same converged
reference, and the page says which.
"""
from __future__ import annotations

import json
import math
import shutil
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10 (pyproject: tomli there)
    import tomli as tomllib

from ..outpaths import GENERATOR, atomic_write, claim_output_dir, jsonable
from ..scene.loader import load_scene
from ..scene.solve import laplacian_of
from ..tables import markdown_table
from .compare import COMPARE_COLUMNS, COMPARE_METHODS, compare_scene
from .metrics import REFERENCE, REFERENCE_LABEL, vertex_distance

__all__ = ["report_scenes", "report_sweep", "write_report", "ReportScene", "ReportEntry",
           "parse_method", "SWEEP_COLUMNS"]

_FLOOR = 1e-16  # log-scale traces: a residual of exactly 0 is drawn here

#: the per-run table of a sweep report
SWEEP_COLUMNS = [("label", "run"), ("energy_rel", "energy / ARAP's (mean)", "{:.4g}"),
                 ("dist_arap", "max dist. from the reference", "{:.2e}"), ("iterations", "iterations (sum)", "{:.0f}"),
                 ("seconds", "seconds", "{:.2f}"), ("converged", "converged (last frame)"),
                 ("stop", "stop (last frame)"), ("reason", "stop reason (last frame)"),
                 ("laplacian", "Laplacian"), ("error", "error")]


@dataclass
class ReportEntry:
    """One method (or sweep run) of a scene: its result and the traces of its last solve."""

    label: str
    params: dict
    U: np.ndarray | None
    energies: list
    residuals: list
    dist: np.ndarray | None = None


@dataclass
class ReportScene:
    """One scene of a report: the rest mesh, the reference result, the entries, the table
    (rows and ``(key, header, fmt)`` columns) and lines of text about it."""

    name: str
    mesh: object
    groups: list
    camera: dict | None
    reference: np.ndarray
    entries: list
    rows: list
    columns: list
    info: list = field(default_factory=list)
    #: ``--segment K``: :func:`~arap_gle.study.report_segmentation.segment_scene`'s, or None
    segmentation: dict | None = None


# --------------------------------------------------------------------------------------
# building the content
# --------------------------------------------------------------------------------------
def parse_method(text: str):
    """A ``--methods`` entry: ``NAME`` (a registry method with its defaults) or
    ``NAME:key=value,key=value`` (values in TOML: ``gamma=1e-4``, ``accelerate="anderson"``
    or ``accelerate=anderson``; ``kernel.r=100`` sets a key of the kernel table).

    Returns
    -------
    (label, params)

    Examples
    --------
    >>> parse_method("arap-gle:gamma=1e-4,kernel.type=spectral,kernel.r=100")
    ('arap-gle gamma=1e-4, kernel.type=spectral, kernel.r=100', {'name': 'arap-gle', 'gamma': 0.0001, 'kernel': {'type': 'spectral', 'r': 100}})
    >>> parse_method("arap")
    ('arap', {'name': 'arap'})
    """
    from ..methods.registry import METHODS
    from ..validate import suggest

    name, _, rest = text.partition(":")
    if name not in METHODS:
        raise ValueError(f"--methods: unknown method {name!r}{suggest(name, METHODS)}; "
                         f"known methods: {', '.join(sorted(METHODS))}")
    params = {"name": name}
    for item in [s for s in rest.split(",") if s.strip()]:
        key, eq, value = item.partition("=")
        if not eq or not key.strip():
            raise ValueError(f"--methods {text!r}: expected key=value, got {item!r}")
        try:
            v = tomllib.loads(f"v = {value.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            v = value.strip()  # a bare word: a string
        *tables, last = key.strip().split(".")
        d = params
        for t in tables:
            d = d.setdefault(t, {})
            if not isinstance(d, dict):
                raise ValueError(f"--methods {text!r}: {t} is not a table")
        d[last] = v
    label = name + (" " + ", ".join(s.strip() for s in rest.split(",") if s.strip()) if rest else "")
    return label, params


def report_scenes(scene_paths, out, methods=None, progress=True, segment=None):
    """Run ``methods`` (``[(label, params)]``, default ``study compare``'s) on every scene
    and write the report into ``out``. Returns the files written.

    ``segment``: a whole number ``K`` adds each scene's kernel segmentation into ``K`` parts
    (:mod:`arap_gle.study.report_segmentation`)."""
    methods = list(methods or COMPARE_METHODS)
    if segment is not None and (isinstance(segment, bool) or not isinstance(segment, int) or segment < 1):
        raise ValueError(f"--segment must be a whole number ≥ 1, got {segment!r}")
    out = claim_output_dir(out, "report", inputs=[Path(p) for p in scene_paths])
    scenes = []
    for p in scene_paths:
        sc = load_scene(p)
        seg = None
        if segment is not None:  # before the (slower) runs: a k too large fails at once
            from .report_segmentation import segment_scene
            seg = segment_scene(sc, methods, segment)
        # one reference for the table's distances and the images' colours
        rows, runs, ref = compare_scene(sc, methods, progress)
        entries = [ReportEntry(label, dict(params), np.asarray(res.U, dtype=np.float64),
                               [float(e) for e in res.energies],
                               [float(x) / sc.mesh.bbox_diagonal for x in (res.residuals or [res.handle_residual])])
                   for label, params, res, _ in runs]
        scenes.append(ReportScene(Path(p).stem, sc.mesh, [(g.name, g.ids) for g in sc.groups], sc.camera,
                                  np.asarray(ref.U), entries, rows, COMPARE_COLUMNS,
                                  _scene_info(sc, ref), segmentation=seg))
    intro = [f"Every method on the final targets (t = 1) of each scene, from the rest pose, as "
             f"`arap-gle study compare` runs them (on the scene's region of interest, where it has "
             f"one): the table is its table. The table's distances and the images' colours measure "
             f"against the same reference: {REFERENCE_LABEL} (on the scene's region of interest), "
             f"relative to the bounding-box diagonal."]
    return write_report(out, "arap-gle: comparison report", scenes, intro)


def _elements(mesh) -> str:
    """``"k faces"``, or ``"k tets"`` for a tet mesh (whose ``m`` counts tets)."""
    from ..mesh.tetmesh import is_tet_mesh
    return f"{mesh.m} tets" if is_tet_mesh(mesh) else f"{mesh.m} faces"


def _scene_info(sc, ref):
    m = sc.mesh
    return [f"{sc.description}" if sc.description else "",
            f"mesh {m.name}: {m.n} vertices, {_elements(m)}, bounding-box diagonal {m.bbox_diagonal:.4g}; "
            f"handles: {', '.join(f'{g.name} ({g.ids.size})' for g in sc.groups)}",
            f"reference (of the table's distances and the images): {REFERENCE_LABEL}: "
            f"{ref.iterations} iterations, stop {getattr(ref, 'stop', '') or '-'} ({ref.reason}); "
            f"Laplacian: {laplacian_of(m)}"]


def report_sweep(sweep_dir, out=None, progress=True):
    """The report of a sweep folder (``arap-gle report --sweep DIR``; default ``out``:
    ``DIR/report``): per scene the last frame of every run, the per-run table and the
    traces of the last frame; the sweep's plots. Returns the files written."""
    from .sweep import load_reference, load_run, load_scene_file
    from .sweep_plots import run_summary
    from .extras import need
    from ..outpaths import read_marker

    need("pandas")
    sweep_dir = Path(sweep_dir)
    marker = read_marker(sweep_dir)
    if marker is None or marker.get("kind") != "sweep" or not (sweep_dir / "results.parquet").is_file():
        raise ValueError(f"{sweep_dir} is not a sweep folder (no {sweep_dir / 'results.parquet'} written by "
                         f"arap-gle sweep)")
    import pandas as pd

    df = pd.read_parquet(sweep_dir / "results.parquet")
    summary = run_summary(df)
    out = claim_output_dir(Path(out) if out else sweep_dir / "report", "report")
    scenes = []
    saved = {}
    for path in sorted((sweep_dir / "scenes").glob("*.npz")):
        sc = load_scene_file(path)
        saved[sc.file] = sc
    for entry in dict.fromkeys(summary["scene_file"]):  # in the sweep's order
        if entry not in saved:
            continue
        sc = saved[entry]
        sub = summary[summary["scene_file"] == entry]
        mesh = sc.mesh()
        ref = load_reference(sweep_dir, sc)
        ref_U = np.asarray(ref["U"][-1]) if ref and "U" in ref else np.asarray(sc.V)
        entries, rows = [], []
        for _, r in sub.iterrows():
            got = load_run(sweep_dir, r["run_key"])
            tr = got["traces"][-1] if got else {"energies": [], "residuals": []}
            entries.append(ReportEntry(str(r["label"]), got.get("params", {}) if got else {},
                                       None if not got or got["U"] is None else np.asarray(got["U"]),
                                       tr["energies"], tr["residuals"]))
            rows.append({c[0]: _py(r.get(c[0])) for c in SWEEP_COLUMNS}
                        | {"converged": _last(df, r["run_key"], "converged"),
                           "stop": _last(df, r["run_key"], "stop") if "stop" in df else None,
                           "reason": _last(df, r["run_key"], "reason"),
                           "laplacian": _last(df, r["run_key"], "laplacian") if "laplacian" in df else None})
        info = [sc.description, f"mesh {sc.mesh_name}: {mesh.n} vertices, {_elements(mesh)}; frames at "
                f"t = {', '.join(f'{t:g}' for t in sc.times)}; images show the last frame",
                f"reference: {REFERENCE_LABEL}" + (f"; last frame: {ref['iterations'][-1]} iterations, "
                                                    f"{ref['reason'][-1]}" if ref and "iterations" in ref else "")]
        scenes.append(ReportScene(sc.name, mesh, sc.groups, sc.camera, ref_U, entries, rows, SWEEP_COLUMNS,
                                  info))
    plots = []
    if (sweep_dir / "plots").is_dir():
        (out / "plots").mkdir(exist_ok=True)
        for p in sorted((sweep_dir / "plots").glob("*.png")):
            shutil.copyfile(p, out / "plots" / p.name)
            plots.append((f"plots/{p.name}", f"metrics versus {p.stem}"))
    shutil.copyfile(sweep_dir / "results.csv", out / "results.csv")
    intro = [f"The sweep {marker.get('sweep_file', sweep_dir)}: {len(summary)} runs, {len(df)} rows "
             f"(every row in [results.csv](results.csv)). Each run is a sequence of frames warm-started "
             f"from the previous one; the table aggregates them (energy relative to the reference: mean "
             f"over frames; distance: maximum; iterations and seconds: sums).",
             f"Images: the last frame of every run, coloured by the distance of every vertex from the "
             f"reference ({REFERENCE_LABEL}) at that frame, relative to the bounding-box diagonal."]
    return write_report(out, "arap-gle: sweep report", scenes, intro, plots=plots)


def _py(v):
    if v is None:
        return None
    try:
        import pandas as pd
        if not isinstance(v, (list, dict)) and pd.isna(v):
            return None
    except (ImportError, TypeError, ValueError):
        pass
    return v.item() if hasattr(v, "item") else v


def _last(df, key, col):
    g = df[df["run_key"] == key]
    return _py(g[col].iloc[-1]) if len(g) else None


# --------------------------------------------------------------------------------------
# writing it
# --------------------------------------------------------------------------------------
def _slug(name, used):
    base = "".join(c if c.isalnum() or c in "-_" else "_" for c in name) or "scene"
    s, k = base, 2
    while s in used:
        s, k = f"{base}_{k}", k + 1
    used.add(s)
    return s


def _scale(entries):
    """Top of the shared colour scale: the largest distance of any entry, leaving out
    results farther than a diagonal from the reference (diverged runs would make every
    other image one colour); those show in the top colour."""
    tops = [float(np.max(e.dist)) for e in entries if e.dist is not None and e.dist.size and np.isfinite(e.dist).all()]
    sane = [t for t in tops if t <= 1.0]
    top = max(sane) if sane else (max(tops) if tops else 1.0)
    return top if top > 0 else 1e-12


def write_report(out, title, scenes, intro=(), plots=()):
    """Render the images and traces of ``scenes`` (:class:`ReportScene`) and write
    ``index.html``, ``report.md`` and ``data.json`` into ``out``. Returns the files."""
    from ..render.scalar import colorbar_png, render_scalar
    from .report_html import render_html

    out = Path(out)
    used, doc_scenes, files, columns = set(), [], [], {}
    for sc in scenes:
        slug = _slug(sc.name, used)
        columns[slug] = sc.columns
        d = out / slug
        d.mkdir(parents=True, exist_ok=True)
        for e in sc.entries:
            e.dist = None if e.U is None else vertex_distance(sc.mesh, e.U, sc.reference)
        vmax = _scale(sc.entries)
        drawn = [(k, e) for k, e in enumerate(sc.entries) if e.U is not None]
        names = [f"method_{k:02d}.png" for k, _ in drawn]
        imgs = render_scalar(sc.mesh, [e.U for _, e in drawn], [e.dist for _, e in drawn], d, names, vmax,
                             camera=sc.camera, groups=sc.groups) if drawn else []
        ref_img = render_scalar(sc.mesh, [sc.reference], [np.zeros(sc.mesh.n)], d, ["reference.png"], vmax,
                                camera=sc.camera, groups=sc.groups)
        cbar = colorbar_png(d / "colorbar.png", vmax, "distance from the reference / bounding-box diagonal")
        traces = _traces(d / "traces.png", sc)
        files += imgs + ref_img + [cbar, traces]
        seg_doc = None
        if sc.segmentation is not None:  # --segment K (issue 22)
            from .report_segmentation import write_segmentation
            seg_doc, seg_files = write_segmentation(sc.segmentation, sc.mesh, sc.camera, d, slug)
            files += seg_files
        image_of = {k: f"{slug}/{n}" for (k, _), n in zip(drawn, names)}
        grid = [{"label": "reference: " + REFERENCE_LABEL, "image": f"{slug}/reference.png",
                 "caption": "the reference itself (distance 0)"}]
        methods = []
        for k, e in enumerate(sc.entries):
            top = None if e.dist is None else float(np.max(e.dist))
            if e.dist is not None:  # failed runs have no picture: the table says why
                grid.append({"label": e.label, "image": image_of.get(k), "caption": f"max distance {top:.2e}"
                             + (" (beyond the scale)" if top > vmax * (1 + 1e-12) else "")})
            methods.append({"label": e.label, "params": e.params, "image": image_of.get(k),
                            "max_distance": top, "distance": None if e.dist is None else e.dist,
                            "energies": e.energies, "residuals": e.residuals})
        doc_scenes.append({
            "name": sc.name, "slug": slug, "info": [s for s in sc.info if s],
            "grid": grid, "colorbar": f"{slug}/colorbar.png", "traces": f"{slug}/traces.png",
            "colour_scale": {"min": 0.0, "max": vmax, "cmap": "viridis",
                             "value": "distance from the reference / bounding-box diagonal",
                             "reference": REFERENCE_LABEL, "reference_params": REFERENCE},
            "table": {"columns": [c[1] for c in sc.columns], "keys": [c[0] for c in sc.columns],
                      "rows": sc.rows},
            "methods": methods, **({"segmentation": seg_doc} if seg_doc is not None else {})})
    doc = {"generator": GENERATOR, "title": title, "intro": list(intro),
           "plots": [{"image": p, "caption": c} for p, c in plots], "scenes": doc_scenes}
    files.append(atomic_write(out / "data.json", json.dumps(jsonable(doc), indent=1) + "\n"))
    files.append(atomic_write(out / "report.md", render_markdown(doc, columns)))
    files.append(atomic_write(out / "index.html", render_html(doc, columns)))
    return files


def _traces(path, sc):
    """Energy and handle residual per iteration of every entry (log scale where all
    values are positive; residuals of exactly 0 drawn at 1e-16)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 4.2), constrained_layout=True)
    FigureCanvasAgg(fig)
    ax_e, ax_r = fig.subplots(1, 2)
    for e in sc.entries:
        if e.energies:
            x = np.arange(1, len(e.energies) + 1)
            ax_e.plot(x, e.energies, marker="o" if len(x) == 1 else None, ms=4, label=e.label)
        if e.residuals:
            x = np.arange(1, len(e.residuals) + 1)
            ax_r.plot(x, np.maximum(np.asarray(e.residuals, dtype=float), _FLOOR),
                      marker="o" if len(x) == 1 else None, ms=4, label=e.label)
    energies = [v for e in sc.entries for v in e.energies if math.isfinite(v)]
    if energies and min(energies) > 0:
        ax_e.set_yscale("log")
    ax_r.set_yscale("log")
    for ax, what in ((ax_e, "ARAP energy (spokes and rims)"), (ax_r, "handle residual / diagonal")):
        ax.set_xscale("log")
        ax.set_xlabel("iteration")
        ax.set_ylabel(what)
        ax.grid(True, which="both", alpha=0.3)
    h, lab = ax_e.get_legend_handles_labels()
    if lab:
        fig.legend(h, lab, loc="outside right upper", fontsize=7)
    fig.suptitle(f"{sc.name}: energy and handle residual per iteration")
    fig.savefig(path, dpi=90)
    return Path(path)


def render_markdown(doc, columns) -> str:
    """``report.md``: the content of ``index.html`` as markdown (images linked beside it)."""
    lines = [f"# {doc['title']}", ""]
    lines += [p + "\n" for p in doc["intro"]]
    for s in doc["scenes"]:
        lines += [f"## {s['name']}", ""] + [f"- {i}" for i in s["info"]] + [""]
        lines += ["### Results coloured by the distance from the reference", ""]
        for g in s["grid"]:
            img = f"![{g['label']}]({g['image']})" if g["image"] else "(no image)"
            lines.append(f"- **{g['label']}** ({g['caption']}): {img}")
        lines += ["", f"Colour scale: 0 to {s['colour_scale']['max']:.3g} "
                      f"({s['colour_scale']['value']}): ![colour bar]({s['colorbar']})", ""]
        lines += ["### Energy and handle residual per iteration", "", f"![traces]({s['traces']})", ""]
        lines += ["### Table", "", markdown_table(s["table"]["rows"], columns[s["slug"]]), ""]
        from .report_segmentation import segmentation_markdown
        lines += segmentation_markdown(s)
    if doc["plots"]:
        lines += ["## Sweep plots", ""] + [f"![{p['caption']}]({p['image']})\n" for p in doc["plots"]]
    lines += ["", "The data behind every figure and table: [data.json](data.json).", ""]
    return "\n".join(lines)

