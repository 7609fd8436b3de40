"""``arap-gle study truncation SCENE``: the paper's open question (§5: "we do not know how
the omission of high frequency eigenvectors will influence the result of editing").

For every truncation rank ``r`` the GLE result with the first ``r`` eigenpairs is compared
with the untruncated kernel (:class:`~arap_gle.ExactKernel`, the same penalty): largest
and RMS vertex distance and the handle error, all relative to the bounding-box diagonal.
"""
from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np

from ..gle import GLEProblem, gle_solve
from ..kernels.eigenbasis import eigenbasis
from ..kernels.exact import ExactKernel
from ..kernels.spectral import SpectralKernel
from ..tables import markdown_table

__all__ = ["truncation_study", "write_truncation", "truncation_table"]


def truncation_study(mesh, handles, targets, ranks, penalty="bilaplacian", gamma=0.0, progress=True):
    """Rows ``{r, max, rms, handle}`` (distances / bbox diagonal) for each rank in ``ranks``."""
    ranks = sorted({int(r) for r in ranks if 1 <= int(r) <= mesh.n})
    if not ranks:
        raise ValueError(f"no valid rank: r must lie in 1..{mesh.n}")
    H = np.asarray(handles)
    D = np.asarray(targets) - mesh.V[H]
    diag = mesh.bbox_diagonal
    exact = gle_solve(ExactKernel(mesh, penalty), H, D, gamma=gamma)
    lam, Phi = eigenbasis(mesh, ranks[-1], progress=progress)
    rows = []
    for r in ranks:
        K = SpectralKernel(mesh, r, penalty, eig=(lam[:r], Phi[:, :r]))
        import warnings
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # recorded as least_squares
            prob = GLEProblem(K, H, gamma=gamma)
        f = prob.solve(D)
        d = np.linalg.norm(f - exact, axis=1)
        rows.append({"r": r, "max": float(d.max() / diag), "rms": float(np.sqrt(np.mean(d**2)) / diag),
                     "handle": float(np.linalg.norm(f[H] - D, axis=1).max() / diag),
                     "least_squares": prob.least_squares})
        if progress:
            sys.stderr.write(f"[study] r = {r}: max {rows[-1]['max']:.3g}, rms {rows[-1]['rms']:.3g}, "
                             f"handle {rows[-1]['handle']:.3g}\n")
    return rows


def truncation_table(rows) -> str:
    """The markdown table of :func:`truncation_study` rows."""
    def handle(x):
        return f"{x['handle']:.2e}" + (" (least squares)" if x["least_squares"] else "")
    rows = [{**x, "handle_cell": handle(x)} for x in rows]
    return markdown_table(rows, [("r", "r"), ("max", "max distance", "{:.2e}"),
                                 ("rms", "RMS distance", "{:.2e}"), ("handle_cell", "handle error")])


def write_truncation(rows, out, title):
    """``out/truncation.csv`` and ``out/truncation.png`` (log-log plot) of the rows."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "truncation.csv", "w", newline="") as fh:
        wr = csv.DictWriter(fh, fieldnames=list(rows[0]))
        wr.writeheader()
        wr.writerows(rows)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    r = [x["r"] for x in rows]
    for key, lab in (("max", "max distance"), ("rms", "RMS distance"), ("handle", "handle error")):
        ax.loglog(r, [max(x[key], 1e-17) for x in rows], "o-", label=lab)
    ax.set_xlabel("eigenpairs r")
    ax.set_ylabel("relative to bbox diagonal")
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "truncation.png", dpi=120)
    plt.close(fig)
    return out / "truncation.csv", out / "truncation.png"
