"""Markdown tables: the one builder behind every table the benchmarks, studies and figure
measurements print (and the docs in ``docs/results/`` keep).

Examples
--------
>>> rows = [{"mesh": "ico", "ms": 1.234, "ok": True}, {"mesh": "bar", "ms": 10.0, "ok": False}]
>>> print(markdown_table(rows, [("mesh", "mesh"), ("ms", "time", "{:.1f} ms"), ("ok", "ok")]))
| mesh | time | ok |
|---|---|---|
| ico | 1.2 ms | yes |
| bar | 10.0 ms | no |
"""
from __future__ import annotations

import math

__all__ = ["markdown_table", "cell"]


def cell(value, fmt=None) -> str:
    """One table cell: ``None``/NaN → "–", bools → yes/no, floats to 3 significant digits
    unless ``fmt`` (a ``str.format`` pattern or a callable) says otherwise."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    if callable(fmt):
        return fmt(value)
    if fmt is not None:
        return fmt.format(value)
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.3g}"
    return str(value)


def markdown_table(rows, columns=None) -> str:
    """A markdown table of ``rows`` (dicts).

    Parameters
    ----------
    rows : list of dict
    columns : list of ``(key, header)`` or ``(key, header, fmt)``; default every key of
        the first row, headed by the key.

    Returns
    -------
    str, the table's lines joined by newlines.
    """
    rows = list(rows)
    if columns is None:
        columns = [(k, k) for k in (rows[0] if rows else {})]
    cols = [(c[0], c[1], c[2] if len(c) > 2 else None) for c in columns]
    lines = ["| " + " | ".join(h for _, h, _ in cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        lines.append("| " + " | ".join(cell(r.get(k), f) for k, _, f in cols) + " |")
    return "\n".join(lines)
