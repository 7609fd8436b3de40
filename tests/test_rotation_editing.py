"""Rotation-aware linear editing (issue 22, steps 1–2): propagated rotations, the harmonic
Poisson editor against its construction, Laplacian surface editing against the paper's."""
import warnings

import igl
import numpy as np
import pytest
import scipy.sparse as sp

import arap_gle as ag
from arap_gle.errors import HandleError
from arap_gle.methods.registry import make_solver
from arap_gle.methods.rotation_editing import (harmonic_poisson_editing, laplacian_surface_editing,
                                               rotation_editing, rotation_start)
from arap_gle.scene import rotation_matrix

KERNELS = [None, {"type": "exact", "penalty": "bilaplacian"},
           {"type": "spectral", "r": 60, "penalty": "gradient"},
           {"type": "spectral", "r": 60, "penalty": "bilaplacian"},
           {"type": "wavelets", "penalty": ["alpha", 4.0]}]


@pytest.fixture(scope="module")
def sphere():
    return ag.shapes.icosphere(2)


@pytest.fixture(scope="module")
def bar():
    return ag.shapes.bar((4.0, 1.0, 1.0), (16, 4, 4))


def _proper(R):
    I = np.einsum("nba,nbc->nac", R, R)
    return np.abs(I - np.eye(3)).max(), np.abs(np.linalg.det(R) - 1).max()


@pytest.mark.parametrize("kernel", KERNELS, ids=lambda k: "exact-gradient" if k is None else
                         f"{k['type']}-{k.get('penalty')}")
def test_single_rigid_rotation_is_exact_for_every_kernel(sphere, kernel):
    R = rotation_matrix([1, 2, 0.5], 70)
    t = np.array([0.3, -0.1, 0.2])
    top = np.flatnonzero(sphere.V[:, 2] > 0.85)
    bottom = np.flatnonzero(sphere.V[:, 2] < -0.85)
    H = np.concatenate([top, bottom])  # two groups, the same rotation
    C = sphere.V[H] @ R.T + t
    res = rotation_editing(sphere, H, C, kernel=kernel)
    diag = sphere.bbox_diagonal
    assert res.stop == "direct" and res.converged
    assert len(np.unique(res.info["groups"])) == 2
    assert np.abs(res.info["rotations"] - R).max() < 1e-10
    assert np.abs(res.U - (sphere.V @ R.T + t)).max() < 1e-10 * diag
    assert res.handle_residual == 0.0


def test_single_group_rigid_rotation(sphere):
    R = rotation_matrix([0, 1, 1], -130)
    H = np.flatnonzero(sphere.V[:, 0] > 0.6)
    res = rotation_editing(sphere, H, sphere.V[H] @ R.T, kernel={"type": "wavelets"})
    assert np.abs(res.U - sphere.V @ R.T).max() < 1e-10 * sphere.bbox_diagonal


def _twist(bar, degrees):
    x = bar.V[:, 0]
    a, b = np.flatnonzero(x < x.min() + 1e-9), np.flatnonzero(x > x.max() - 1e-9)
    R = rotation_matrix([1, 0, 0], degrees)
    c = bar.V[b].mean(axis=0)
    H = np.concatenate([a, b])
    C = np.vstack([bar.V[a], (bar.V[b] - c) @ R.T + c])
    return H, C, R


@pytest.mark.parametrize("kernel", [None, {"type": "exact", "penalty": "bilaplacian"},
                                    {"type": "spectral", "r": 80, "penalty": "gradient"}],
                         ids=["exact-gradient", "exact-bilaplacian", "spectral"])
def test_bar_twist_90_beats_the_rotation_blind_methods(bar, kernel):
    H, C, R = _twist(bar, 90)
    E = ag.arap_energy(bar, "spokes_and_rims")
    res = rotation_editing(bar, H, C, kernel=kernel)
    e_rot = E(res.U)
    assert res.energies[0] == pytest.approx(e_rot)
    assert e_rot < E(ag.naive_laplacian(bar, H, C))
    assert e_rot < E(ag.gradient_editing(bar, H, C))
    assert np.abs(res.U[H] - C).max() <= 1e-10 * bar.bbox_diagonal
    Rv = res.info["rotations"]
    assert max(_proper(Rv)) < 1e-12
    x = bar.V[:, 0]
    # the fixed end keeps the identity, the twisted end the full turn
    assert np.abs(Rv[x < x.min() + 1e-9] - np.eye(3)).max() < 1e-10
    assert np.abs(Rv[x > x.max() - 1e-9] - R).max() < 1e-10


def test_laplacian_surface_editing_beats_the_rotation_blind_methods_at_small_angles(bar):
    # its rotations are linearised: measured on this bar, 0.38 against gradient editing's 0.56
    # at 30°, but 12.0 against 4.7 at 90° (the known shrinking of the linearisation)
    H, C, _ = _twist(bar, 30)
    E = ag.arap_energy(bar, "spokes_and_rims")
    U = laplacian_surface_editing(bar, H, C)
    assert np.abs(U[H] - C).max() == 0.0
    assert E(U) < E(ag.gradient_editing(bar, H, C)) < E(ag.naive_laplacian(bar, H, C))


def test_propagated_rotations_are_proper_and_match_harmonic_interpolation(bar):
    """The exact gradient kernel's propagation is harmonic interpolation of the log map
    (Zayer et al.): igl.harmonic with k = 1 on the rotation vectors."""
    H, C, R = _twist(bar, 120)
    res = harmonic_poisson_editing(bar, H, C)
    W = res.info["log_rotations"]
    R0 = res.info["reference"]
    from scipy.spatial.transform import Rotation
    bc = Rotation.from_matrix(R0.T @ res.info["group_rotations"]).as_rotvec()[res.info["groups"]]
    Wh = igl.harmonic(bar.V, bar.F, H, bc, 1)
    assert np.abs(W - Wh).max() < 1e-10
    assert max(_proper(res.info["rotations"])) < 1e-12


def test_harmonic_poisson_editor_is_the_constrained_poisson_solve(bar):
    """The paper's construction (Yu et al. 2004 / Zayer et al. 2005): per-face rotations from
    the corner average of ω, then min Σ_f area_f ‖∇U_f − R_f ∇V_f‖² with U_H = C, solved here
    independently with igl.grad and igl.min_quad_with_fixed."""
    H, C, R = _twist(bar, 90)
    res = harmonic_poisson_editing(bar, H, C)
    from scipy.spatial.transform import Rotation
    W, R0 = res.info["log_rotations"], res.info["reference"]
    Rf = R0 @ Rotation.from_rotvec(W[bar.F].mean(axis=1)).as_matrix()
    G = igl.grad(bar.V, bar.F)
    m = bar.F.shape[0]
    area = np.tile(0.5 * igl.doublearea(bar.V, bar.F), 3)
    GV = (G @ bar.V).reshape(3, m, 3)
    T = np.einsum("dfb,fab->dfa", GV, Rf).reshape(3 * m, 3)
    Q = (G.T @ sp.diags(area) @ G).tocsc()
    b = -(G.T @ (area[:, None] * T))
    U = igl.min_quad_with_fixed(Q, np.asarray(b), H, C, sp.csc_matrix((0, bar.n)),
                                    np.zeros((0, 3)), True)
    assert np.abs(res.U - U).max() < 1e-9 * bar.bbox_diagonal


def _lse_dense(mesh, H, C):
    """Sorkine et al. 2004 literally: per vertex the 7-parameter A_i of the paper, T_i δ_i in
    terms of V', a dense least-squares system, hard handles by elimination."""
    n, V = mesh.n, mesh.V
    adj = igl.adjacency_list(mesh.F)
    delta = np.array([V[i] - V[adj[i]].mean(axis=0) for i in range(n)])
    rows = []
    for i in range(n):
        ring = [i] + list(adj[i])
        A = []
        for j in ring:
            x, y, z = V[j]
            A += [[x, 0, z, -y, 1, 0, 0], [y, -z, 0, x, 0, 1, 0], [z, y, -x, 0, 0, 0, 1]]
        P = np.linalg.pinv(np.array(A))
        dx, dy, dz = delta[i]
        D = np.array([[dx, 0, dz, -dy], [dy, -dz, 0, dx], [dz, dy, -dx, 0]])
        TP = D @ P[:4]
        for a in range(3):
            r = np.zeros(3 * n)
            r[a * n + i] += 1.0
            for j in adj[i]:
                r[a * n + j] -= 1.0 / len(adj[i])
            for k, j in enumerate(ring):
                for c in range(3):
                    r[c * n + j] -= TP[a, 3 * k + c]
            rows.append(r)
    Op = np.array(rows)
    Hs = np.concatenate([H, H + n, H + 2 * n])
    free = np.setdiff1d(np.arange(3 * n), Hs)
    x = np.zeros(3 * n)
    x[Hs] = C.T.ravel()
    x[free] = np.linalg.lstsq(Op[:, free], -(Op[:, Hs] @ x[Hs]), rcond=None)[0]
    return x.reshape(3, n).T


def test_laplacian_surface_editing_matches_the_papers_construction():
    mesh = ag.shapes.icosphere(1)
    H = np.array([0, 5, 11, 30])
    C = mesh.V[H] + [[0, 0, 0], [0.2, 0, 0.1], [0, -0.3, 0], [0.1, 0.1, 0.1]]
    U = laplacian_surface_editing(mesh, H, C)
    assert np.abs(U - _lse_dense(mesh, H, C)).max() < 1e-9


def test_laplacian_surface_editing_turns_a_flat_sheet_exactly():
    """In the plane the linearised similarity sI + [h]× is exactly a scaled rotation: a
    flat grid turned 90° in its plane is reproduced exactly (naive Laplacian editing is not)."""
    V, F = igl.triangulated_grid(8, 8)
    mesh = ag.Mesh(np.c_[V, np.zeros(len(V))], F)
    R = rotation_matrix([0, 0, 1], 90)
    H = np.flatnonzero(mesh.V[:, 0] < 1e-9)
    H = np.concatenate([H, np.flatnonzero(mesh.V[:, 0] > 1 - 1e-9)])
    C = 1.5 * mesh.V[H] @ R.T + [2, 0, 0]
    U = laplacian_surface_editing(mesh, H, C)
    assert np.abs(U - (1.5 * mesh.V @ R.T + [2, 0, 0])).max() < 1e-10
    assert np.abs(ag.naive_laplacian(mesh, H, C) - (1.5 * mesh.V @ R.T + [2, 0, 0])).max() > 1e-3


def test_half_turn_groups_cannot_be_aligned_and_warn(bar):
    """Groups half a turn apart (orthogonal quaternions): no sign alignment exists. The result
    is still finite, proper and meets the handles; a warning names the group."""
    H, C, R = _twist(bar, 180)
    with pytest.warns(RuntimeWarning, match="half a turn"):
        res = rotation_editing(bar, H, C)
    assert np.isfinite(res.U).all() and max(_proper(res.info["rotations"])) < 1e-12
    assert res.handle_residual == 0.0
    # the ends still get their own rotations
    x = bar.V[:, 0]
    assert np.abs(res.info["rotations"][x > x.max() - 1e-9] - R).max() < 1e-9
    assert np.abs(res.info["rotations"][x < x.min() + 1e-9] - np.eye(3)).max() < 1e-9


def test_one_vertex_group_constrains_position_only(sphere):
    top = np.flatnonzero(sphere.V[:, 2] > 0.85)
    lone = int(np.argmin(sphere.V[:, 2]))
    R = rotation_matrix([1, 0, 0], 40)
    H = np.concatenate([top, [lone]])
    C = np.vstack([sphere.V[top] @ R.T, sphere.V[lone] + [0, 0, -0.2]])
    with pytest.warns(RuntimeWarning, match=f"vertex {lone}.*constrain positions only"):
        res = rotation_editing(sphere, H, C)
    assert res.info["rotation_defined"].tolist() == [True, False]
    # only the defined rotation is interpolated: it reaches every vertex unchanged
    assert np.abs(res.info["rotations"] - R).max() < 1e-10
    assert res.handle_residual == 0.0


def test_no_rotation_defined_is_gradient_editing(sphere):
    H = np.array([int(np.argmin(sphere.V[:, 2])), int(np.argmax(sphere.V[:, 2]))])
    C = sphere.V[H] + [[0, 0, 0], [0.1, 0, 0.3]]
    with pytest.warns(RuntimeWarning):
        res = rotation_editing(sphere, H, C)
    assert np.abs(res.U - ag.gradient_editing(sphere, H, C)).max() < 1e-10


def test_explicit_rotations_and_bad_rotations(sphere):
    top = np.flatnonzero(sphere.V[:, 2] > 0.85)
    R = rotation_matrix([0, 0, 1], 30)
    res = rotation_editing(sphere, top, sphere.V[top], rotations=[R])
    assert np.abs(res.info["rotations"] - R).max() < 1e-12
    with pytest.raises(HandleError, match="group 0 is not a proper rotation"):
        rotation_editing(sphere, top, sphere.V[top], rotations=[np.diag([1.0, 1, -1])])
    with pytest.raises(HandleError, match="one per handle group"):
        rotation_editing(sphere, top, sphere.V[top], rotations=[R, R])
    with pytest.raises(ValueError, match="unknown type"):
        rotation_editing(sphere, top, sphere.V[top], kernel={"type": "spectrall"})


def test_roi_keeps_the_outside_at_rest(bar):
    H, C, R = _twist(bar, 90)
    x = bar.V[:, 0]
    a = np.flatnonzero(x < x.min() + 1e-9)
    b = np.flatnonzero(x > x.max() - 1e-9)
    roi = ag.ROI.complement(bar, a)
    res = rotation_editing(bar, b, C[a.size:], roi=roi)
    assert np.array_equal(res.U[a], bar.V[a])
    assert res.handle_residual == 0.0
    # with the exact gradient kernel the ROI (fixed end as boundary) is the same edit as the
    # fixed end as handles with an identity rotation
    full = rotation_editing(bar, H, C)
    assert np.abs(res.U - full.U).max() < 1e-9 * bar.bbox_diagonal


def test_registry_method_and_start(bar):
    H, C, _ = _twist(bar, 90)
    s = make_solver(bar, {"name": "rotation-gle", "kernel": {"type": "exact", "penalty": "bilaplacian"}})
    out = s.solve(H, C)
    assert out.stop == "direct" and "rotations" in out.info
    ref = rotation_editing(bar, H, C, kernel={"type": "exact", "penalty": "bilaplacian"})
    assert np.array_equal(out.U, ref.U)
    U0 = rotation_start(bar, H, C)
    assert U0.shape == bar.V.shape and np.abs(U0[H] - C).max() == 0.0


@pytest.mark.parametrize("scene", ["knight", "bumpy"])
def test_rotation_start_reaches_the_same_converged_arap_energy(scene):
    """ARAP (the editor, exact step) from rotation_start reaches the default start's
    converged energy (1e-6 relative)."""
    from pathlib import Path
    sc = ag.load_scene(Path(__file__).resolve().parents[1] / "scenes" / f"{scene}.toml")
    H, C = sc.solver_handles(), sc.solver_targets(1.0)
    ed = ag.Editor(sc.mesh, roi=sc.roi)
    a = ed.solve(H, C, iterations=3000, tol=1e-10)
    b = ed.solve(H, C, iterations=3000, tol=1e-10, init=rotation_start(sc.mesh, H, C, roi=sc.roi))
    assert a.converged and b.converged
    assert abs(a.energies[-1] - b.energies[-1]) <= 1e-6 * abs(a.energies[-1])
    assert b.energies[0] < a.energies[0]  # the start is better than the rest pose


def test_bar_cases_of_the_start_study():
    from arap_gle.study.rotation_start import bar_case, iterations_to
    mesh, roi, H, C = bar_case("bend", 90, (16, 4, 4))
    c = C.mean(axis=0)
    assert np.allclose(c, [-2 + 8 / np.pi, 0, 8 / np.pi])
    assert iterations_to([3.0, 2.0, 1.00001, 1.0], 1.0, 1e-4) == 3
    with pytest.raises(ValueError, match="unknown bar case"):
        bar_case("roll", 90)


def test_on_the_intrinsic_laplacian():
    """A mesh with the intrinsic Laplacian (what a mesh that is not clean gets): the edit
    runs, reports the spokes energy (spokes and rims is refused there), meets its handles."""
    from arap_gle.methods.registry import make_solver

    base = ag.shapes.bar((4.0, 1.0, 1.0), (12, 3, 3))
    m = ag.Mesh(base.V, base.F, laplacian="intrinsic")
    x = m.V[:, 0]
    H = np.flatnonzero((x < x.min() + 0.01) | (x > x.max() - 0.01))
    C = m.V[H].copy()
    far = m.V[H, 0] > 0
    C[far] = C[far] @ np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0.0]]).T  # far cap turned 90°
    for res in (ag.rotation_editing(m, H, C), make_solver(m, {"name": "rotation-gle"}).solve(H, C)):
        assert res.stop == "direct" and "spokes ARAP energy" in res.reason
        assert np.isfinite(res.energy) and res.handle_residual <= 1e-10 * m.bbox_diagonal


# ---------------------------------------------------------------- the one-pass kernels, kept systems
def test_rodrigues_and_rotated_gradients_against_scipy_and_a_literal(bar):
    from scipy.spatial.transform import Rotation
    from arap_gle.methods.rotation_editing import _exp, rotated_gradient_rhs
    rng = np.random.default_rng(0)
    W = np.vstack([rng.standard_normal((200, 3)), 1e-9 * rng.standard_normal((5, 3)), np.zeros((1, 3)),
                   (np.pi - 1e-12) * np.eye(3), 1e-6 * np.eye(3)])
    R0 = Rotation.from_rotvec([0.3, -0.2, 0.9]).as_matrix()
    for ref in (np.eye(3), R0):
        np.testing.assert_allclose(_exp(ref, W), ref @ Rotation.from_rotvec(W).as_matrix(), atol=1e-14, rtol=0)
    Wv = 0.7 * rng.standard_normal((bar.n, 3))
    G = igl.grad(bar.V, bar.F)
    area = 0.5 * igl.doublearea(bar.V, bar.F)
    m = bar.m
    for faces in (None, np.arange(0, m, 3)):
        Fs = bar.F if faces is None else bar.F[faces]
        Gs = igl.grad(bar.V, Fs)
        a = 0.5 * igl.doublearea(bar.V, Fs)
        Rf = R0 @ Rotation.from_rotvec(Wv[Fs].mean(axis=1)).as_matrix()
        GV = (Gs @ bar.V).reshape(3, Fs.shape[0], 3)
        T = np.einsum("dfb,fab->dfa", GV, Rf).reshape(-1, 3)  # the einsum of the first version
        want = Gs.T @ (np.tile(a, 3)[:, None] * T)
        got = rotated_gradient_rhs(bar, R0, Wv, faces)
        np.testing.assert_allclose(got, want, atol=1e-12 * np.abs(want).max(), rtol=0)
    assert G.shape[0] == 3 * m and area.size == m


def test_frames_share_one_system_and_keep_the_columns(bar):
    """An animation (same handles, new targets): K[H, H] is made once for the rotations and the
    correction and once for all frames; from the second frame on K[:, H] is kept (columns
    computed once), and every frame equals a one-shot edit with a new kernel."""
    x = bar.V[:, 0]
    H = np.flatnonzero((x < -1.9) | (x > 1.9))
    K = ag.ExactKernel(bar, "gradient")
    before = (K.blocks_from_factor, K.columns_computed)
    frames = []
    for deg in (30, 45, 60, 75):
        R = rotation_matrix([1, 0, 0], deg)
        C = bar.V[H].copy()
        C[x[H] > 0] = bar.V[H][x[H] > 0] @ R.T
        frames.append((C, rotation_editing(bar, H, C, K)))
    blocks = K.blocks_from_factor - before[0]
    cols = K.columns_computed - before[1]
    assert blocks + (1 if cols else 0) <= 2 and len(K._rotation_problems) == 1
    prob = next(iter(K._rotation_problems.values()))
    assert prob.edits == 4 and prob._KH is not None  # kept from the second frame on
    for C, res in frames:
        fresh = rotation_editing(bar, H, C, ag.ExactKernel(bar, "gradient"))
        np.testing.assert_allclose(res.U, fresh.U, atol=1e-10 * bar.bbox_diagonal, rtol=0)
        np.testing.assert_allclose(res.info["rotations"], fresh.info["rotations"], atol=1e-10, rtol=0)


def test_bench_rotation_rows():
    """``arap-gle bench rotation`` on a small sphere: one row per exact kernel, every timing
    measured (no timing asserted)."""
    from arap_gle.bench.gle import bench_rotation
    res = bench_rotation(sizes=(3,), repeats=1)
    assert [r["kernel"] for r in res.rows] == ["exact gradient", "exact bilaplacian"]
    for r in res.rows:
        assert all(np.isfinite(r[k]) and r[k] > 0 for k in ("grad_ms", "rot_ms", "ratio", "energy_ms",
                                                             "rot_frame_ms", "grad_frame_ms"))
    assert np.isfinite(res.rows[0]["linear_ms"]) and "rotation / gradient" in res.markdown()


def test_a_clamped_straight_edge_of_a_planar_mesh_has_its_in_plane_rotation():
    """In an in-plane edit of a planar mesh a group of collinear handles (a clamped edge) has
    a rotation: the rotation about z that fits its two or more points. Before, it had none
    (fewer than three non-collinear points), so the turned end did not turn the surface and
    the shape sheared like gradient editing."""
    import warnings

    from meshdata import plate, plate_bend

    m = plate()
    H, C = plate_bend(m, 1.0)
    right = np.flatnonzero(m.V[H, 0] > 4 - 1e-9)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)   # every group has a rotation now
        res = ag.rotation_editing(m, H, C)
    R = res.info["rotations"]
    want = np.array([[np.cos(1.0), -np.sin(1.0)], [np.sin(1.0), np.cos(1.0)]])
    assert np.abs(R[H[right]][:, :2, :2] - want).max() <= 1e-12
    assert np.abs(R[H[~np.isin(np.arange(H.size), right)]] - np.eye(3)).max() <= 1e-12
    assert np.abs(res.U[H] - C).max() <= 1e-10 * m.bbox_diagonal
    blind = ag.rotation_editing(m, H, C, rotations=np.tile(np.eye(3), (2, 1, 1)))
    assert res.energy < 0.5 * blind.energy


def _region_edit(m, point=False):
    z = m.V[:, 2]
    lo = np.flatnonzero(z < z.min() + 0.15 * np.ptp(z))
    hi = np.flatnonzero(z > z.max() - 0.15 * np.ptp(z))
    H = np.r_[lo, hi]
    R = ag.scene.rotation_matrix([1, 0, 0], 50)
    c = m.V[hi].mean(axis=0)
    C = np.r_[m.V[lo], (m.V[hi] - c) @ R.T + c + [0.1, 0, 0]]
    if point:  # a point handle: it constrains positions, not the rotations
        mid = int(np.argmin(np.abs(z - np.median(z))))
        H, C = np.r_[H, mid], np.r_[C, m.V[mid][None] + [0, 0.05, 0]]
    return H, C


@pytest.mark.parametrize("where", ["mesh", "point handle", "roi", "tets"])
def test_many_handles_eliminate_the_handles_with_the_same_result(where, monkeypatch):
    """From linear.ELIMINATION_HANDLES handles the exact gradient kernel's edit solves Dirichlet
    problems (one factorisation of A_ff) instead of forming K[H, H] (the armadillo's 10 % +
    10 % regions: 243 s through K[H, H]); the result is the GLE route's to round-off."""
    import warnings

    import arap_gle.methods.rotation_editing as rot
    from arap_gle.mesh.roi import ROI
    from arap_gle.mesh.tetmesh import tet_grid

    m = tet_grid([3, 3, 8], size=[1.0, 1.0, 4.0], jitter=0.2) if where == "tets" else ag.shapes.icosphere(3)
    roi = ROI(m, np.flatnonzero(m.V[:, 0] > -0.75)) if where == "roi" else None
    H, C = _region_edit(m, point=where == "point handle")
    got = {}
    for thr in (10 ** 9, 0):
        monkeypatch.setattr(rot.linear, "ELIMINATION_HANDLES", thr)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # the point handle has no rotation
            got[thr] = ag.rotation_editing(m, H, C, roi=roi)
    gle, elim = got[10 ** 9], got[0]
    assert gle.info["gle_solver"] == "lu" and elim.info["gle_solver"] == "elimination"
    d = m.bbox_diagonal
    assert np.abs(gle.U - elim.U).max() <= 1e-12 * d
    assert np.abs(gle.info["log_rotations"] - elim.info["log_rotations"]).max() <= 1e-12
    assert np.abs(elim.U[H] - C).max() <= 1e-12 * d and elim.stop == "direct"
    assert elim.energy == pytest.approx(gle.energy, rel=1e-10)
    if roi is not None:
        assert np.array_equal(elim.U[roi.fixed], m.V[roi.fixed])


def test_elimination_is_chosen_by_the_handle_count_and_only_where_it_is_gle():
    m = ag.shapes.icosphere(4)
    z = m.V[:, 2]
    H = np.flatnonzero(np.abs(z) > 0.2)                      # two caps, > 1000 handles
    assert H.size >= 1000
    C = m.V[H] @ ag.scene.rotation_matrix([0, 0, 1], 30).T
    assert ag.rotation_editing(m, H, C).info["gle_solver"] == "elimination"
    few = np.flatnonzero(z > 0.95)                           # one small cap
    assert 3 <= few.size < 1000
    assert ag.rotation_editing(m, few, m.V[few]).info["gle_solver"] == "lu"
    # a truncated kernel, or soft handles: GLE as before
    K = ag.SpectralKernel(m, 30, progress=False)
    with pytest.warns(RuntimeWarning, match="least squares"):  # 30 functions, > 1000 handles
        assert ag.rotation_editing(m, H, C, kernel=K).info["gle_solver"] != "elimination"
    assert ag.rotation_editing(m, H, C, gamma=0.1).info["gle_solver"] != "elimination"


@pytest.mark.parametrize("eliminate", [False, True])
def test_the_warnings_point_at_the_caller(bar, eliminate, monkeypatch):
    """A half turn's (and the antipodal groups') warnings name the line that called
    rotation_editing, on both routes (the frames between differ)."""
    import warnings

    import arap_gle.methods.linear as linear

    monkeypatch.setattr(linear, "ELIMINATION_HANDLES", 0 if eliminate else 10 ** 9)
    H, C, _ = _twist(bar, 180)
    with warnings.catch_warnings(record=True) as got:
        warnings.simplefilter("always")
        res = rotation_editing(bar, H, C)
    assert res.info["gle_solver"] == ("elimination" if eliminate else "lu")
    half = [w for w in got if "half a turn" in str(w.message)]
    assert half and all(w.filename == __file__ for w in half), [(w.filename, str(w.message)[:40]) for w in got]
