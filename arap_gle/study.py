"""``arap-gle study truncation SCENE``: the paper's open question (§5: "we do not know how
the omission of high frequency eigenvectors will influence the result of editing").

For every truncation rank ``r`` the GLE result with the first ``r`` eigenpairs is compared
with the untruncated kernel (:class:`~arap_gle.ExactKernel`, the same penalty): largest
and RMS vertex distance and the handle error, all relative to the bounding-box diagonal.
"""
from __future__ import annotations

import csv
import sys
import warnings
from pathlib import Path

import numpy as np

from .eigenbasis import eigenbasis
from .gle import gle_solve
from .kernels import ExactKernel, SpectralKernel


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
        with warnings.catch_warnings(record=True) as w:
            warnings.simplefilter("always", RuntimeWarning)
            f = gle_solve(K, H, D, gamma=gamma)
        d = np.linalg.norm(f - exact, axis=1)
        rows.append({"r": r, "max": float(d.max() / diag), "rms": float(np.sqrt(np.mean(d**2)) / diag),
                     "handle": float(np.linalg.norm(f[H] - D, axis=1).max() / diag),
                     "least_squares": any("singular" in str(x.message) for x in w)})
        if progress:
            sys.stderr.write(f"[study] r = {r}: max {rows[-1]['max']:.3g}, rms {rows[-1]['rms']:.3g}, "
                             f"handle {rows[-1]['handle']:.3g}\n")
    return rows


def cli_study(args) -> int:
    from .scene import load_scene

    if args.what == "compare":
        print("\n".join(compare_table(compare(args.scene))))
        return 0
    if len(args.scene) != 1:
        raise ValueError("study truncation takes one scene")
    scene = load_scene(args.scene[0])
    H, C = scene.handles(), scene.targets(1.0)
    ranks = [int(x) for x in str(args.r).split(",") if x.strip()]
    gamma = float(scene.method.get("gamma", 0.0) or 0.0)
    rows = truncation_study(scene.mesh, H, C, ranks, penalty=args.penalty, gamma=gamma)
    out = Path(args.out) if args.out else Path(scene.path).with_name(Path(scene.path).stem + "_truncation")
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
    ax.set_title(f"{Path(scene.path).name}: truncated vs exact {args.penalty} kernel (γ = {gamma:g})", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "truncation.png", dpi=120)
    print(f"{scene.mesh.name} (n = {scene.mesh.n}, l = {len(H)} handles), penalty {args.penalty}, gamma {gamma:g}")
    print("| r | max distance | RMS distance | handle error |")
    print("|---|---|---|---|")
    for x in rows:
        ls = " (least squares)" if x["least_squares"] else ""
        print(f"| {x['r']} | {x['max']:.2e} | {x['rms']:.2e} | {x['handle']:.2e}{ls} |")
    print(f"wrote {out / 'truncation.csv'} and {out / 'truncation.png'}")
    return 0


#: The methods compared by ``arap-gle study compare`` (name, method table).
COMPARE_METHODS = [
    ("naive Laplacian", {"name": "naive-laplacian"}),
    ("classic ARAP", {"name": "arap", "iterations": 200, "tol": 1e-6}),
    ("libigl ARAP", {"name": "libigl-arap", "iterations": 200, "tol": 1e-6}),
    ("ARAP-GLE exact gradient", {"name": "arap-gle", "iterations": 200, "tol": 1e-6,
                                 "kernel": {"type": "exact", "penalty": "gradient"}}),
    ("ARAP-GLE exact bi-Laplacian", {"name": "arap-gle", "iterations": 200, "tol": 1e-6,
                                     "kernel": {"type": "exact", "penalty": "bilaplacian"}}),
    ("ARAP-GLE spectral r=100 bi-Laplacian, γ=1e-4", {"name": "arap-gle", "iterations": 200, "tol": 1e-6, "gamma": 1e-4,
                                                "kernel": {"type": "spectral", "r": 100, "penalty": "bilaplacian"}}),
    ("ARAP-GLE spectral r=100 gradient, γ=1e-4", {"name": "arap-gle", "iterations": 200, "tol": 1e-6, "gamma": 1e-4,
                                            "kernel": {"type": "spectral", "r": 100, "penalty": "gradient"}}),
]


def compare(scene_paths, methods=COMPARE_METHODS, progress=True):
    """Run every method on the final targets (t = 1) of every scene, from the rest pose.

    Returns rows: scene, method, ARAP energy (spokes and rims), handle residual and the
    largest distance from classic ARAP's result (both / bbox diagonal), iterations,
    seconds, converged, reason.
    """
    import time

    from .methods import make_solver
    from .scene import load_scene

    rows = []
    for p in scene_paths:
        sc = load_scene(p)
        m, H, C = sc.mesh, sc.handles(), sc.targets(1.0)
        ref = None
        results = []
        for label, params in methods:
            solver = make_solver(m, params)
            t = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                res = solver.solve(H, C)
            secs = time.perf_counter() - t
            if params["name"] == "arap":
                ref = res.U
            results.append((label, res, secs))
            if progress:
                sys.stderr.write(f"[compare] {Path(p).stem}: {label}: {res.iterations} it, {secs:.2f} s\n")
        from .arap_energy import arap_energy
        E = arap_energy(m, "spokes_and_rims")
        for label, res, secs in results:
            rows.append({"scene": Path(p).stem, "method": label, "energy": float(E(res.U)),
                         "residual": res.handle_residual / m.bbox_diagonal,
                         "dist_arap": float(np.linalg.norm(res.U - ref, axis=1).max() / m.bbox_diagonal),
                         "iterations": res.iterations, "seconds": secs, "converged": res.converged,
                         "reason": res.reason})
    return rows


def compare_table(rows):
    out = ["| scene | method | ARAP energy | handle residual | max dist. from classic ARAP | iterations | seconds | converged |",
           "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['scene']} | {r['method']} | {r['energy']:.4g} | {r['residual']:.1e} | {r['dist_arap']:.2e} "
                   f"| {r['iterations']} | {r['seconds']:.2f} | {'yes' if r['converged'] else 'no'} |")
    return out
