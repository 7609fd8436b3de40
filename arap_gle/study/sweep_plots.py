"""``plots/<param>.png`` of a sweep: four metrics versus each swept parameter.

Each run (all its frames) is one point per panel:

- energy relative to classic ARAP: the mean over the run's frames (frames whose
  reference energy is round-off, such as a rest pose at t = 0, left out);
- the largest distance from classic ARAP (/ diagonal): the maximum over the frames;
- iterations: the sum over the frames;
- seconds: the run's setup plus all its frames.

Only the runs of the ``[[method]]`` tables that sweep the parameter are drawn.

The x axis has one evenly spaced tick per value of the parameter (sorted), so that 0 and
1e-4 are as readable as 20 and 300. One line joins the runs that differ only in this
parameter (same scene, method table and other parameters); with more than 10 lines the
panel shows per scene the median over them with a band from the smallest to the largest.
Failed runs have no point.
"""
from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np

from .extras import need

__all__ = ["write_plots", "run_summary", "PANELS"]

#: (column of :func:`run_summary`, axis label)
PANELS = [("energy_rel", "energy / classic ARAP's (mean over frames)"),
          ("dist_arap", "max distance from classic ARAP / diagonal"),
          ("iterations", "iterations (sum over frames)"),
          ("seconds", "seconds (setup + frames)")]
_MAX_LINES = 10


def run_summary(df):
    """One row per run: its key columns and parameters, and the aggregates of the module
    docstring (``energy_rel``, ``dist_arap``, ``iterations``, ``seconds``, ``failed``)."""
    pd = need("pandas")
    rows = []
    for key, g in df.groupby("run_key", sort=False):
        first = g.iloc[0].to_dict()
        ok = g["error"].isna()
        rel = g["arap_energy_rel"][ok].dropna()
        rows.append({**{k: v for k, v in first.items() if k not in ("frame", "t")},
                     "energy_rel": float(rel.mean()) if len(rel) else math.nan,
                     "dist_arap": float(g["dist_arap"][ok].max()) if ok.any() else math.nan,
                     "iterations": float(g["iterations"][ok].sum()) if ok.all() else math.nan,
                     "seconds": float(g["seconds"][ok].sum() + first["setup_seconds"]) if ok.all() else math.nan,
                     "failed": not bool(ok.all())})
    return pd.DataFrame(rows)


def _value(v):
    """A hashable, sortable form of a parameter value (NA -> None)."""
    if v is None or (not isinstance(v, (list, dict)) and bool(need("pandas").isna(v))):
        return None
    return v.item() if hasattr(v, "item") else v


def _order(values):
    nums = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)
    return sorted(values) if nums else sorted(values, key=lambda v: json.dumps(v, default=str))


def write_plots(folder, df, swept) -> list:
    """Write one PNG per swept parameter (flattened name, e.g. ``kernel.r``); returns the
    paths. ``df`` is the results table (:func:`arap_gle.study.sweep.results_table`);
    ``swept`` maps each swept parameter to the run keys of the ``[[method]]`` tables that
    sweep it (only those runs are drawn: a method that has the parameter at its default
    would be a lone point), or is a list of parameters (every run that has it)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    folder = Path(folder)
    if not len(df) or not swept:
        return []
    runs = run_summary(df)
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for param in swept:
        col = param if param in runs.columns else f"param.{param}"
        if col not in runs.columns:
            continue
        keys = swept.get(param) if isinstance(swept, dict) else None
        sub = runs[[_value(v) is not None and (keys is None or k in keys)
                    for v, k in zip(runs[col], runs["run_key"])]]
        if not len(sub):
            continue
        xs = _order(list(dict.fromkeys(_value(v) for v in sub[col])))
        pos = {json.dumps(v, default=str): i for i, v in enumerate(xs)}
        others = [c for c in sub.columns if c not in ("run_key", "label", col, "energy_rel", "dist_arap",
                                                        "iterations", "seconds", "failed")
                  and c not in ("arap_energy", "arap_energy_rel", "handle_residual", "converged",
                                "stop", "reason", "laplacian", "error", "setup_seconds", "peak_rss_mb")]
        groups = {}
        for _, r in sub.iterrows():
            gk = tuple(json.dumps(_value(r[c]), default=str) for c in others)
            groups.setdefault(gk, []).append(r)
        fig = Figure(figsize=(11, 7.5), constrained_layout=True)
        FigureCanvasAgg(fig)
        axes = fig.subplots(2, 2).ravel()
        for ax, (metric, label) in zip(axes, PANELS):
            _panel(ax, groups, metric, pos, col, sub)
            ax.set_xticks(range(len(xs)))
            ax.set_xticklabels([_tick(v) for v in xs], rotation=20 if len(xs) > 4 else 0)
            ax.set_xlabel(param)
            ax.set_ylabel(label)
            ax.grid(True, alpha=0.3)
        handles, labels = axes[0].get_legend_handles_labels()
        if labels:
            fig.legend(handles, labels, loc="outside lower center", ncol=min(3, len(labels)), fontsize=8)
        fig.suptitle(f"sweep: metrics versus {param}")
        name = re.sub(r"[^A-Za-z0-9_.-]+", "_", param)
        path = folder / f"{name}.png"
        fig.savefig(path, dpi=90)
        written.append(path)
    return written


def _tick(v):
    return f"{v:g}" if isinstance(v, float) else (json.dumps(v) if isinstance(v, list) else str(v))


def _panel(ax, groups, metric, pos, col, sub):
    lines = []
    for rows in groups.values():
        pts = sorted((pos[json.dumps(_value(r[col]), default=str)], r[metric]) for r in rows
                     if not math.isnan(r[metric]))
        if pts:  # a line of failed runs only has no point
            lines.append((rows[0], [p for p, _ in pts], [y for _, y in pts]))
    if len(lines) <= _MAX_LINES:
        for r, x, y in lines:
            ax.plot(x, y, marker="o", label=_line_label(r, col))
    else:
        for scene in dict.fromkeys(r["scene"] for r, _, _ in lines):
            ys, count = {}, 0
            for r, x, y in lines:
                if r["scene"] == scene:
                    count += 1
                    for a, b in zip(x, y):
                        ys.setdefault(a, []).append(b)
            x = sorted(ys)
            med = [float(np.median(ys[a])) for a in x]
            ax.plot(x, med, marker="o", label=f"{scene}: median of {count} lines")
            ax.fill_between(x, [min(ys[a]) for a in x], [max(ys[a]) for a in x], alpha=0.2)
    vals = [v for _, _, y in lines for v in y if not math.isnan(v)]
    if vals and min(vals) > 0 and max(vals) / min(vals) > 50:
        ax.set_yscale("log")


def _line_label(r, col):
    # the label is "method: swept values": drop this parameter's value
    head, _, rest = str(r["label"]).partition(": ")
    short = col.removeprefix("param.")
    parts = [p for p in rest.split(", ") if p and not p.startswith(short + "=")]
    return f"{r['scene']}: {head}" + (f" ({', '.join(parts)})" if parts else "")
