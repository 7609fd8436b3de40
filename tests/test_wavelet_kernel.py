"""The diffusion wavelet GLE kernel (arap_gle/wavelets.py; paper §6–7, NOTES.md §6)."""
from __future__ import annotations

import numpy as np
import pytest

import arap_gle
from arap_gle import Mesh, gle_solve, shapes
from arap_gle.kernels.diffusion import default_tau, mesh_operator, pointcloud_operator
from arap_gle.kernels.wavelets import WaveletKernel, level_weights


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("ARAP_GLE_CACHE", str(tmp_path / "cache"))


def _fresh(mesh):
    """The same mesh as a new object: empty in-memory cache, same content hash."""
    return Mesh(mesh.V.copy(), mesh.F.copy(), name=mesh.name)


def _poles(mesh):
    return np.array([mesh.V[:, 2].argmin(), mesh.V[:, 2].argmax()])


@pytest.fixture(scope="module")
def small():
    return shapes.icosphere(2)  # 162 vertices


# --------------------------------------------------------------------------- operators
@pytest.mark.parametrize("which", ["pointcloud", "mesh"])
def test_operators_symmetric_with_spectrum_in_unit_interval(which):
    for mesh in (shapes.icosphere(2), shapes.uv_sphere(9, 12)):
        T = pointcloud_operator(mesh.V) if which == "pointcloud" else mesh_operator(mesh)
        A = T.toarray()
        assert np.abs(A - A.T).max() < 1e-14
        ev = np.linalg.eigvalsh(A)
        assert ev[0] >= -1e-12 and ev[-1] <= 1 + 1e-12
        assert abs(ev[-1] - 1) < 1e-10  # the constants (scaled by M^1/2 for the mesh)
        if which == "mesh":
            assert ev[0] < 1e-6  # tau = 1/lambda_max uses the whole interval


def test_mesh_operator_rejects_too_large_tau(small):
    with pytest.raises(ValueError, match="tau"):
        mesh_operator(small, tau=2 * default_tau(small))


def test_level_weights():
    assert level_weights(3, ("alpha", 2)).tolist() == [1, 4, 9, 9]
    assert level_weights(3, ("beta", 2)).tolist() == [2, 4, 8, 8]
    assert level_weights(2, ("alpha", 0)).tolist() == [1, 1, 1]
    for bad in [("alpha", -1), ("beta", 1.0), ("gamma", 2), "alpha", ("alpha",)]:
        with pytest.raises(ValueError):
            level_weights(3, bad)


# ------------------------------------------------------------------------------ kernel
@pytest.mark.parametrize("operator", ["pointcloud", "mesh"])
@pytest.mark.parametrize("penalty", [("alpha", 4.0), ("beta", 2.0)])
def test_kernel_products_equal_the_dense_kernel(small, operator, penalty):
    K = WaveletKernel(small, operator, levels=12, penalty=penalty, progress=False)
    E, mu = K.basis(), K.mu
    dense = E @ np.diag(1.0 / mu) @ E.T
    # μ follows the levels: 1/j^α or 1/β^j, V_m with level m
    j = K.level_of_columns().astype(float)
    np.testing.assert_allclose(mu, 1 / j**penalty[1] if penalty[0] == "alpha" else penalty[1] ** -j)
    H = np.array([3, 0, 77, 161, 40])
    scale = np.abs(dense).max()
    assert np.abs(K.columns(H) - dense[:, H]).max() < 1e-12 * scale
    assert np.abs(K.block(H) - dense[np.ix_(H, H)]).max() < 1e-12 * scale
    a = np.random.default_rng(0).normal(size=(H.size, 3))
    assert np.abs(K.apply(H, a) - dense[:, H] @ a).max() < 1e-11 * scale
    Y = np.random.default_rng(1).normal(size=(small.n, 2))
    assert np.abs(K.apply_full(Y) - dense @ Y).max() < 1e-11 * scale * small.n
    assert K.null_space.shape == (small.n, 0)


def test_mesh_basis_is_mass_orthonormal_and_pointcloud_euclidean(small):
    E = WaveletKernel(small, "mesh", levels=12, progress=False).basis()
    assert np.abs(E.T @ (small.mass[:, None] * E) - np.eye(small.n)).max() < 1e-10
    B = WaveletKernel(small, "pointcloud", levels=12, progress=False).basis()
    assert np.abs(B.T @ B - np.eye(small.n)).max() < 1e-10


def test_alpha_zero_is_the_identity_and_moves_only_the_handles(small):
    K = WaveletKernel(small, "pointcloud", levels=12, penalty=("alpha", 0), progress=False)
    H = _poles(small)
    assert np.abs(K.columns(np.arange(small.n)) - np.eye(small.n)).max() < 1e-12
    D = np.array([[0, 0, 0], [0, 0, 1.0]])
    f = gle_solve(K, H, D)
    assert np.abs(f[H] - D).max() < 1e-12
    rest = np.setdiff1d(np.arange(small.n), H)
    assert np.abs(f[rest]).max() < 1e-12
    # the mesh operator's alpha = 0 kernel is M^-1 (E Eᵀ with E = M^-1/2 B)
    Km = WaveletKernel(small, "mesh", levels=12, penalty=("alpha", 0), progress=False)
    np.testing.assert_allclose(Km.block(np.arange(small.n)), np.diag(1 / small.mass),
                               atol=1e-10 / small.mass.min())
    assert np.abs(gle_solve(Km, H, D)[rest]).max() < 1e-10


def test_with_penalty_shares_the_tree(small, monkeypatch):
    K = WaveletKernel(small, "mesh", levels=12, penalty=("alpha", 4), progress=False)
    import solvers.diffusion_wavelets as dw
    monkeypatch.setattr(dw, "diffusion_wavelets", lambda *a, **k: pytest.fail("rebuilt the tree"))
    K2 = K.with_penalty(("beta", 3.0))
    assert K2.tree is K.tree and K2.penalty == ("beta", 3.0)
    assert K2.weights[0] == 3.0


def test_bad_arguments(small):
    with pytest.raises(ValueError, match="operator"):
        WaveletKernel(small, "heat", progress=False)
    with pytest.raises(ValueError, match="levels"):
        WaveletKernel(small, "mesh", levels=0, progress=False)
    with pytest.raises(ValueError, match="alpha"):
        WaveletKernel(small, "mesh", penalty=("alpha", -2), progress=False)


# ------------------------------------------------------------------------- disk cache
def test_second_construction_loads_from_disk(small, monkeypatch, capsys):
    import solvers.diffusion_wavelets as dw

    calls = []
    real = dw.diffusion_wavelets

    def counting(*a, **k):
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(dw, "diffusion_wavelets", counting)
    monkeypatch.setenv("ARAP_GLE_PROGRESS", "always")  # progress goes to a TTY only, else
    K1 = WaveletKernel(_fresh(small), "pointcloud", levels=12, progress=True)
    assert len(calls) == 1
    assert "building" in capsys.readouterr().err
    K2 = WaveletKernel(_fresh(small), "pointcloud", levels=12, penalty=("beta", 2), progress=True)
    assert len(calls) == 1  # a fresh mesh object: not the in-memory cache, the disk
    assert "loaded from the disk cache" in capsys.readouterr().err
    np.testing.assert_array_equal(K1.tree.basis(), K2.tree.basis())
    # other parameters are other trees
    WaveletKernel(_fresh(small), "pointcloud", levels=5, progress=False)
    WaveletKernel(_fresh(small), "mesh", levels=12, progress=False)
    assert len(calls) == 3


# --------------------------------------------------------------------- the paper's Fig. 1
def test_fig1_area_fraction_grows_with_alpha():
    from arap_gle.study.figures import fig1_area_fractions

    alphas = (0, 2, 8, 16)
    fr = fig1_area_fractions(alphas=alphas, progress=False)
    for op in ("pointcloud", "mesh"):
        vals = [fr[(op, a)] for a in alphas]
        assert all(b >= a for a, b in zip(vals, vals[1:])), (op, vals)
        assert vals[0] < 0.01 and vals[-1] > 0.5  # spike at α = 0, global at α = 16
        assert vals[-1] < fr[("laplacian", None)]  # Laplacian editing moves (almost) everything


# ------------------------------------------------------------------ in the editing stack
def test_in_gle_solve_and_the_editor(small):
    H = _poles(small)
    D = np.array([[0, 0, 0], [0, 0, 0.5]])
    for op in ("pointcloud", "mesh"):
        K = WaveletKernel(small, op, levels=12, penalty=("alpha", 4), progress=False)
        f = gle_solve(K, H, D)
        assert np.all(np.isfinite(f)) and np.abs(f[H] - D).max() < 1e-10
        res = arap_gle.Editor(small, K).solve(H, small.V[H] + D, iterations=5)
        assert np.all(np.isfinite(res.U)) and len(res.energies) == res.iterations >= 1
        assert np.all(np.isfinite(res.energies))
        assert res.handle_residual < 1e-8


def test_through_make_solver(small):
    from arap_gle.methods.registry import make_solver

    H = _poles(small)
    C = small.V[H] + [[0, 0, 0], [0, 0, 0.5]]
    s = make_solver(small, {"name": "gle", "kernel": {"type": "wavelets", "levels": 12,
                                                      "penalty": ["alpha", 4]}})
    r = s.solve(H, C)
    assert np.all(np.isfinite(r.U)) and r.handle_residual < 1e-10
    K = WaveletKernel(small, "mesh", levels=12, penalty=("alpha", 4), progress=False)
    np.testing.assert_allclose(r.U, small.V + gle_solve(K, H, C - small.V[H]), atol=1e-12)
    s2 = make_solver(small, {"name": "arap-gle", "iterations": 3,
                             "kernel": {"type": "wavelets", "operator": "pointcloud",
                                        "penalty": ["beta", 2]}})
    r2 = s2.solve(H, C)
    assert np.all(np.isfinite(r2.U)) and np.all(np.isfinite(r2.energies))
