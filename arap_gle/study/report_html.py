"""``index.html`` of a report: one self-contained page (inline style, no scripts or fonts
from the network, images referenced beside the page).

A small inline script checks, once the page has loaded, that every image decoded: it
outlines a broken one in red and records the counts on ``<body>`` (``data-images``,
``data-images-ok``), which the browser test reads.
"""
from __future__ import annotations

from html import escape

from ..tables import cell

__all__ = ["render_html", "STYLE"]

STYLE = """
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; margin: 1.5em auto;
       max-width: 1500px; padding: 0 1em; color: #222; line-height: 1.4; }
h1 { font-size: 1.6em; } h2 { border-bottom: 1px solid #ccc; padding-bottom: .2em; margin-top: 2em; }
nav a { margin-right: 1em; }
.grid { display: grid; grid-template-columns: repeat(auto-fill, minmax(300px, 1fr)); gap: 12px; }
figure { margin: 0; border: 1px solid #ddd; border-radius: 4px; padding: 6px; background: #fafafa; }
figure img { width: 100%; height: auto; display: block; }
figcaption { font-size: .85em; margin-top: 4px; }
figcaption b { display: block; }
img.wide { max-width: 100%; height: auto; }
img.broken { outline: 3px solid #d00; }
table { border-collapse: collapse; font-size: .85em; margin: .5em 0; }
th, td { border: 1px solid #ccc; padding: 3px 6px; text-align: left; vertical-align: top; }
th { background: #eee; } td.num { text-align: right; font-variant-numeric: tabular-nums; }
.info { color: #555; font-size: .9em; }
"""

_CHECK = """
window.addEventListener("load", function () {
  var imgs = document.images, ok = 0;
  for (var i = 0; i < imgs.length; i++) {
    if (imgs[i].complete && imgs[i].naturalWidth > 0) { ok++; }
    else { imgs[i].classList.add("broken"); imgs[i].title = "image did not load: " + imgs[i].src; }
  }
  document.body.setAttribute("data-images", String(imgs.length));
  document.body.setAttribute("data-images-ok", String(ok));
});
"""


def _table(rows, columns) -> str:
    head = "".join(f"<th>{escape(c[1])}</th>" for c in columns)
    body = []
    for r in rows:
        tds = []
        for c in columns:
            v = r.get(c[0])
            cls = ' class="num"' if isinstance(v, (int, float)) and not isinstance(v, bool) else ""
            tds.append(f"<td{cls}>{escape(cell(v, c[2] if len(c) > 2 else None))}</td>")
        body.append("<tr>" + "".join(tds) + "</tr>")
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def render_html(doc, columns) -> str:
    """The page of a report ``doc`` (the content of ``data.json``, see
    :func:`arap_gle.study.report.write_report`); ``columns``: scene slug -> the table's
    ``(key, header, fmt)`` columns."""
    e = escape
    parts = ["<!doctype html>", '<html lang="en"><head><meta charset="utf-8">',
             '<meta name="generator" content="arap-gle">',
             '<meta name="viewport" content="width=device-width, initial-scale=1">',
             f"<title>{e(doc['title'])}</title><style>{STYLE}</style></head><body>",
             f"<h1>{e(doc['title'])}</h1>"]
    parts += [f"<p>{e(p)}</p>" for p in doc["intro"]]
    nav = [f'<a href="#scene-{e(s["slug"])}">{e(s["name"])}</a>' for s in doc["scenes"]]
    if doc["plots"]:
        nav.append('<a href="#plots">sweep plots</a>')
    nav.append('<a href="data.json">data.json</a> <a href="report.md">report.md</a>')
    parts.append("<nav>" + " ".join(nav) + "</nav>")
    for s in doc["scenes"]:
        parts.append(f'<section id="scene-{e(s["slug"])}"><h2>{e(s["name"])}</h2>')
        parts += [f'<p class="info">{e(i)}</p>' for i in s["info"]]
        cs = s["colour_scale"]
        parts.append(f"<h3>Results coloured by the distance from the reference</h3>"
                     f'<p class="info">Colour: {e(cs["value"])}, from 0 to {cs["max"]:.3g}, the same '
                     f"scale for every image of this scene (larger values in the top colour); "
                     f"red dots: handle vertices.</p>")
        figs = []
        for g in s["grid"]:
            img = (f'<img src="{e(g["image"])}" alt="{e(g["label"])}" loading="eager">' if g["image"]
                   else "<p>(no image)</p>")
            figs.append(f"<figure>{img}<figcaption><b>{e(g['label'])}</b>{e(g['caption'])}</figcaption></figure>")
        parts.append('<div class="grid">' + "".join(figs) + "</div>")
        parts.append(f'<p><img class="wide" src="{e(s["colorbar"])}" alt="colour bar: 0 to {cs["max"]:.3g}"></p>')
        parts.append(f'<h3>Energy and handle residual per iteration</h3>'
                     f'<p><img class="wide" src="{e(s["traces"])}" alt="traces of {e(s["name"])}"></p>')
        parts.append("<h3>Table</h3>" + _table(s["table"]["rows"], columns[s["slug"]]))
        from .report_segmentation import segmentation_html
        parts += segmentation_html(s, e)
        parts.append("</section>")
    if doc["plots"]:
        parts.append('<section id="plots"><h2>Sweep plots</h2>')
        parts += [f'<figure><img class="wide" src="{e(p["image"])}" alt="{e(p["caption"])}">'
                  f'<figcaption>{e(p["caption"])}</figcaption></figure>' for p in doc["plots"]]
        parts.append("</section>")
    parts.append('<p class="info">The data behind every figure and table: <a href="data.json">data.json</a>; '
                 'the same content as markdown: <a href="report.md">report.md</a>. Made by arap-gle.</p>')
    parts.append(f"<script>{_CHECK}</script></body></html>")
    return "\n".join(parts) + "\n"
