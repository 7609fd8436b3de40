"""Tests for solvers/diffusion_wavelets.py (Coifman–Maggioni diffusion wavelets).

Level numbering under test (the paper's): V_j = numerical range of T^(2^(j-1)) on V_{j-1},
W_j = V_{j-1} ⊖ V_j, so in T's eigenbasis W_1 <-> |λ| <= ε and, for j >= 2,
W_j <-> ε^(1/2^(j-2)) < |λ| <= ε^(1/2^(j-1)).
"""
from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from arap_gle.bench.wavelets import sphere_points
from arap_gle.kernels import diffusion
from arap_gle.mesh.mesh import Mesh
from arap_gle.mesh.shapes import icosphere
from solvers.diffusion_wavelets import WaveletTree, diffusion_wavelets, localize_basis

EPS = 1e-6


# ------------------------------------------------------------------------------------
# operators: the library's (arap_gle.kernels.diffusion), on icospheres and Fibonacci spheres
# ------------------------------------------------------------------------------------
def mesh_operator(mesh):
    """T = I - τ M^-1/2 A M^-1/2 (cotangent A, Voronoi mass), τ = 1/λ_max: spectrum [0, 1].

    Returns (T sparse, mass diagonal)."""
    return diffusion.mesh_operator(mesh), mesh.mass


def knn_operator(n):
    """The paper's Gaussian kNN operator (k = 10) on the n-point Fibonacci sphere."""
    return diffusion.pointcloud_operator(sphere_points(n))


@pytest.fixture(scope="module")
def sphere642():
    mesh = icosphere(3)
    assert mesh.n == 642
    T, mass = mesh_operator(mesh)
    return T, mass, diffusion_wavelets(T, EPS)


@pytest.fixture(scope="module")
def knn2000():
    T = knn_operator(2000)
    return T, diffusion_wavelets(T, EPS)


@pytest.fixture(scope="module")
def knn800():
    T = knn_operator(800)
    return T, diffusion_wavelets(T, EPS)


def _proj_dist(A, B):
    """max |P_A - P_B| for orthonormal A, B."""
    return float(np.max(np.abs(A @ A.T - B @ B.T)))


def _kill_dims(lam, eps, m):
    """dim V_j = #{|λ|^(2^(j-1)) > ε}, j = 0..m (V_0 = R^n)."""
    a = np.minimum(np.abs(lam), 1.0)
    return [a.size] + [int(np.count_nonzero(a ** (2.0 ** (j - 1)) > eps)) for j in range(1, m + 1)]


# ------------------------------------------------------------------------------------
# orthogonality and structure
# ------------------------------------------------------------------------------------
def test_orthonormal_642_mesh_operator(sphere642):
    _, _, tree = sphere642
    B = tree.basis()
    assert B.shape == (642, 642)
    assert np.max(np.abs(B.T @ B - np.eye(642))) < 1e-10


def test_orthonormal_642_eigenvector_variant(sphere642):
    T, _, _ = sphere642
    tree = diffusion_wavelets(T, EPS, localize=False)
    B = tree.basis()
    assert np.max(np.abs(B.T @ B - np.eye(642))) < 1e-10


def test_orthonormal_2000_knn_operator(knn2000):
    _, tree = knn2000
    B = tree.basis()
    assert B.shape == (2000, 2000)
    assert np.max(np.abs(B.T @ B - np.eye(2000))) < 1e-10


@pytest.mark.parametrize("which", ["mesh", "knn"])
def test_level_dims_levels_and_nesting(which, sphere642, knn800):
    tree = sphere642[2] if which == "mesh" else knn800[1]
    n, m = tree.n, tree.n_levels
    dims = tree.level_dims()
    assert len(dims) == m + 1 and sum(dims) == n and min(dims) >= 0
    lv = tree.levels()
    assert lv.shape == (n,) and lv.min() >= 1 and lv.max() == m
    assert np.array_equal(np.bincount(lv, minlength=m + 1)[1:],
                          np.r_[dims[:m - 1], dims[m - 1] + dims[m]])
    # V_0 = R^n with the delta basis
    assert np.array_equal(tree.scaling(0), np.eye(n))
    prev = tree.scaling(0)
    for j in range(1, m + 1):
        Phi = tree.scaling(j)
        Psi = tree.wavelets(j)
        assert Phi.shape == (n, prev.shape[1] - Psi.shape[1])
        assert np.max(np.abs(Phi.T @ Phi - np.eye(Phi.shape[1]))) < 1e-10
        # nesting V_j ⊂ V_{j-1}, W_j ⊂ V_{j-1}, W_j ⟂ V_j
        assert np.max(np.abs(Phi - prev @ (prev.T @ Phi))) < 1e-10
        assert np.max(np.abs(Psi - prev @ (prev.T @ Psi)), initial=0.0) < 1e-10
        assert np.max(np.abs(Psi.T @ Phi), initial=0.0) < 1e-10
        prev = Phi
    assert np.array_equal(tree.scaling(m), tree.block(m))


def test_dims_follow_the_dyadic_powers_and_full_rank_levels_are_empty(knn800):
    T, tree = knn800
    lam = np.linalg.eigvalsh(T.toarray())
    dims = tree.level_dims()
    m = tree.n_levels
    vdims = [tree.n - sum(dims[:j]) for j in range(m + 1)]
    assert vdims == _kill_dims(lam, EPS, m)
    # the lazy walk has λ_min ≈ 0.5: T, T^2, ..., stay numerically invertible, W_j empty
    first = next(j for j in range(1, m + 1) if dims[j - 1] > 0)
    assert first >= 3
    assert all(d == 0 for d in dims[:first - 1])
    assert np.min(lam) ** (2.0 ** (first - 2)) > EPS >= np.min(lam) ** (2.0 ** (first - 1))


# ------------------------------------------------------------------------------------
# coarsest level
# ------------------------------------------------------------------------------------
def test_last_level_is_the_top_eigenvector_one_component(sphere642):
    T, mass, tree = sphere642
    assert tree.level_dims()[-1] == 1
    v = tree.scaling(tree.n_levels)[:, 0]
    lam, Q = np.linalg.eigh(T.toarray())
    assert abs(abs(v @ Q[:, -1]) - 1.0) < 1e-10
    # T's eigenvalue-1 eigenvector is M^{1/2} · constant
    s = np.sqrt(mass) / np.linalg.norm(np.sqrt(mass))
    assert abs(abs(v @ s) - 1.0) < 1e-10


def test_last_level_one_function_per_component():
    s2, s3 = icosphere(2), icosphere(3)
    T1, m1 = mesh_operator(s2)
    T2, m2 = mesh_operator(Mesh(0.5 * s3.V + 3.0, s3.F))
    T = sp.block_diag([T1, T2]).tocsr()
    n1 = s2.n
    tree = diffusion_wavelets(T, EPS)
    assert tree.level_dims()[-1] == 2
    Vm = tree.scaling(tree.n_levels)
    # span equality with T's top two eigenvectors (eigenvalue 1, multiplicity 2)
    lam, Q = np.linalg.eigh(T.toarray())
    assert lam[-2] > 1 - 1e-10 and lam[-3] < 1 - 1e-3
    assert _proj_dist(Vm, Q[:, -2:]) < 1e-9
    # ... which is spanned by M^{1/2} on each component
    N = np.zeros((T.shape[0], 2))
    N[:n1, 0] = np.sqrt(m1) / np.linalg.norm(np.sqrt(m1))
    N[n1:, 1] = np.sqrt(m2) / np.linalg.norm(np.sqrt(m2))
    assert _proj_dist(Vm, N) < 1e-9
    # localisation separates the components: each function lives on one of them
    for k in range(2):
        e1 = np.sum(Vm[:n1, k] ** 2)
        assert min(e1, 1 - e1) < 1e-12
    B = tree.basis()
    assert np.max(np.abs(B.T @ B - np.eye(B.shape[0]))) < 1e-10


# ------------------------------------------------------------------------------------
# spectral localisation
# ------------------------------------------------------------------------------------
def _band_energies(tree, T, eps):
    """Per-level fraction of the energy of W_j's functions at eigenvalues in its band."""
    lam, Q = np.linalg.eigh(T.toarray())
    a = np.minimum(np.abs(lam), 1.0)
    out = {}
    for j in range(1, tree.n_levels + 1):
        Psi = tree.wavelets(j)
        if Psi.shape[1] == 0:
            continue
        hi = eps ** (1.0 / 2.0 ** (j - 1))
        lo = 0.0 if j == 1 else eps ** (1.0 / 2.0 ** (j - 2))
        band = (a > lo) & (a <= hi)
        C = Q.T @ Psi  # coefficients of the functions in T's eigenbasis (columns: unit norm)
        per_function = np.sum(C[band] ** 2, axis=0)
        out[j] = (float(np.mean(per_function)), float(np.min(per_function)), lo, hi)
    return out


@pytest.mark.parametrize("which", ["mesh162", "knn400"])
def test_wavelets_are_spectrally_localised(which):
    """W_j is what T^(2^(j-2)) keeps and T^(2^(j-1)) kills at precision ε, so its
    functions must live at eigenvalues ε^(1/2^(j-2)) < λ <= ε^(1/2^(j-1)).

    The construction computes these bands exactly (one eigendecomposition of T), so every
    function of every non-empty level must have all but 1e-9 of its energy in its band
    (measured: all but 3e-15 on both operators; the slack only covers an eigenvalue lying
    within rounding of a band edge). A Gram–Schmidt construction at precision ε (vitali)
    would not pass this: its subspaces match ours to ~97% at the densest band, see
    test_agrees_with_vitali.
    """
    if which == "mesh162":
        T, _ = mesh_operator(icosphere(2))
    else:
        T = knn_operator(400)
    tree = diffusion_wavelets(T, EPS)
    energies = _band_energies(tree, T, EPS)
    assert len(energies) >= 4
    for j, (mean, worst, lo, hi) in energies.items():
        assert worst > 1.0 - 1e-9, (j, mean, worst, lo, hi)


def test_band_test_detects_a_wrong_level_assignment():
    """The band check above fails for a basis whose levels are shifted by one."""
    T = knn_operator(400)
    tree = diffusion_wavelets(T, EPS, localize=False)
    # the same columns, labelled with the brief-style numbering (one level lower)
    dims = tree.level_dims()
    assert dims[0] == 0
    shifted = WaveletTree(tree.basis(), dims[1:-1] + [0, dims[-1]], EPS, False)
    energies = _band_energies(shifted, T, EPS)
    assert any(worst < 0.5 for (_, worst, _, _) in energies.values())


def test_localisation_changes_functions_not_subspaces(knn800):
    T, tree = knn800
    plain = diffusion_wavelets(T, EPS, localize=False)
    assert plain.level_dims() == tree.level_dims()
    n = tree.n

    def participation(X):
        return np.median(np.sum(X ** 2, 0) ** 2 / np.sum(X ** 4, 0))

    first = next(k for k, d in enumerate(tree.level_dims()) if d > 0)
    A, B = tree.block(first), plain.block(first)
    assert _proj_dist(A, B) < 1e-10
    assert participation(A) < 0.01 * n  # measured 4.5 vertices out of 800
    assert participation(B) > 0.1 * n  # eigenvectors: 245
    A, B = tree.block(first + 1), plain.block(first + 1)
    assert _proj_dist(A, B) < 1e-10
    assert participation(A) < 0.5 * participation(B)


def test_localize_basis_spans_and_is_orthonormal():
    rng = np.random.default_rng(3)
    Q, _ = np.linalg.qr(rng.standard_normal((300, 40)))
    X = localize_basis(Q)
    assert np.max(np.abs(X.T @ X - np.eye(40))) < 1e-12
    assert _proj_dist(X, Q) < 1e-12
    assert np.array_equal(localize_basis(np.eye(5)), np.eye(5))
    assert localize_basis(np.zeros((7, 0))).shape == (7, 0)


# ------------------------------------------------------------------------------------
# kernel, options, persistence
# ------------------------------------------------------------------------------------
def test_apply_kernel_matches_dense(sphere642):
    _, _, tree = sphere642
    m, n = tree.n_levels, tree.n
    rng = np.random.default_rng(0)
    B = tree.basis()
    Y = rng.standard_normal((n, 3))
    alpha = 2.0
    w = np.arange(1, m + 1, dtype=float) ** alpha  # μ = 1/j^α -> kernel weight j^α
    K = B @ np.diag(w[tree.levels() - 1]) @ B.T
    assert np.max(np.abs(tree.apply_kernel(w, Y) - K @ Y)) < 1e-10 * np.max(np.abs(K @ Y))
    # a separate weight for V_m, zero (truncated) levels, a single vector
    w2 = rng.uniform(0.5, 2.0, m + 1)
    w2[:3] = 0.0
    col_w = np.r_[np.repeat(w2[:m], tree.level_dims()[:m]), np.full(tree.level_dims()[m], w2[m])]
    K2 = (B * col_w) @ B.T
    assert np.allclose(tree.apply_kernel(w2, Y), K2 @ Y, atol=1e-12, rtol=0)
    assert np.allclose(tree.apply_kernel(w2, Y[:, 0]), K2 @ Y[:, 0], atol=1e-12, rtol=0)
    H = np.array([0, 5, 17, 400])
    assert np.allclose(tree.kernel_columns(w2, H), K2[:, H], atol=1e-12, rtol=0)
    with pytest.raises(ValueError):
        tree.apply_kernel(np.ones(m + 2), Y)
    with pytest.raises(ValueError):
        tree.apply_kernel(w, Y[:-1])


def test_progress_and_max_levels(sphere642):
    T, _, full = sphere642
    calls = []
    tree = diffusion_wavelets(T, EPS, max_levels=4, progress=lambda j, d: calls.append((j, d)))
    assert tree.n_levels == 4
    dims = tree.level_dims()
    assert sum(dims) == tree.n
    assert dims[:4] == full.level_dims()[:4]
    assert calls == [(j, tree.n - sum(dims[:j])) for j in range(1, 5)]
    assert _proj_dist(tree.scaling(4), full.scaling(4)) < 1e-10
    zero = diffusion_wavelets(T, EPS, max_levels=0)
    assert zero.n_levels == 0 and zero.level_dims() == [tree.n]
    calls.clear()
    diffusion_wavelets(T, EPS, progress=lambda j, d: calls.append((j, d)))
    assert [c[0] for c in calls] == list(range(1, full.n_levels + 1)) and calls[-1][1] == 1


def test_to_dict_round_trip(tmp_path, sphere642):
    _, _, tree = sphere642
    path = tmp_path / "dw.npz"
    np.savez(path, **tree.to_dict())
    with np.load(path) as f:
        back = WaveletTree.from_dict(f)
    assert back.level_dims() == tree.level_dims()
    assert back.n_levels == tree.n_levels and back.precision == tree.precision
    assert back.localized == tree.localized
    assert np.array_equal(back.basis(), tree.basis())
    assert np.array_equal(back.levels(), tree.levels())
    assert np.array_equal(back.eigenvalues, tree.eigenvalues)
    w = np.linspace(1, 3, tree.n_levels)
    Y = np.ones((tree.n, 2))
    assert np.array_equal(back.apply_kernel(w, Y), tree.apply_kernel(w, Y))


def test_dense_input_and_validation():
    T = knn_operator(200)
    a = diffusion_wavelets(T, EPS)
    b = diffusion_wavelets(T.toarray(), EPS)
    assert a.level_dims() == b.level_dims()
    assert np.max(np.abs(a.basis() - b.basis())) < 1e-10
    Tn = T.toarray()
    Tn[0, 1] += 1e-3
    with pytest.raises(ValueError, match="symmetric"):
        diffusion_wavelets(Tn, EPS)
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        diffusion_wavelets(2.0 * T, EPS)
    with pytest.raises(ValueError):
        diffusion_wavelets(T, 0.0)
    with pytest.raises(ValueError):
        diffusion_wavelets(T, EPS, max_levels=-1)
    # a projector: one level, W_1 = its kernel, V_1 = its range
    P = np.diag([1.0, 1.0, 0.0, 0.0, 0.0])
    t = diffusion_wavelets(P, EPS)
    assert t.n_levels == 1 and t.level_dims() == [3, 2]


def test_agrees_with_vitali():
    """Same operator, same precision: vitali's Gram–Schmidt tree has the same number of
    levels, level dims within a few functions, and approximately the same subspaces."""
    vitali = pytest.importorskip("vitali")
    T = knn_operator(482)
    ours = diffusion_wavelets(T, EPS)
    theirs = vitali.diffusion_wavelets(T, levels=64, precision=EPS, stop_fcns=1)
    vd = theirs.scaling_dimensions()
    assert len(vd) == ours.n_levels
    od = [ours.n - sum(ours.level_dims()[:j]) for j in range(1, ours.n_levels + 1)]
    assert all(abs(a - b) <= max(2, 0.02 * a) for a, b in zip(od, vd)), (od, vd)
    for s in theirs.scaling():
        Phi = ours.scaling(s.level)
        X = np.asarray(s.ext_basis)
        captured = np.mean(np.sum((Phi.T @ X) ** 2, axis=0))
        assert captured > 0.97, (s.level, captured)  # measured >= 0.9727 (library kNN operator)
