"""Tests for solvers/diffusion_wavelets_sparse.py, against the exact dense construction.

The sparse tree has the dense tree's levels (counted by sparse LDLᵀ inertia) and evaluates
kernels as ``g(T)``: exact on the deflated coarse and finest levels, a Jackson-damped
Chebyshev series (degree 300) on the bulk. The tolerances below are the measured accuracy
of that series with some margin, not round-off: eigenvalues within ~1e-3 of a level
threshold get a weight between the two levels' weights.
"""
from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from solvers import diffusion_wavelets_sparse as dws
from arap_gle.bench.wavelets import sphere_mesh_operator, sphere_points
from arap_gle.kernels.diffusion import mesh_operator, pointcloud_operator
from arap_gle.mesh.shapes import icosphere
from solvers.diffusion_wavelets import diffusion_wavelets
from solvers.diffusion_wavelets_sparse import (SparseWaveletTree, diffusion_wavelets_sparse,
                                               jackson_step_series, spectral_counts)

EPS = 1e-6


def icosphere_operator(subdivisions):
    """The library's mesh operator on an icosphere, and its Voronoi mass."""
    mesh = icosphere(subdivisions)
    return mesh_operator(mesh), mesh.mass


def _weights(m, alpha):
    w = np.arange(1, m + 2, dtype=float) ** alpha
    w[-1] = w[-2]  # V_m takes level m's weight
    return w


@pytest.fixture(scope="module")
def cases():
    """name -> (T, sparse tree, dense tree, eigenvalues, eigenvectors)."""
    out = {}
    ops = {"mesh642": icosphere_operator(3)[0],
           "knn642": pointcloud_operator(sphere_points(642)),
           "knn2000": pointcloud_operator(sphere_points(2000)),
           "mesh2000": sphere_mesh_operator(2000)}
    for name, T in ops.items():
        dense = diffusion_wavelets(T, EPS, localize=False)  # its basis: T's eigenvectors
        o = np.argsort(dense.eigenvalues)
        lam, Q = dense.eigenvalues[o], np.asarray(dense.basis())[:, o]
        out[name] = (T, diffusion_wavelets_sparse(T, EPS), dense, lam, Q)
    return out


ALL = ["mesh642", "knn642", "knn2000", "mesh2000"]


# ------------------------------------------------------------------------------ levels
@pytest.mark.parametrize("name", ALL)
def test_same_levels_and_dims_as_the_dense_construction(cases, name):
    T, tree, dense, lam, _ = cases[name]
    n = T.shape[0]
    assert tree.n_levels == dense.n_levels
    assert tree.level_dims() == dense.level_dims()
    assert sum(tree.level_dims()) == n
    # the dims are the spectral counts #{λ > θ_j} of the dense definition
    th = EPS ** (0.5 ** np.arange(tree.n_levels))
    assert tree.scaling_dims()[1:] == [int(np.count_nonzero(lam > t)) for t in th]
    np.testing.assert_allclose(tree.thresholds, th)
    lv = tree.levels()
    assert lv.shape == (n,) and lv.min() >= 1 and lv.max() == tree.n_levels


def test_spectral_counts_are_the_inertia(cases):
    T, _, _, lam, _ = cases["mesh2000"]
    th = [1e-6, 1e-3, 0.2, 0.5, 0.9, 0.999]
    assert spectral_counts(T, th) == [int(np.count_nonzero(lam > t)) for t in th]


def test_last_level_one_function_per_component():
    T1, m1 = icosphere_operator(2)
    T2, m2 = icosphere_operator(3)
    T = sp.block_diag([T1, T2]).tocsr()
    tree = diffusion_wavelets_sparse(T, EPS)
    dense = diffusion_wavelets(T, EPS)
    assert tree.level_dims()[-1] == 2 and tree.level_dims() == dense.level_dims()
    # V_m is spanned by M^{1/2} on each component: the top exact eigenvectors
    n1 = T1.shape[0]
    N = np.zeros((T.shape[0], 2))
    N[:n1, 0] = np.sqrt(m1) / np.linalg.norm(np.sqrt(m1))
    N[n1:, 1] = np.sqrt(m2) / np.linalg.norm(np.sqrt(m2))
    Vm = tree.X_top[:, -2:]
    assert np.max(np.abs(Vm @ Vm.T - N @ N.T)) < 1e-9
    # the kernel with weight 1 on V_m only is the projector onto it
    w = np.zeros(tree.n_levels + 1)
    w[-1] = 1.0
    H = np.array([0, 5, n1 + 3])
    np.testing.assert_allclose(tree.kernel_columns(w, H), (N @ N.T)[:, H], atol=1e-9)


def test_progress_and_max_levels(cases):
    T, full, _, _, _ = cases["mesh642"]
    calls = []
    tree = diffusion_wavelets_sparse(T, EPS, max_levels=4, progress=lambda j, d: calls.append((j, d)))
    dense = diffusion_wavelets(T, EPS, max_levels=4)
    assert tree.n_levels == 4 and tree.level_dims() == dense.level_dims()
    assert calls == [(j, tree.n - sum(tree.level_dims()[:j])) for j in range(1, 5)]
    zero = diffusion_wavelets_sparse(T, EPS, max_levels=0)
    assert zero.n_levels == 0 and zero.level_dims() == [tree.n]
    Y = np.random.default_rng(0).normal(size=(tree.n, 2))
    np.testing.assert_allclose(zero.apply_kernel([3.0], Y), 3.0 * Y, atol=1e-12)


# ------------------------------------------------------------------ orthonormality, nesting
@pytest.mark.parametrize("name", ALL)
def test_exact_eigenvectors_orthonormal_and_in_their_levels(cases, name):
    T, tree, _, lam, _ = cases[name]
    X = np.hstack([tree.X_top, tree.X_bot])
    assert X.shape[1] == tree.lam_top.size + tree.lam_bot.size > 0
    assert np.max(np.abs(X.T @ X - np.eye(X.shape[1]))) < 1e-10
    # they are eigenvectors, with the top / bottom eigenvalues
    R = T @ X - X * np.r_[tree.lam_top, tree.lam_bot]
    assert np.max(np.abs(R)) < 1e-8
    np.testing.assert_allclose(tree.lam_top, lam[lam.size - tree.lam_top.size:], atol=1e-10)
    np.testing.assert_allclose(tree.lam_bot, lam[:tree.lam_bot.size], atol=1e-10)


def test_basis_orthonormal_nested_and_the_dense_one(cases):
    T, tree, _, _, _ = cases["mesh642"]
    B = tree.basis()
    n = tree.n
    assert B.shape == (n, n) and np.max(np.abs(B.T @ B - np.eye(n))) < 1e-10
    off = np.concatenate([[0], np.cumsum(tree.level_dims())])
    # nesting: V_{j+1} ⊂ V_j, with V_j = span of the columns from block j on
    for j in range(tree.n_levels - 1):
        Vj, Vj1 = B[:, off[j]:], B[:, off[j + 1]:]
        assert np.linalg.norm(Vj1 - Vj @ (Vj.T @ Vj1)) < 1e-9
    assert tree.block(0).shape == (n, tree.level_dims()[0])


@pytest.mark.parametrize("name", ["mesh642", "knn2000"])
def test_level_projectors_are_nested_and_idempotent(cases, name):
    """The kernel with weight 1 on V_j, 0 below, is ≈ P_{V_j}; P_{j+1} P_j ≈ P_{j+1}."""
    T, tree, _, _, _ = cases[name]
    m = tree.n_levels
    Y = np.random.default_rng(1).normal(size=(tree.n, 4))

    def P(j, X):
        w = np.zeros(m + 1)
        w[j:] = 1.0  # blocks W_{j+1}, …, V_m: V_j
        return tree.apply_kernel(w, X)

    for j in range(1, m):
        PjY = P(j, Y)
        scale = np.linalg.norm(PjY)
        if scale == 0:
            continue
        assert np.linalg.norm(P(j + 1, PjY) - P(j + 1, Y)) < 5e-2 * scale
        assert np.linalg.norm(P(j, PjY) - PjY) < 5e-2 * scale


# ------------------------------------------------------------------------------ kernels
@pytest.mark.parametrize("name", ALL)
@pytest.mark.parametrize("alpha", [0.0, 2.0, 4.0])
def test_kernel_columns_close_to_the_dense_construction(cases, name, alpha):
    T, tree, dense, _, _ = cases[name]
    n = tree.n
    w = _weights(tree.n_levels, alpha)
    H = np.array([0, 7, n // 3, n // 2, n - 1])
    Ks, Kd = tree.kernel_columns(w, H), dense.kernel_columns(w, H)
    err = np.max(np.abs(Ks - Kd)) / np.max(np.abs(Kd))
    if alpha == 0:
        assert err < 1e-12  # the identity, exactly
    else:
        assert err < 1.5e-2, err  # measured 2e-3 .. 8e-3 at degree 300


def test_kernel_columns_equal_E_diag_Et_from_the_sparse_trees_basis(cases):
    T, tree, _, _, _ = cases["knn642"]
    w = _weights(tree.n_levels, 4.0)
    E = tree.basis()
    K = (E * w[np.repeat(np.arange(tree.n_levels + 1), tree.level_dims())]) @ E.T
    H = np.array([1, 100, 641])
    err = np.max(np.abs(tree.kernel_columns(w, H) - K[:, H])) / np.max(np.abs(K[:, H]))
    assert err < 1e-2


@pytest.mark.parametrize("name", ["mesh2000", "knn2000"])
@pytest.mark.parametrize("alpha", [1.0, 4.0])
def test_effective_weights_exact_away_from_thresholds(cases, name, alpha):
    """uᵢᵀ K uⱼ: diagonal (K is a function of T), equal to the level's weight (to 1.5e-2
    relative; measured ≤ 7e-3) for every eigenvalue farther than 0.01 from all thresholds,
    and monotone in λ (no Gibbs oscillation: near a threshold, between the two weights)."""
    T, tree, _, lam, Q = cases[name]
    sel = np.arange(0, lam.size, 5)  # every fifth eigenpair keeps the test fast
    lam, Q = lam[sel], Q[:, sel]
    w = _weights(tree.n_levels, alpha)
    g = w[(lam[:, None] > tree.thresholds[None, :]).sum(axis=1)]
    C = Q.T @ tree.apply_kernel(w, Q)
    gt = np.diag(C)
    assert np.max(np.abs(C - np.diag(gt))) < 1e-10 * w.max()
    far = np.min(np.abs(lam[:, None] - tree.thresholds[None, :]), axis=1) > 1e-2
    assert far.mean() > 0.8
    assert np.max(np.abs(gt[far] - g[far]) / g[far]) < 1.5e-2
    assert np.all(np.diff(gt) > -1e-8 * w.max())  # lam ascending: weights non-decreasing
    assert gt.min() > w.min() * (1 - 1e-6) and gt.max() < w.max() * (1 + 1e-6)


def test_degree_is_a_convergent_knob(cases):
    T, tree, dense, _, _ = cases["mesh642"]
    w = _weights(tree.n_levels, 4.0)
    H = np.array([0, 300])
    Kd = dense.kernel_columns(w, H)
    errs = []
    for degree in (40, 300):
        t = diffusion_wavelets_sparse(T, EPS, degree=degree)
        errs.append(np.linalg.norm(t.kernel_columns(w, H) - Kd) / np.linalg.norm(Kd))
    assert errs[1] < 0.5 * errs[0]
    # everything deflated (deflate_max = n): exact to round-off
    t = diffusion_wavelets_sparse(T, EPS, deflate_max=T.shape[0])
    assert np.max(np.abs(t.kernel_columns(w, H) - Kd)) < 1e-9 * np.max(np.abs(Kd))


def test_products_are_consistent(cases):
    T, tree, _, _, _ = cases["knn642"]
    w = _weights(tree.n_levels, 2.0)
    H = np.array([3, 0, 77, 600])
    C = tree.kernel_columns(w, H)
    np.testing.assert_allclose(tree.kernel_block(w, H), C[H], atol=1e-12 * np.abs(C).max())
    a = np.random.default_rng(0).normal(size=(H.size, 3))
    np.testing.assert_allclose(tree.apply_columns(w, H, a), C @ a, atol=1e-11 * np.abs(C).max())
    np.testing.assert_allclose(tree.apply_columns(w, H, a[:, 0]), C @ a[:, 0],
                               atol=1e-11 * np.abs(C).max())
    # symmetric
    KH = tree.kernel_columns(w, np.arange(tree.n))[H]
    np.testing.assert_allclose(KH.T, C, atol=1e-11 * np.abs(C).max())
    with pytest.raises(ValueError):
        tree.apply_kernel(np.ones(tree.n_levels + 3), np.ones(tree.n))
    with pytest.raises(ValueError):
        tree.apply_kernel(w, np.ones(tree.n - 1))


def test_jackson_series_is_monotone_and_bounded():
    x = np.linspace(-1, 1, 2001)
    c = jackson_step_series(200, [0.1, 0.5], [3.0, 5.0], 1.0)
    y = np.polynomial.chebyshev.chebval(x, c)
    assert np.all(np.diff(y) > -1e-6) and y.min() > 1 - 1e-5 and y.max() < 9 + 1e-5
    assert abs(y[0] - 1) < 1e-3 and abs(y[-1] - 9) < 1e-3 and abs(y[1300] - 4) < 1e-3


# ------------------------------------------------------------------ persistence, limits
def test_to_dict_round_trip(tmp_path, cases):
    T, tree, _, _, _ = cases["mesh642"]
    path = tmp_path / "dws.npz"
    np.savez(path, **tree.to_dict())
    with np.load(path) as f:
        back = SparseWaveletTree.from_dict(f)
    assert back.level_dims() == tree.level_dims() and back.n_levels == tree.n_levels
    w = _weights(tree.n_levels, 3.0)
    assert np.array_equal(back.kernel_columns(w, [0, 9]), tree.kernel_columns(w, [0, 9]))
    with pytest.raises(ValueError):
        SparseWaveletTree.from_dict({"basis": np.eye(2)})


def test_basis_refused_for_large_n(cases, monkeypatch):
    _, tree, _, _, _ = cases["knn642"]
    monkeypatch.setattr(dws, "BASIS_MAX_N", 100)
    fresh = SparseWaveletTree.from_dict(tree.to_dict())
    with pytest.raises(MemoryError, match="refused"):
        fresh.basis()
    with pytest.raises(MemoryError):
        fresh.block(4)
    fresh.kernel_columns(_weights(tree.n_levels, 1.0), [0])  # kernels still work


def test_validation():
    T = pointcloud_operator(sphere_points(200))
    a = diffusion_wavelets_sparse(T, EPS)
    b = diffusion_wavelets_sparse(T.toarray(), EPS)
    assert a.level_dims() == b.level_dims()
    Tn = T.toarray()
    Tn[0, 1] += 1e-3
    with pytest.raises(ValueError, match="symmetric"):
        diffusion_wavelets_sparse(Tn, EPS)
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        diffusion_wavelets_sparse(2.0 * T, EPS)
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        diffusion_wavelets_sparse(T - 0.9 * sp.eye(200), EPS)
    with pytest.raises(ValueError, match="square"):
        diffusion_wavelets_sparse(sp.csr_matrix((3, 4)), EPS)
    Tnan = T.copy()
    Tnan.data[0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        diffusion_wavelets_sparse(Tnan, EPS)
    for bad in (0.0, 1.0, -1e-3):
        with pytest.raises(ValueError, match="precision"):
            diffusion_wavelets_sparse(T, bad)
    with pytest.raises(ValueError, match="max_levels"):
        diffusion_wavelets_sparse(T, EPS, max_levels=-1)
    with pytest.raises(ValueError, match="degree"):
        diffusion_wavelets_sparse(T, EPS, degree=1)
    with pytest.raises(ValueError, match="deflate_max"):
        diffusion_wavelets_sparse(T, EPS, deflate_max=-2)
    with pytest.raises(TypeError):
        diffusion_wavelets_sparse(T, EPS, progress=3)
    # a projector: one level, W_1 = its kernel, V_1 = its range
    t = diffusion_wavelets_sparse(np.diag([1.0, 1.0, 0.0, 0.0, 0.0]), EPS)
    assert t.n_levels == 1 and t.level_dims() == [3, 2]
    np.testing.assert_allclose(t.kernel_columns([1.0, 4.0], [0, 3]),
                               np.diag([4.0, 4, 1, 1, 1])[:, [0, 3]], atol=1e-12)


# ------------------------------------------------------------------ in the kernel
def test_wavelet_kernel_sparse_construction(tmp_path, monkeypatch):
    monkeypatch.setenv("ARAP_GLE_CACHE", str(tmp_path / "cache"))
    import arap_gle
    from arap_gle import Mesh, gle_solve, shapes
    from arap_gle.kernels.spec import make_kernel
    from arap_gle.kernels.wavelets import WaveletKernel, resolve_construction

    mesh = shapes.icosphere(3)
    H = np.array([0, 11, 300])
    D = np.array([[0, 0, 0], [0, 0, 0.3], [0.1, 0, 0]])
    built = {}
    for op in ("mesh", "pointcloud"):
        Kd = WaveletKernel(mesh, op, penalty=("alpha", 4), progress=False, construction="dense")
        Ks = WaveletKernel(mesh, op, penalty=("alpha", 4), progress=False, construction="sparse")
        assert Ks.construction == "sparse" and Ks.tree.sparse and not hasattr(Kd.tree, "sparse")
        assert Ks.tree.level_dims() == Kd.tree.level_dims()
        Cd, Cs = Kd.columns(H), Ks.columns(H)
        assert np.max(np.abs(Cd - Cs)) < 1e-2 * np.max(np.abs(Cd))
        assert np.max(np.abs(Kd.block(H) - Ks.block(H))) < 1e-2 * np.max(np.abs(Kd.block(H)))
        a = np.random.default_rng(0).normal(size=(3, 3))
        np.testing.assert_allclose(Ks.apply(H, a), Cs @ a, atol=1e-12 * np.abs(Cs).max())
        Y = np.random.default_rng(1).normal(size=(mesh.n, 2))
        assert np.max(np.abs(Ks.apply_full(Y) - Kd.apply_full(Y))) < 2e-2 * np.max(np.abs(Kd.apply_full(Y)))
        f = gle_solve(Ks, H, D, gamma=1e-4)
        assert np.max(np.abs(f - gle_solve(Kd, H, D, gamma=1e-4))) < 1e-2 * np.abs(D).max()
        r = arap_gle.Editor(mesh, Ks).solve(H, mesh.V[H] + D, iterations=3)
        assert np.all(np.isfinite(r.U)) and r.handle_residual < 1e-8
        assert Ks.with_penalty(("beta", 2.0)).tree is Ks.tree
        built[op] = Ks
    # the disk cache keeps the constructions apart and reloads the sparse tree
    fresh = Mesh(mesh.V.copy(), mesh.F.copy(), name=mesh.name)
    import solvers.diffusion_wavelets_sparse as mod
    monkeypatch.setattr(mod, "diffusion_wavelets_sparse", lambda *a, **k: pytest.fail("rebuilt"))
    K2 = WaveletKernel(fresh, "mesh", penalty=("alpha", 4), progress=False, construction="sparse")
    assert K2.tree.sparse and K2.tree.level_dims() == built["mesh"].tree.level_dims()
    np.testing.assert_array_equal(K2.columns(H), built["mesh"].columns(H))
    # auto: dense for small meshes, sparse above the threshold
    assert resolve_construction("auto", 500) == "dense" and resolve_construction("auto", 10 ** 5) == "sparse"
    with pytest.raises(ValueError, match="construction"):
        WaveletKernel(mesh, "mesh", progress=False, construction="fast")
    with pytest.raises(ValueError, match="construction"):
        make_kernel(mesh, {"type": "wavelets", "construction": "sparce"})
    K3 = make_kernel(mesh, {"type": "wavelets", "construction": "dense", "levels": 12})
    assert K3.construction == "dense"


def test_sparse_kernel_evaluates_one_series_per_handle_set(tmp_path, monkeypatch):
    monkeypatch.setenv("ARAP_GLE_CACHE", str(tmp_path / "cache"))
    from arap_gle import GLEProblem, shapes
    from arap_gle.kernels.wavelets import WaveletKernel

    mesh = shapes.icosphere(3)
    K = WaveletKernel(mesh, "mesh", penalty=("alpha", 4), progress=False, construction="sparse")
    calls = []
    real = K.tree.kernel_columns
    monkeypatch.setattr(K.tree, "kernel_columns", lambda w, rows: calls.append(1) or real(w, rows))
    H = np.array([0, 11, 300])
    D = np.array([[0, 0, 0], [0, 0, 0.3], [0.1, 0, 0]])
    prob = GLEProblem(K, H, gamma=1e-4)   # block
    f1, f2 = prob.solve(D), prob.solve(2 * D)  # apply, then kept columns
    assert len(calls) == 1
    assert np.allclose(f2, 2 * f1, rtol=1e-12, atol=1e-15)
    C = K.columns(H)
    assert np.array_equal(K.block(H), 0.5 * (C[H] + C[H].T)) and len(calls) == 1
    K.columns(H[::-1])  # another handle set: a new evaluation
    assert len(calls) == 2
