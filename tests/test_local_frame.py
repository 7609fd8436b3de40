"""The localised heat frame (arap_gle/kernels/localized.py, issue 21 step 4): functions of
the heat levels around the handles, for the subspace step at any size."""
from __future__ import annotations

import doctest
import math

import numpy as np
import pytest

import arap_gle
from arap_gle import Editor, SpectralKernel, shapes
from arap_gle.kernels import localized
from arap_gle.kernels.heat import heat_operator
from arap_gle.kernels.localized import (SUPPORT_TOL, LocalHeatFrame, LocalWaveletKernel,
                                        apply_heat, heat_series)


@pytest.fixture(scope="module")
def sphere10k():
    return shapes.icosphere(5)          # 10,242 vertices


def _bump(mesh, rho=0.2, south=0.05):
    geo = np.arccos(np.clip(mesh.V[:, 2] / np.linalg.norm(mesh.V, axis=1), -1, 1))
    bump = np.flatnonzero(geo <= rho)
    pole = np.flatnonzero(np.pi - geo <= south)
    H = np.concatenate([bump, pole])
    C = mesh.V[H].copy()
    C[:bump.size, 2] += 0.2
    return geo, bump, H, C


def test_doctests():
    res = doctest.testmod(localized, optionflags=doctest.ELLIPSIS)
    assert res.attempted > 0 and res.failed == 0


def test_heat_series_is_the_matrix_exponential():
    """exp(−sS) Y by the closed-form Chebyshev series equals the dense eigendecomposition's."""
    mesh = shapes.icosphere(2)
    fr = LocalHeatFrame(mesh)
    L = float(np.abs(fr.S).sum(axis=1).max())
    Y = np.eye(mesh.n)[:, [0, 7, 40]]
    for s in (1e-3, 0.05, 0.8):
        H = heat_operator(mesh, s)          # exp(−s S), S = M^{-1/2} A M^{-1/2}
        np.testing.assert_allclose(apply_heat(fr.S, Y, s, L), H @ Y, atol=1e-12)
    # the degree grows like sqrt(sL ln(1/tol)) (module docstring)
    for sL in (1e2, 1e4, 1e6):
        assert heat_series(sL / 1e4, 1e4).size <= math.sqrt(sL * math.log(1e13)) + 40


def test_frame_at_10k_norms_bounds_and_supports(sphere10k):
    mesh = sphere10k
    geo, bump, H, _ = _bump(mesh)
    fb = LocalHeatFrame(mesh)
    fr = fb.frame(H)
    # every function M-normalised
    G = fr.gram()
    np.testing.assert_allclose(np.diag(G), 1.0, atol=1e-12)
    # the Riesz (frame) bounds: independent, and not far from orthonormal
    a, b = fr.frame_bounds()
    assert 1e-4 < a <= 1.0 <= b < 20.0, (a, b)
    # supports as documented: |M^{1/2} φ| >= SUPPORT_TOL max|M^{1/2} φ| on the support, 0
    # elsewhere, within sqrt(4 s ln(1/tol)) + 2h of the centre
    for k in range(fr.r):
        f = np.sqrt(mesh.mass) * fr.Phi[:, k]
        nz = np.flatnonzero(f)
        assert nz.size == fr.support[k]
        assert np.abs(f[nz]).min() >= SUPPORT_TOL * np.abs(f).max() * (1 - 1e-12)
        s = fr.scales[fr.level[k] - 1]
        assert fr.radius[k] <= math.sqrt(4 * s * math.log(1 / SUPPORT_TOL)) + 2 * fb.h + 1e-12
    # levels: the finest resolved one up to reach × the bump's radius (one level for the pole)
    table = fr.table()
    lv = [row["level"] for row in table]
    rad = float(np.linalg.norm(mesh.V[bump] - mesh.V[bump].mean(axis=0), axis=1).max())
    assert lv == list(fb.group_levels(rad)) and lv[0] == fb.finest
    assert fb.lengths[lv[-1] - 1] <= fb.reach * rad < fb.lengths[lv[-1]]
    assert fb.lengths[fb.finest - 1] >= fb.h > fb.lengths[fb.finest - 2]
    # the bump's functions: centres within rad + ℓ_j of the bump's centroid, so supports within
    # rad + ℓ_j + R_j (R_j = sqrt(4 s_j ln(1/tol)) + 2h)
    c = mesh.V[bump].mean(axis=0)
    for k in np.flatnonzero(geo[fr.centre] < 1.0):
        j = fr.level[k]
        ell, s = fb.lengths[j - 1], fr.scales[j - 1]
        assert np.linalg.norm(mesh.V[fr.centre[k]] - c) <= rad + ell
        out = np.linalg.norm(mesh.V[np.flatnonzero(fr.Phi[:, k])] - c, axis=1).max()
        assert out <= rad + ell + math.sqrt(4 * s * math.log(1 / SUPPORT_TOL)) + 2 * fb.h


def test_frame_functions_are_truncated_heat_kernels():
    """On a small mesh a frame function is the dense heat kernel at its centre, truncated."""
    mesh = shapes.icosphere(3)
    fb = LocalHeatFrame(mesh)
    fr = fb.frame([0, 1])
    s = 1.0 / np.sqrt(mesh.mass)
    for k in range(fr.r):
        t = fr.scales[fr.level[k] - 1]
        z = heat_operator(mesh, t)[:, fr.centre[k]]
        z = np.where(np.abs(z) >= SUPPORT_TOL * np.abs(z).max(), z, 0.0)
        np.testing.assert_allclose(fr.Phi[:, k], s * z / np.linalg.norm(z), atol=1e-9)


def test_subspace_step_with_the_frame_at_10k(sphere10k):
    """Monotone, handles met to 1e-10, and the edit local (the eigenbasis spreads it)."""
    mesh = sphere10k
    geo, bump, H, C = _bump(mesh)
    K = LocalWaveletKernel(mesh)
    ed = Editor(mesh, K, step="subspace", handle_functions=(), lifted=0)
    res = ed.solve(H, C, iterations=30)
    e = np.asarray(res.energies)
    assert res.handle_residual < 1e-10
    assert np.all(np.diff(e) <= 1e-12 * abs(e[0]))
    d = np.linalg.norm(res.U - mesh.V, axis=1)
    assert d[geo > 3 * 0.2].max() <= 0.01 * 0.2
    ref = Editor(mesh, SpectralKernel(mesh, K.frame(H).r, "gradient"), step="subspace")
    dr = np.linalg.norm(ref.solve(H, C, iterations=30).U - mesh.V, axis=1)
    assert dr[geo > 3 * 0.2].max() > 0.3 * 0.2


def test_point_handles_are_met(sphere10k):
    """Two single-vertex handles (not regions): the finest level has a centre at each."""
    mesh = sphere10k
    H = np.array([int(np.argmax(mesh.V[:, 2])), int(np.argmin(mesh.V[:, 2]))])
    C = mesh.V[H] + [[0, 0, 0.05], [0, 0, 0]]
    ed = Editor(mesh, LocalWaveletKernel(mesh), step="subspace", handle_functions=(), lifted=0)
    res = ed.solve(H, C, iterations=10)
    assert res.handle_residual < 1e-10
    e = np.asarray(res.energies)
    assert np.all(np.diff(e) <= 1e-12 * abs(e[0]))


def test_kernel_columns_are_the_frames():
    mesh = shapes.icosphere(3)
    K = LocalWaveletKernel(mesh, penalty=("alpha", 2.0))
    H = [0, 3]
    fr = K.frame(H)
    Kc = fr.Phi @ (fr.level[:, None] ** 2.0 * fr.Phi[H].T)
    np.testing.assert_allclose(K.columns(H), Kc)
    np.testing.assert_allclose(K.apply(H, np.ones(2)), Kc @ np.ones(2))
    np.testing.assert_allclose(K.block(H), Kc[H])
    assert K.basis_functions().shape == (mesh.n, 0) and K.has_local_basis


def test_refusals():
    mesh = shapes.icosphere(3)
    with pytest.raises(ValueError, match="max_level"):
        LocalHeatFrame(mesh, max_level=99)
    with pytest.raises(ValueError, match="finer than the finest level"):
        LocalHeatFrame(mesh, max_level=1)
    with pytest.raises(ValueError, match="no level is resolved"):
        LocalHeatFrame(mesh, time=1e-9, levels=2)
    with pytest.raises(ValueError, match="spacing"):
        LocalHeatFrame(mesh, spacing=0)
    with pytest.raises(ValueError, match="outside"):
        LocalHeatFrame(mesh).frame([mesh.n])
    with pytest.raises(ValueError, match="penalty"):
        LocalWaveletKernel(mesh, penalty=("gamma", 1))


def test_scale_subspace_rows():
    """``figure scale``'s cap-bump rows: the frame's edit stays within 3ρ, the eigenbasis'
    does not; both meet the handles."""
    from arap_gle.study import figures

    res = figures.scale_subspace_edits(4, progress=False)
    rows = [r for _, _, r in res[2]]
    assert rows[0]["beyond_3"] <= 0.01 < 0.3 < rows[1]["beyond_3"]
    assert all(r["residual"] < 1e-10 and r["monotone"] for r in rows)
    table = figures.scale_subspace_measurements(res, print_table=False)
    assert "localised heat frame" in table and "global eigenbasis" in table


def test_bench_local_row():
    from arap_gle.bench.wavelets import bench_local_one

    row = bench_local_one(2000, repeats=1)
    assert row["operator"] == "local frame" and row["functions"] > 0
    assert 0 < row["frame_bounds"][0] <= 1 <= row["frame_bounds"][1]
    assert row["peak_rss_mb"] >= row["rss_before_mb"] > 0


def test_editor_and_scene_kernel_defaults_for_a_local_basis():
    """The frame comes with the handles: not asked for, the editor adds no global lifted or
    handle functions (they would spread the edit); asked for, they are honoured; a scene
    names the kernel as ``local-wavelets`` and it takes no ROI."""
    import arap_gle as ag
    from arap_gle.methods.registry import make_solver

    m = ag.shapes.icosphere(3)
    ed = ag.Editor(m, ag.LocalWaveletKernel(m))
    assert ed.step == "subspace"
    assert ed.subspace.lifted == 0 and ed.subspace.handle_functions == ()
    ed = ag.Editor(m, ag.LocalWaveletKernel(m), lifted=5, handle_functions=("columns",))
    # lifted functions are products of the global basis, which a local kernel has none of
    assert ed.subspace.lifted == 0 and ed.subspace.handle_functions == ("columns",)
    ed = ag.Editor(m, ag.SpectralKernel(m, 40, "gradient"))
    assert ed.subspace.lifted == 30 and ed.subspace.handle_functions == ("columns", "skinning")
    s = make_solver(m, {"name": "arap-gle", "kernel": {"type": "local-wavelets", "spacing": 3.0}})
    H = np.array([int(m.V[:, 2].argmax()), int(m.V[:, 2].argmin())])
    res = s.solve(H, m.V[H] + [[0, 0, 0.1], [0, 0, 0]])
    assert res.handle_residual < 1e-10
    roi = ag.ROI(m, np.flatnonzero(m.V[:, 2] > -0.5))
    with pytest.raises(ValueError, match="local-wavelets kernel is local"):
        make_solver(m, {"name": "arap-gle", "kernel": {"type": "local-wavelets"}}, roi=roi)


def test_gle_on_a_large_region_is_hard_met(sphere10k):
    """GLE with the local kernel on a cap of 408 handles (issue 21, frame conditioning): the
    frame with a function at every handle vertex is nearly dependent; pruned (handle
    functions first, LocalFrame.independent) it is a Riesz basis with a bound far from 0,
    every dropped function lies within √prune of the kept span; with either K[H, H] factors
    (pruning only lowers its smallest eigenvalue) and the constraints are met exactly (no
    least-squares fallback, no warning)."""
    import warnings

    from arap_gle.gle import GLEProblem
    from arap_gle.kernels.localized import FRAME_PRUNE

    mesh = sphere10k
    geo, bump, H, C = _bump(mesh, rho=0.4)
    K = LocalWaveletKernel(mesh, prune=FRAME_PRUNE)
    full = K.builder.frame(H, points=True, sparse=True)
    fr = K.gle_frame(H)
    K0 = LocalWaveletKernel(mesh)                        # the default: no pruning
    assert K0.prune == 0.0 and K0.gle_frame(H).r == full.r
    lo0, lo = np.linalg.eigvalsh(K0.block(H))[0], np.linalg.eigvalsh(K.block(H))[0]
    assert lo0 >= lo * (1 - 1e-8) > 0, (lo0, lo)
    a_full = full.frame_bounds()[0]
    a, b = fr.frame_bounds()
    assert a_full < 1e-8 and 1e-4 < a <= 1.0 <= b < 50.0, (a_full, a, b)
    # every handle vertex keeps its finest-level function
    fin = fr.level == K.builder.finest
    assert set(np.unique(H)) <= set(fr.centre[fin].tolist())
    # the dropped ones: squared M-distance to the kept span <= prune
    kept = {(int(l), int(c)) for l, c in zip(fr.level, fr.centre)}
    drop = [k for k in range(full.r) if (int(full.level[k]), int(full.centre[k])) not in kept]
    assert drop
    import scipy.sparse as sp
    assert sp.issparse(fr.Phi) and sp.issparse(full.Phi)     # GLE's frame: O(Σ supports)
    P, Q = fr.Phi.toarray(), full.Phi[:, drop].toarray()
    np.testing.assert_allclose(fr.gram(), P.T @ (mesh.mass[:, None] * P), atol=1e-12)
    Mk = P.T @ (mesh.mass[:, None] * P)
    g = P.T @ (mesh.mass[:, None] * Q)
    resid = 1.0 - np.einsum("ij,ij->j", g, np.linalg.solve(Mk, g))
    assert resid.max() <= FRAME_PRUNE * (1 + 1e-8), resid.max()
    for ker in (K, K0):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            P = GLEProblem(ker, H)
            f = P.solve(C - mesh.V[H])
        assert P.solver == "lu"
        assert np.all(np.isfinite(f))
        np.testing.assert_allclose(f[H], C - mesh.V[H], atol=1e-10)
        # local: beyond three cap radii less than 1% of the height moves (measured 0.1%)
        assert np.abs(f[geo > 3 * 0.4]).max() < 1e-2 * 0.2
    # the subspace step's frame (LocalWaveletKernel.frame) is another cache, untouched
    assert K._last is None and K0._last is None
