"""The heat diffusion wavelets in physical time (arap_gle/kernels/heat.py, issue 21): the
sampling-independent default of ``WaveletKernel(mesh, "mesh")``."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
from scipy.spatial import cKDTree

from arap_gle import gle_solve, shapes
from arap_gle.kernels.heat import (HEAT_KAPPA, HEAT_LEVELS, heat_cutoffs, heat_operator,
                                   heat_resolution, heat_schedule, surface_time)
from arap_gle.kernels.wavelets import WaveletKernel


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("ARAP_GLE_CACHE", str(tmp_path / "cache"))


def _heat(mesh, **kw):
    return WaveletKernel(mesh, "mesh", progress=False, **kw)


# ----------------------------------------------------------------------- the schedule
def test_schedule_from_the_area_only():
    """t scales with the area (length²), m is fixed; the coarsest cutoff is κ / t_A."""
    for r in (1.0, 2.0):
        mesh = shapes.icosphere(3)
        mesh = type(mesh)(r * mesh.V, mesh.F)
        t, m = heat_schedule(mesh)
        tA = surface_time(mesh)
        assert abs(tA - r * r) < 0.02 * r * r  # a / 4π of a (polyhedral) sphere of radius r
        assert m == HEAT_LEVELS
        lam = heat_cutoffs(t, m, 1e-6)
        assert abs(lam[-1] * tA - HEAT_KAPPA) < 1e-12
        np.testing.assert_allclose(lam[:-1] / lam[1:], 2.0, rtol=1e-14)
    # the same surface, two samplings: the same t to the area's discretisation error
    t1, _ = heat_schedule(shapes.icosphere(4))
    t2, _ = heat_schedule(shapes.uv_sphere(37, 70))
    assert abs(t1 - t2) < 2e-3 * t1
    # time given: m is the number of doublings to the coarsest scale
    assert heat_schedule(shapes.icosphere(3), time=4 * t1)[1] == HEAT_LEVELS - 2


def test_levels_are_the_bands_of_the_heat_operator():
    """W_j: the heat operator at time 2^(j-1) t kills it to ε; V_j: it keeps it above ε
    (exp by scipy.linalg.expm, independent of the construction)."""
    mesh = shapes.icosphere(2)
    K = _heat(mesh, construction="dense")
    eps = K.precision
    s = 1.0 / np.sqrt(mesh.mass)
    S = (s[:, None] * mesh.A.toarray() * s[None, :])
    S = 0.5 * (S + S.T)
    Bfull = np.sqrt(mesh.mass)[:, None] * K.basis()       # M^1/2 E: orthonormal
    lv = K.level_of_columns()
    dims = K.tree.level_dims()
    off = np.concatenate([[0], np.cumsum(dims)])
    np.testing.assert_allclose(heat_operator(mesh, K.time), sla.expm(-K.time * S), atol=1e-12)
    # the levels finer than the resolved band are merged into j_r (heat.heat_resolution):
    # W_1 .. W_{j_r - 1} empty, W_{j_r} every frequency >= Λ_{j_r}
    cut = heat_cutoffs(K.time, K.n_levels, eps)
    jr = 1 + int(np.sum(cut > heat_resolution(mesh)))
    assert 1 < jr < K.n_levels
    assert all(d == 0 for d in dims[:jr - 1]) and dims[jr - 1] > 0
    lam = np.linalg.eigvalsh(S)
    assert dims[jr - 1] == int(np.sum(lam >= cut[jr - 1]))
    for j in range(jr, K.n_levels + 1):
        H = sla.expm(-K.time * 2.0 ** (j - 1) * S)
        W = Bfull[:, off[j - 1]:off[j]]
        V = Bfull[:, off[j]:]
        if W.shape[1]:
            assert np.linalg.eigvalsh(W.T @ H @ W).max() <= eps * (1 + 1e-6)
        assert np.linalg.eigvalsh(V.T @ H @ V).min() > eps * (1 - 1e-6)
    assert lv.max() == K.n_levels


# --------------------------------------------------------------- sampling independence
def test_level_dims_agree_on_two_samplings_of_the_sphere():
    """icosphere 4 (2562 vertices) and a lon-lat sphere (2522): dim V_j equal on every level
    with dim V_j <= n/10 (the resolved band), within 10% where dim V_j <= n/4. (The linear
    operator I − τS: its levels differ by about four, NOTES.md §6.)"""
    a, b = shapes.icosphere(4), shapes.uv_sphere(37, 70)
    Ka, Kb = _heat(a, construction="dense"), _heat(b, construction="dense")
    assert Ka.n_levels == Kb.n_levels == HEAT_LEVELS
    va, vb = Ka.tree.scaling_dims(), Kb.tree.scaling_dims()
    n = min(a.n, b.n)
    checked = 0
    for j in range(1, HEAT_LEVELS + 1):
        if max(va[j], vb[j]) <= n / 10:
            assert va[j] == vb[j], (j, va, vb)
            checked += 1
        elif max(va[j], vb[j]) <= n / 4:
            assert abs(va[j] - vb[j]) <= 0.1 * max(va[j], vb[j]), (j, va, vb)
    assert checked >= 8
    assert va[HEAT_LEVELS] == vb[HEAT_LEVELS] == 1        # V_m: the constants


# ------------------------------------------------------------------ orthonormality
def test_mass_orthonormal_dense():
    for mesh in (shapes.icosphere(3), shapes.uv_sphere(21, 32)):
        E = _heat(mesh, construction="dense").basis()
        G = E.T @ (mesh.mass[:, None] * E)
        assert np.abs(G - np.eye(mesh.n)).max() < 1e-8


def test_sparse_equals_dense_and_is_mass_orthonormal():
    mesh = shapes.icosphere(3)
    Kd = _heat(mesh, construction="dense")
    Ks = _heat(mesh, construction="sparse")
    assert Ks.tree.level_dims() == Kd.tree.level_dims()
    # the exact (deflated) eigenfunctions of the sparse tree, mapped back by M^-1/2
    X = np.hstack([Ks.tree.X_top, Ks.tree.X_bot])
    E = X / np.sqrt(mesh.mass)[:, None]
    assert np.abs(E.T @ (mesh.mass[:, None] * E) - np.eye(X.shape[1])).max() < 1e-6
    H = np.array([0, 17, 300, 641])
    for alpha in (2.0, 4.0):
        Cd = Kd.with_penalty(("alpha", alpha)).columns(H)
        Cs = Ks.with_penalty(("alpha", alpha)).columns(H)
        assert np.max(np.abs(Cd - Cs)) < 1e-2 * np.max(np.abs(Cd))
    # the sparse tree's own (dense, small n) basis: M-orthonormal too
    Eb = Ks.basis()
    assert np.abs(Eb.T @ (mesh.mass[:, None] * Eb) - np.eye(mesh.n)).max() < 1e-6


def test_sparse_tree_round_trips_explicit_thresholds():
    from solvers.diffusion_wavelets_sparse import SparseWaveletTree
    mesh = shapes.icosphere(2)
    t = _heat(mesh, construction="sparse").tree
    u = SparseWaveletTree.from_dict(t.to_dict())
    assert u.explicit and u.level_dims() == t.level_dims()
    np.testing.assert_array_equal(u.thresholds, t.thresholds)


# ------------------------------------------------------------------------- refusals
def test_refusals():
    mesh = shapes.icosphere(2)
    with pytest.raises(ValueError, match="coarser than the surface"):
        _heat(mesh, levels=30, time=heat_schedule(mesh)[0])
    with pytest.raises(ValueError, match="coarser than the surface"):
        _heat(mesh, time=100.0)               # one level, and it keeps only the constants
    with pytest.raises(ValueError, match="finer than this mesh"):
        _heat(mesh, time=1e-12, levels=2)
    with pytest.raises(ValueError, match="positive"):
        _heat(mesh, time=-1.0)
    with pytest.raises(ValueError, match="mesh-linear"):
        _heat(mesh, tau=0.1)
    with pytest.raises(ValueError, match="diffusion time"):
        WaveletKernel(mesh, "pointcloud", time=1.0, progress=False)
    # levels only: t follows, the coarsest scale stays put; honoured
    K = _heat(mesh, levels=6)
    assert K.n_levels == 6 and K.tree.scaling_dims()[-1] == 1


# ------------------------------------------------------------------------ refinement
def test_refinement_displacement_converges():
    """The same physical edit (handles by position: north pole up 0.3, south pole fixed,
    α = 16) on icospheres 2..5: the displacement at the 162 vertices of icosphere 2 (kept by
    every subdivision) converges to the finest mesh's monotonically."""
    fields = []
    meshes = [shapes.icosphere(k) for k in (2, 3, 4, 5)]
    probe = meshes[0].V
    for mesh in meshes:
        H = np.array([np.argmax(mesh.V[:, 2]), np.argmin(mesh.V[:, 2])])
        D = np.array([[0.0, 0.0, 0.3], [0.0, 0.0, 0.0]])
        K = _heat(mesh, penalty=("alpha", 16.0))
        U = gle_solve(K, H, D, gamma=0.0)
        d, idx = cKDTree(mesh.V).query(probe)
        assert d.max() < 1e-9
        fields.append(U[idx])
    err = [float(np.abs(f - fields[-1]).max()) for f in fields[:-1]]
    assert all(e1 < e0 for e0, e1 in zip(err, err[1:])), err
    assert err[-1] < 0.25 * err[0], err
    # the north-biased icosphere 4 (a one-vertex handle in its finest patch): with the
    # per-vertex resolved band as close as icosphere 4 (0.0018 against 0.0047; the global
    # band's merge gave 0.12)
    from arap_gle.study import figures
    nb = figures._north_biased(shapes.icosphere(4))
    H = np.array([np.argmax(nb.V[:, 2]), np.argmin(nb.V[:, 2])])
    K = _heat(nb, penalty=("alpha", 16.0))
    assert K.resolved is not None and K.resolved[H[0]] < K.resolved[H[1]]
    U = nb.V + gle_solve(K, H, np.array([[0.0, 0.0, 0.3], [0.0, 0.0, 0.0]]), gamma=0.0)
    f = figures._sample_field(nb, U, probe)
    assert float(np.abs(f - fields[-1]).max()) < err[-1]


def _per_vertex_reference(mesh, alpha, H):
    """``K[:, H]`` of the per-vertex resolved band from ``eigh`` (heat.py's formula: a mode
    of level j weighs √(w_{max(j, j_r(x))} w_{max(j, j_r(y))}) between x and y)."""
    from arap_gle.kernels.heat import local_resolution, resolved_levels
    s = 1.0 / np.sqrt(mesh.mass)
    S = s[:, None] * mesh.A.toarray() * s[None, :]
    lam, Q = np.linalg.eigh(0.5 * (S + S.T))
    t, m = heat_schedule(mesh)
    cut = heat_cutoffs(t, m, 1e-6)
    lev = np.minimum(1 + np.sum(cut[None, :] > lam[:, None], axis=1), m)
    jr = resolved_levels(cut, local_resolution(mesh))
    c = np.maximum(lev[None, :], jr[:, None]).astype(float) ** (alpha / 2)
    E = c * (s[:, None] * Q)
    return E @ E[H].T, jr


def test_per_vertex_resolved_band_is_the_formula():
    """On a non-uniform mesh (the north-biased icosphere 3) the kernel is heat.py's
    per-vertex formula (from eigh) in every product, the sparse tree's within its usual
    accuracy; on an icosphere one level everywhere (the plain merge)."""
    from arap_gle.study import figures
    assert _heat(shapes.icosphere(3), construction="dense").resolved is None
    m = figures._north_biased(shapes.icosphere(3))
    K = _heat(m, construction="dense", penalty=("alpha", 16.0))
    H = np.array([int(np.argmax(m.V[:, 2])), 7, int(np.argmin(m.V[:, 2]))])
    ref, jr = _per_vertex_reference(m, 16.0, H)
    assert np.array_equal(K.resolved, jr) and jr.min() < jr.max()
    # the tree merges below the finest local band only
    dims = K.tree.level_dims()
    assert all(d == 0 for d in dims[:jr.min() - 1]) and dims[jr.min() - 1] > 0
    top = np.abs(ref).max()
    assert np.abs(K.columns(H) - ref).max() < 1e-10 * top
    assert np.abs(K.block(H) - ref[H]).max() < 1e-10 * top
    a = np.random.default_rng(0).standard_normal((3, 2))
    assert np.abs(K.apply(H, a) - ref @ a).max() < 1e-10 * np.abs(ref @ a).max()
    B = K.block_factor(H)
    assert np.abs(B @ B.T - ref[H]).max() < 1e-10 * top
    Y = np.zeros((m.n, 3))
    Y[H, np.arange(3)] = 1.0
    assert np.abs(K.apply_full(Y) - ref).max() < 1e-10 * top
    Ks = _heat(m, construction="sparse", penalty=("alpha", 16.0))
    assert Ks.tree.level_dims() == dims
    assert np.abs(Ks.columns(H) - ref).max() < 5e-3 * top


# ------------------------------------------------------ the resampled point cloud (step 2)
def test_resampled_point_cloud_kernel():
    from arap_gle.kernels.resampled import ResampledWaveletKernel, interpolation_matrix
    mesh = shapes.icosphere(2)
    K = ResampledWaveletKernel(mesh, 12, ("alpha", 4.0), samples=400)
    s = K.points.shape[0]
    assert 300 <= s <= 400
    # samples on the (polyhedral) sphere, rows of P sum to one
    assert np.abs(np.linalg.norm(K.points, axis=1) - 1).max() < 0.05
    np.testing.assert_allclose(np.asarray(K.P.sum(axis=1)).ravel(), 1.0, atol=1e-14)
    # K = P K_s Pᵀ, with K_s from the tree's own basis
    B = K.tree.basis()
    w = np.repeat(K.weights, K.tree.level_dims())
    Kfull = K.P @ ((B * w) @ B.T) @ K.P.T.toarray()
    H = np.array([0, 7, 100])
    np.testing.assert_allclose(K.columns(H), Kfull[:, H], atol=1e-10 * np.abs(Kfull).max())
    np.testing.assert_allclose(K.block(H), Kfull[np.ix_(H, H)], atol=1e-10 * np.abs(Kfull).max())
    # the same samples with other penalties; a handle edit meets its handles
    K2 = K.with_penalty(("alpha", 0.0))
    assert K2.points is K.points
    D = np.array([[0, 0, 0.2], [0, 0, 0], [0.1, 0, 0]])
    U = gle_solve(K, H, D)
    np.testing.assert_allclose(U[H], D, atol=1e-10)
    assert np.allclose(interpolation_matrix(K.points[:5], K.points, 3).toarray()[:, :5], np.eye(5))


# ------------------------------------------------------------- figure scale / refinement
def test_scale_edits_spread_less_with_wavelets():
    from arap_gle.study import figures
    edits = figures.scale_edits(3, progress=False)
    table = figures.scale_measurements(edits, print_table=False)
    assert "n = 642" in table
    spread = {stem: figures._spread(s.mesh, U, s.solver_handles(), radii=figures.SCALE_RADII)
              for stem, _, s, U, _ in edits}
    assert spread["butterfly_wavelets"]["beyond_90"] < 0.1 * spread["butterfly_global"]["beyond_90"]
    assert spread["butterfly_roi"]["beyond_90"] == 0.0


def test_figure_cli_refuses_bad_subdivisions(capsys):
    import argparse
    from arap_gle.cli import figure
    p = figure.add_arguments(argparse.ArgumentParser())
    with pytest.raises(SystemExit) as e:
        p.parse_args(["scale", "--subdivisions", "12"])
    assert e.value.code == 2 and "--subdivisions" in capsys.readouterr().err
    assert p.parse_args(["scale", "--subdivisions", "4"]).subdivisions == 4


def test_north_biased_sphere_is_the_same_surface():
    from arap_gle.study import figures
    m = figures._north_biased(shapes.icosphere(3))
    assert np.abs(np.linalg.norm(m.V, axis=1) - 1).max() < 1e-12
    north = m.mass[m.V[:, 2] > 0.5].size / max(1, m.mass[m.V[:, 2] < -0.5].size)
    assert north > 1.5   # denser in the north


def test_random_remeshed_sphere_converges_with_the_icospheres():
    """Step 3's randomly remeshed sphere (dart throwing, denser in the south, deterministic):
    the same physical edit there is closer to icosphere 4's (about as many vertices) than
    icosphere 3's is (dense constructions only: seconds)."""
    from arap_gle.study import figures
    m = figures._random_remeshed(2500)
    assert np.array_equal(m.V, figures._random_remeshed(2500).V)
    assert m.n == 2500 and np.abs(np.linalg.norm(m.V, axis=1) - 1).max() < 1e-12
    assert (m.V[:, 2] < -0.5).sum() > 1.8 * (m.V[:, 2] > 0.5).sum()     # non-uniform
    probe = shapes.icosphere(2).V
    fields = {}
    for name, mesh in (("random", m), ("ico3", shapes.icosphere(3)), ("ico4", shapes.icosphere(4))):
        H = np.array([np.argmax(mesh.V[:, 2]), np.argmin(mesh.V[:, 2])])
        C = mesh.V[H] + np.array([[0.0, 0.0, 0.3], [0.0, 0.0, 0.0]])
        U = gle_solve(_heat(mesh, penalty=("alpha", 16.0)), H, C - mesh.V[H], gamma=0.0) + mesh.V
        fields[name] = figures._sample_field(mesh, U, probe)
    err = {k: float(np.abs(fields[k] - fields["ico4"]).max()) for k in ("random", "ico3")}
    assert err["random"] < err["ico3"], err


def test_a_uniform_open_mesh_has_one_resolved_band():
    """The per-vertex band reads the area per vertex: a boundary vertex's Voronoi cell is part
    of a disc (half on a straight edge, a quarter at a square corner), scaled to the whole one,
    so a uniform open mesh keeps the global band everywhere (session 9's review: 12 boundary
    vertices of a regular rectangle got finer levels) and a closed mesh is as before."""
    import scipy.sparse as sp

    from arap_gle.kernels.heat import HEAT_RESOLVED, heat_resolution, local_resolution, surface_time
    from arap_gle.mesh.planar import rectangle

    m = rectangle((4.0, 1.0), (32, 8), jitter=0.0)
    assert np.array_equal(local_resolution(m), np.full(m.n, heat_resolution(m)))
    ico = shapes.icosphere(3)
    mass = np.asarray(ico.mass)
    adj = (ico.A != 0).astype(float) + sp.eye(ico.n)
    adj.data[:] = 1.0
    ring = (adj @ mass) / np.asarray(adj.sum(axis=1)).ravel()
    want = np.maximum(heat_resolution(ico), HEAT_RESOLVED * mass.sum() / (ring * surface_time(ico)))
    assert np.allclose(local_resolution(ico), want, rtol=1e-13, atol=0)


def test_a_tet_meshs_boundary_cells_are_scaled_to_the_whole_solid_angle():
    """Tets too: a boundary vertex's volume mass covers Ω / 4π of an interior one's ball
    (half on a flat face), scaled back by 4π / Ω, so a uniform tet grid's boundary does not
    look 2–8× finer than its inside (before: 392 of 729 vertices got a finer band, up to
    2.8× the global one)."""
    from arap_gle.kernels.heat import _cell_areas, _solid_angles, heat_resolution, local_resolution
    from arap_gle.mesh.tetmesh import tet_grid

    m = tet_grid(8, 2.0)
    omega = _solid_angles(m.V, m.T)
    on = np.sum(np.isclose(m.V, 0.0) | np.isclose(m.V, 2.0), axis=1)   # 0 inside … 3 corner
    for c, want in enumerate([4.0, 2.0, 1.0, 0.5]):
        assert np.allclose(omega[on == c], want * np.pi, rtol=0, atol=1e-12)
    cells, inner = _cell_areas(m), np.asarray(m.mass)[on == 0].mean()
    assert np.allclose(cells[on == 0], np.asarray(m.mass)[on == 0], rtol=0, atol=0)
    assert np.allclose(cells[on == 1], inner, rtol=1e-12)
    for c in (2, 3):   # Kuhn's split is not symmetric at edges and corners: on average
        assert abs(cells[on == c].mean() / inner - 1.0) <= 1e-12
    assert local_resolution(m).max() <= 1.2 * heat_resolution(m)
