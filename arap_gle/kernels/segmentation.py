"""Kernel segmentation (paper §8): the vertices clustered by the kernel ``K(p, q)`` as their
similarity, "a segmentation canonically associated with an editing method".

**The choice.** Vertex ``p`` is described by how it moves when landmark handles are pulled:
its row of kernel columns ``x_p = K[p, S]`` for ``s`` landmarks ``S`` chosen by farthest-
point sampling (deterministic: the first landmark is drawn from ``seed``). Two vertices with
close rows move alike under every GLE edit with handles at the landmarks, which is what a
motion-based segmentation asks for. The rows need only ``kernel.columns(S)``, so every kernel
type serves it the same way (the exact kernels by ``s`` sparse solves, basis kernels in
O(n·r·s), wavelets, ROI kernels on their ROI), and no n×n matrix is formed. The rows are
then clustered by k-means (k-means++ seeding from ``seed``, Lloyd iterations weighted by the
vertex areas ``M`` so that the result does not depend on the sampling density, the best of
``restarts`` runs by weighted inertia). k-medoids on full kernel columns would cost n
columns (n solves for an exact kernel); spectral clustering of a kernel's eigenbasis would
exist only for spectral kernels.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..memory import check_memory
from ..mesh.roi import resolve_roi

__all__ = ["segment", "landmarks", "kernel_embedding", "weighted_kmeans", "rand_index"]


def landmarks(V, s, seed=0) -> np.ndarray:
    """(s,) farthest-point sample of the rows of ``V`` (Euclidean), the first drawn from
    ``seed``."""
    n = V.shape[0]
    rng = np.random.default_rng(seed)
    S = np.empty(s, np.int64)
    S[0] = rng.integers(n)
    d = np.linalg.norm(V - V[S[0]], axis=1)
    for i in range(1, s):
        S[i] = int(np.argmax(d))
        d = np.minimum(d, np.linalg.norm(V - V[S[i]], axis=1))
    return S


def kernel_embedding(kernel, s=64, seed=0, roi=None):
    """``(X, S)``: (|R|, s) the rows ``K[p, S]`` of the vertices ``p`` of the mesh (or of the
    ROI, in its local order) and the landmarks ``S`` (mesh ids)."""
    mesh = kernel.mesh
    ids = np.arange(mesh.n) if roi is None else roi.vertices
    s = int(min(s, ids.size))
    check_memory(8.0 * 2 * mesh.n * s, f"{s} kernel columns on {mesh.n} vertices (n × s)",
                 "use fewer landmarks")
    S = ids[landmarks(mesh.V[ids], s, seed)]
    X = np.asarray(kernel.columns(S), dtype=np.float64)[ids]
    return X, S


def _sqdist(X, sq, C):
    """(n, k) squared distances of the rows of ``X`` to the centres ``C``; no n×d temporary
    (``2 * X @ C.T`` would copy ``X`` every iteration)."""
    D = (C @ X.T).T
    D *= -2.0
    D += sq[:, None]
    D += np.einsum("ij,ij->i", C, C)[None, :]
    return D


def _lloyd(X, w, C, iterations):
    """Lloyd iterations from centres ``C`` (k, d); returns ``(labels, centres, D)``."""
    n, k = X.shape[0], C.shape[0]
    sq = np.einsum("ij,ij->i", X, X)
    lab = None
    for _ in range(iterations):
        D = _sqdist(X, sq, C)
        new = np.argmin(D, axis=1)
        # converged: (almost) no vertex changes part (1e-4 of them: the last moves of
        # Lloyd's iteration on smooth embeddings creep for hundreds of iterations)
        if lab is not None and np.count_nonzero(new != lab) <= 1e-4 * n:
            lab = new
            break
        lab = new
        # weighted means by one sparse product (a loop over parts reads X k times)
        Z = sp.csr_matrix((w, (lab, np.arange(n))), shape=(k, n))
        mass = np.asarray(Z.sum(axis=1)).ravel()
        full = mass > 0
        C[full] = (Z @ X)[full] / mass[full, None]
        for j in np.flatnonzero(~full):  # an emptied part takes the farthest point
            C[j] = X[int(np.argmax(D[np.arange(n), lab]))]
    D = _sqdist(X, sq, C)
    return np.argmin(D, axis=1), C, D


def weighted_kmeans(X, k, w=None, seed=0, restarts=4, iterations=100, sample=20000):
    """``(labels, inertia)``: k-means of the rows of ``X`` (n, d) with row weights ``w``
    (k-means++ seeding, Lloyd iterations; the best of ``restarts`` by ``Σ w ‖x − c‖²``).
    With more than ``sample`` rows the restarts run on a seeded sample of that many rows and
    the best centres are refined by a few Lloyd iterations on all rows. Deterministic for a
    given ``seed``; clusters are numbered by their first vertex."""
    n = X.shape[0]
    w = np.ones(n) if w is None else np.asarray(w, dtype=np.float64)
    rng = np.random.default_rng(seed)
    rows = np.sort(rng.choice(n, sample, replace=False)) if n > sample else np.arange(n)
    Xs, ws = X[rows], w[rows]
    m = rows.size
    sq = np.einsum("ij,ij->i", Xs, Xs)
    best = (None, np.inf, None)
    for _ in range(restarts):
        C = np.empty((k, X.shape[1]))
        C[0] = Xs[rng.choice(m, p=ws / ws.sum())]
        d2 = np.maximum(sq - 2.0 * (Xs @ C[0]) + C[0] @ C[0], 0)
        for j in range(1, k):
            p = ws * d2
            i = rng.choice(m, p=p / p.sum()) if p.sum() > 0 else rng.integers(m)
            C[j] = Xs[i]
            d2 = np.minimum(d2, np.maximum(sq - 2.0 * (Xs @ C[j]) + C[j] @ C[j], 0))
        lab, C, D = _lloyd(Xs, ws, C, iterations)
        inertia = float(np.sum(ws * np.maximum(D[np.arange(m), lab], 0)))
        if inertia < best[1]:
            best = (lab, inertia, C)
    if m < n:
        lab, C, D = _lloyd(X, w, best[2], 10)
        best = (lab, float(np.sum(w * np.maximum(D[np.arange(n), lab], 0))), C)
    lab = best[0]
    _, first = np.unique(lab, return_index=True)
    order = np.empty(k, np.int64)
    order[:] = -1
    ranks = np.argsort(np.argsort(first))
    order[np.unique(lab)] = ranks
    return order[lab], best[1]


def _kernel(mesh, kernel, roi):
    if kernel is None or isinstance(kernel, (dict, str)):
        from .spec import make_kernel
        if isinstance(kernel, str):
            kernel = parse_kernel(kernel)
        return make_kernel(mesh, kernel, roi=roi)
    from .roi import check_kernel_roi
    check_kernel_roi(kernel, roi, "segment")
    if getattr(kernel, "mesh", None) is None:
        raise ValueError("segment needs a kernel made for a mesh (kernel.mesh is None)")
    return kernel


def parse_kernel(text: str) -> dict:
    """A ``[method.kernel]`` table from a short spec: ``exact[:gradient|bilaplacian]``,
    ``spectral[:R[:PENALTY]]``, ``wavelets[:ALPHA]``, or a TOML inline table ``{type = ...}``.

    >>> parse_kernel("spectral:300:gradient")
    {'type': 'spectral', 'r': 300, 'penalty': 'gradient'}
    """
    text = text.strip()
    if text.startswith("{"):
        import tomllib
        try:
            return dict(tomllib.loads(f"k = {text}")["k"])
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"--kernel {text!r} is not a TOML inline table: {exc}") from None
    kind, *rest = text.split(":")
    try:
        if kind == "exact":
            return {"type": "exact", "penalty": rest[0] if rest else "gradient"}
        if kind in ("gradient", "bilaplacian"):
            return {"type": "exact", "penalty": kind}
        if kind == "spectral":
            t = {"type": "spectral"}
            if rest:
                t["r"] = int(rest[0])
            if len(rest) > 1:
                t["penalty"] = rest[1]
            return t
        if kind == "wavelets":
            return {"type": "wavelets", **({"penalty": ["alpha", float(rest[0])]} if rest else {})}
    except ValueError:
        raise ValueError(f"kernel {text!r}: a number was expected after {kind!r}") from None
    from ..validate import suggest
    raise ValueError(f"unknown kernel {kind!r}{suggest(kind, ['exact', 'gradient', 'bilaplacian', 'spectral', 'wavelets'])}; "
                     "expected exact[:PENALTY], spectral[:R[:PENALTY]], wavelets[:ALPHA] or "
                     "a TOML inline table")


def segment(mesh, kernel, k, roi=None, *, seed=0, landmarks=64, restarts=4) -> np.ndarray:
    """Segment ``mesh`` into ``k`` parts by the kernel as similarity (module docstring).

    Parameters
    ----------
    mesh : Mesh
    kernel : kernel object, ``[method.kernel]`` table (dict), short spec (str, see
        :func:`parse_kernel`) or None (the exact gradient kernel)
    k : int, 1 ≤ k ≤ the number of vertices (of the ROI)
    roi : ROI, optional
        Only its vertices are labelled; the others get ``-1``.
    seed : int
        Landmark and k-means seeding: the same seed gives the same labels.
    landmarks : int
        Number of kernel columns of the embedding (at most the vertex count).
    restarts : int
        k-means runs; the best is kept.

    Returns
    -------
    labels : (n,) int64, ``0..k-1`` numbered by first vertex (``-1`` outside an ROI).

    Examples
    --------
    >>> import numpy as np, arap_gle
    >>> mesh = arap_gle.shapes.bar((4.0, 1.0, 1.0), (16, 4, 4))
    >>> lab = arap_gle.segment(mesh, "bilaplacian", 2)
    >>> sorted(np.unique(lab).tolist()), bool(lab[mesh.V[:, 0].argmin()] != lab[mesh.V[:, 0].argmax()])
    ([0, 1], True)
    """
    roi = resolve_roi(mesh, roi)
    m = mesh.n if roi is None else roi.n
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 1 <= k <= m:
        where = "vertices" if roi is None else "vertices in the ROI"
        raise ValueError(f"k must be a whole number from 1 to {m} (the {where}), got {k!r}")
    for name, v in (("landmarks", landmarks), ("restarts", restarts)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise ValueError(f"{name} must be a whole number ≥ 1, got {v!r}")
    K = _kernel(mesh, kernel, roi)
    X, _ = kernel_embedding(K, max(int(landmarks), int(k)), seed, roi)
    w = mesh.mass if roi is None else mesh.mass[roi.vertices]
    lab, _ = weighted_kmeans(X, int(k), w, seed=seed, restarts=int(restarts))
    if roi is None:
        return lab
    out = np.full(mesh.n, -1, np.int64)
    out[roi.vertices] = lab
    return out


def rand_index(a, b) -> float:
    """The Rand index of two labellings (the fraction of vertex pairs on which they agree:
    same part in both or different parts in both), from their contingency table (O(n))."""
    a, b = np.asarray(a), np.asarray(b)
    if a.shape != b.shape:
        raise ValueError(f"labellings of different sizes: {a.shape} and {b.shape}")
    n = a.size
    _, ia = np.unique(a, return_inverse=True)
    _, ib = np.unique(b, return_inverse=True)
    T = np.zeros((ia.max() + 1, ib.max() + 1))
    np.add.at(T, (ia, ib), 1)
    pairs = n * (n - 1) / 2
    same_both = (T * (T - 1)).sum() / 2
    same_a = (T.sum(1) * (T.sum(1) - 1)).sum() / 2
    same_b = (T.sum(0) * (T.sum(0) - 1)).sum() / 2
    return float((pairs + 2 * same_both - same_a - same_b) / pairs) if pairs else 1.0
