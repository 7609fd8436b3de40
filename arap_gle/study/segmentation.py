"""The paper's §8 conjecture, measured (issue 22, step 5): "a basis that produces better
segmentations should result in better editing".

For every scene (its rest mesh, and its ARAP-deformed pose: classic ARAP converged on the
scene's last frame) and every kernel:

(a) **pose invariance** of the kernel segmentation: the Rand index between the labels of the
    rest mesh and of the deformed pose (the kernel rebuilt on the deformed geometry, the
    same ``k``, seed and landmark rule): 1 means the segmentation moved with the surface.
    On a scene with a region of interest (``bumpy``, ``armadillo_arm``) both are the
    segmentations of the ROI by the ROI's kernel (the one the editor edits with), and the
    index is over the ROI's vertices: outside it nothing moves;
(b) **editing quality**: the ARAP energy the editor reaches with that kernel (the subspace
    step for basis kernels, the correction step for exact ones) over converged classic
    ARAP's energy on the same edit (1 is ARAP itself).

:func:`segmentation_study` returns the rows; :func:`correlation` the Spearman rank
correlation between (a) and (b) over the rows (the conjecture predicts a negative one: more
invariant segmentations, lower energy ratios). ``python -m arap_gle.study.segmentation
[SCENE ...] --out DIR`` writes ``segmentation.json`` and ``segmentation.md`` (the lead
registers it as ``arap-gle study segmentation``).
"""
from __future__ import annotations

import json
import time
import warnings
from pathlib import Path

import numpy as np

__all__ = ["DEFAULT_KERNELS", "DEFAULT_SCENES", "segmentation_study", "correlation", "table", "main"]

DEFAULT_SCENES = ("knight", "bumpy", "bar_bend", "paper_fig1", "armadillo_arm")
#: label → ``[method.kernel]`` table
DEFAULT_KERNELS = {
    "exact gradient": {"type": "exact", "penalty": "gradient"},
    "exact bilaplacian": {"type": "exact", "penalty": "bilaplacian"},
    "spectral r=20": {"type": "spectral", "r": 20, "penalty": "gradient"},
    "spectral r=100": {"type": "spectral", "r": 100, "penalty": "gradient"},
    "wavelets alpha=2": {"type": "wavelets", "penalty": ["alpha", 2.0]},
    "wavelets alpha=4": {"type": "wavelets", "penalty": ["alpha", 4.0]},
}


def _scene_path(name):
    p = Path(name)
    if p.suffix == ".toml":
        return p
    return Path(__file__).resolve().parents[2] / "scenes" / f"{name}.toml"


def segmentation_study(scenes=DEFAULT_SCENES, kernels=None, k=6, iterations=300, seed=0, progress=True):
    """Rows ``{scene, n, kernel, rand, energy_ratio, step, seconds}`` (module docstring)."""
    from ..kernels.segmentation import rand_index, segment
    from ..kernels.spec import make_kernel
    from ..mesh.mesh import Mesh
    from ..mesh.roi import ROI
    from ..methods.editor import Editor
    from ..scene.loader import load_scene
    kernels = DEFAULT_KERNELS if kernels is None else kernels
    rows = []
    for name in scenes:
        sc = load_scene(_scene_path(name))
        mesh, roi = sc.mesh, sc.roi
        H, C = sc.solver_handles(), sc.solver_targets(1.0)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ref = Editor(mesh, roi=roi).solve(H, C, iterations=3000, tol=1e-9)
        posed = Mesh(ref.U, mesh.F, f"{mesh.name} (ARAP pose)")
        proi = None if roi is None else ROI(posed, roi.vertices)
        for label, table in kernels.items():
            t = time.perf_counter()
            rest_lab = segment(mesh, table, k, roi=roi, seed=seed)
            pose_lab = segment(posed, table, k, roi=proi, seed=seed)
            if roi is not None:
                rest_lab, pose_lab = rest_lab[roi.vertices], pose_lab[roi.vertices]
            K = make_kernel(mesh, table, roi=roi)
            # the subspace step needs basis functions: a wavelet kernel without them (one
            # too large to assemble, e.g. on the armadillo's arm) takes the correction step
            step = "subspace" if getattr(K, "has_basis", False) else "correction"
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                out = Editor(mesh, K, roi=roi, step=step).solve(H, C, iterations=iterations, tol=1e-9)
            # a run the editor stopped as diverging hands back its best iterate: its energy
            # counts (marked by the stop); only a non-finite one does not
            e = out.energies[-1] if out.energies and np.isfinite(out.energies[-1]) else float("nan")
            row = {"scene": Path(str(name)).stem, "n": mesh.n if roi is None else roi.n, "kernel": label, "step": step,
                   "rand": rand_index(rest_lab, pose_lab), "energy_ratio": e / ref.energies[-1],
                   "iterations": out.iterations, "stop": out.stop or "", "seconds": time.perf_counter() - t}
            rows.append(row)
            if progress:
                print(f"{row['scene']:>10} {label:>18}: Rand {row['rand']:.4f}, energy/ARAP "
                      f"{row['energy_ratio']:.4f} ({row['seconds']:.1f} s)", flush=True)
    return rows


def correlation(rows):
    """Spearman's rank correlation between the Rand index and the energy ratio (finite rows);
    per scene too: ``{"all": ρ, scene: ρ, ...}``."""
    from scipy.stats import spearmanr

    def rho(rs):
        r = [x for x in rs if np.isfinite(x["energy_ratio"])]
        if len(r) < 3:
            return float("nan")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return float(spearmanr([x["rand"] for x in r], [x["energy_ratio"] for x in r]).statistic)
    out = {"all": rho(rows)}
    for s in dict.fromkeys(r["scene"] for r in rows):
        out[s] = rho([r for r in rows if r["scene"] == s])
    return out


def table(rows) -> str:
    """A markdown table of the rows."""
    lines = ["| scene | n (ROI) | kernel | editor step | Rand (rest vs pose) | energy / ARAP | editor stop | s |",
             "|---|---:|---|---|---:|---:|---|---:|"]
    for r in rows:
        lines.append(f"| {r['scene']} | {r['n']} | {r['kernel']} | {r['step']} | {r['rand']:.4f} | "
                     f"{r['energy_ratio']:.4f} | {r.get('stop', '')} ({r['iterations']}) | {r['seconds']:.1f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    import argparse
    p = argparse.ArgumentParser(prog="python -m arap_gle.study.segmentation")
    p.add_argument("scene", nargs="*", default=list(DEFAULT_SCENES))
    p.add_argument("--k", type=int, default=6)
    p.add_argument("--iterations", type=int, default=300)
    p.add_argument("--out", default="segmentation_study")
    a = p.parse_args(argv)
    rows = segmentation_study(a.scene or DEFAULT_SCENES, k=a.k, iterations=a.iterations)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    rho = correlation(rows)
    (out / "segmentation.json").write_text(json.dumps({"rows": rows, "spearman": rho}, indent=1))
    (out / "segmentation.md").write_text(table(rows) + "\n\nSpearman ρ(Rand, energy ratio): "
                                         + ", ".join(f"{k} {v:.3f}" for k, v in rho.items()) + "\n")
    print(table(rows))
    print("Spearman:", rho)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
