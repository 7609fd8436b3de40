"""Linear baselines, GLE kernels, the editor and regions of interest on tetrahedral meshes
(issue 24 step 1): the triangle code through the operators, checked against libigl and
against classic ARAP iterate by iterate."""
import igl
import numpy as np
import pytest
import scipy.linalg
import scipy.sparse as sp

import arap_gle as ag
from arap_gle.errors import MeshError
from arap_gle.methods.registry import make_solver
from arap_gle.mesh.tetmesh import tet_ball, tet_grid


@pytest.fixture(scope="module")
def ball():
    return tet_ball(8, jitter=0.05)


def _edit(m):
    H = np.array([m.V[:, 2].argmin(), m.V[:, 2].argmax(), m.V[:, 0].argmax()])
    C = m.V[H] + [[0, 0, 0], [0.3, 0.2, 0.5], [0.1, -0.2, 0.0]]
    return H, C


@pytest.mark.parametrize("method, k", [(ag.gradient_editing, 1), (ag.naive_laplacian, 2)])
def test_linear_baselines_are_igl_harmonic_on_tets(ball, method, k):
    H, C = _edit(ball)
    U = method(ball, H, C)
    ref = ball.V + igl.harmonic(ball.V, ball.T, H.astype(np.int64), C - ball.V[H], k)
    assert np.abs(U - ref).max() < 1e-9 * ball.bbox_diagonal
    assert np.array_equal(U[H], C)


@pytest.mark.parametrize("kind, method", [("gradient", ag.gradient_editing),
                                          ("bilaplacian", ag.naive_laplacian)])
def test_exact_kernels_reproduce_linear_editing(ball, kind, method):
    H, C = _edit(ball)
    K = ag.ExactKernel(ball, kind)
    U = ball.V + ag.gle_solve(K, H, C - ball.V[H])
    assert np.abs(U - method(ball, H, C)).max() < 1e-9 * ball.bbox_diagonal


def test_volumetric_eigenbasis_and_spectral_kernel():
    m = tet_grid(3, jitter=0.2)
    lam, Phi = ag.eigenbasis(m, m.n, cache=False, progress=False)
    ref = scipy.linalg.eigh(m.A.toarray(), m.M.toarray(), eigvals_only=True)
    assert np.abs(lam - ref).max() < 1e-8 * ref.max()
    assert np.abs(Phi.T @ (m.mass[:, None] * Phi) - np.eye(m.n)).max() < 1e-8
    # the full eigenbasis with mu = lambda is the exact gradient kernel
    H, C = _edit(m)
    S = ag.SpectralKernel(m, m.n, "gradient", eig=(lam, Phi))
    a = ag.gle_solve(S, H, C - m.V[H])
    b = ag.gle_solve(ag.ExactKernel(m, "gradient"), H, C - m.V[H])
    assert np.abs(a - b).max() < 1e-8 * m.bbox_diagonal


@pytest.mark.parametrize("energy", ["elements", "spokes"])
def test_editor_with_exact_kernel_is_classic_arap_iterate_by_iterate(ball, energy):
    H, C = _edit(ball)
    ed = ag.Editor(ball, energy=energy, accelerate=None)
    assert ed.step == "correction" and ed.minimizes
    for its in (1, 4, 15):
        ours = ed.solve(H, C, iterations=its, tol=0)
        ref = ag.arap(ball, H, C, energy=energy, iterations=its, tol=0, accelerate=None)
        assert np.abs(ours.U - ref.U).max() < 1e-10 * ball.bbox_diagonal
        assert np.allclose(ours.energies, ref.energies, rtol=1e-9, atol=0)


def test_editor_subspace_and_spectral_steps(ball):
    H, C = _edit(ball)
    K = ag.SpectralKernel(ball, 40, "gradient", progress=False)
    ref = ag.arap(ball, H, C)
    sub = ag.Editor(ball, K, step="subspace").solve(H, C, iterations=200)
    assert sub.stop == "energy" and sub.handle_residual < 1e-10
    assert np.all(np.diff(sub.energies) <= 1e-12 * abs(sub.energies[0]))
    assert ref.energies[-1] <= sub.energies[-1]  # the subspace minimum is above the full one
    cor = ag.Editor(ball, K, step="correction", gamma=0.0).solve(H, C, iterations=200, tol=1e-6)
    assert cor.handle_residual < 1e-10 and np.isfinite(cor.U).all()


@pytest.mark.parametrize("energy", ["elements", "spokes"])
def test_roi_is_arap_with_the_fixed_vertices_as_handles(ball, energy):
    top = int(ball.V[:, 2].argmax())
    roi = ag.ROI.grow(ball, [top], 3)
    assert 0 < roi.n < ball.n and roi.boundary.size
    H, C = np.array([top]), ball.V[[top]] + [[0.1, 0.1, 0.2]]
    a = ag.arap(ball, H, C, energy=energy, roi=roi, iterations=20, tol=0, accelerate=None)
    Hf = np.concatenate([H, roi.fixed])
    b = ag.arap(ball, Hf, np.vstack([C, ball.V[roi.fixed]]), energy=energy, iterations=20, tol=0,
                accelerate=None)
    assert np.abs(a.U - b.U).max() < 1e-7 * ball.bbox_diagonal
    assert np.array_equal(a.U[roi.fixed], ball.V[roi.fixed])
    # the ROI's energy is the whole mesh's
    assert abs(a.energies[-1] - b.energies[-1]) < 1e-9 * abs(b.energies[-1]) + 1e-14
    e = ag.Editor(ball, energy=energy, roi=roi, accelerate=None).solve(H, C, iterations=20, tol=0)
    assert np.abs(e.U - a.U).max() < 1e-6 * ball.bbox_diagonal
    g = ag.gradient_editing(ball, H, C, roi=roi)
    assert np.array_equal(g[roi.fixed], ball.V[roi.fixed])


# ------------------------------------------------------------ rotation-aware editing on tets
def test_tet_poisson_system_is_the_tet_cotangent_laplacian(ball):
    """The Poisson step's system on tets: ``Gᵀ D_vol G`` (igl's gradient, the tet volumes)
    equals libigl's volumetric cotangent stiffness ``−igl.cotmatrix`` and the mesh's ``A``."""
    G = igl.grad(ball.V, ball.T)
    vol = igl.volume(ball.V, ball.T)
    assert G.shape == (3 * ball.m, ball.n) and np.all(vol > 0)
    A = (G.T @ sp.diags(np.tile(vol, 3)) @ G).tocsr()
    L = igl.cotmatrix(ball.V, ball.T)
    scale = np.abs(L).max()
    assert abs(A + L).max() < 1e-12 * scale
    assert abs(A - ball.A).max() < 1e-12 * scale


def test_rotated_gradients_on_tets_against_a_literal(ball):
    from scipy.spatial.transform import Rotation
    from arap_gle.methods.rotation_editing import rotated_gradient_rhs
    W = 0.6 * np.random.default_rng(1).standard_normal((ball.n, 3))
    R0 = Rotation.from_rotvec([0.2, 0.4, -0.1]).as_matrix()
    G = igl.grad(ball.V, ball.T)
    vol = igl.volume(ball.V, ball.T)
    Rt = R0 @ Rotation.from_rotvec(W[ball.T].mean(axis=1)).as_matrix()
    GV = (G @ ball.V).reshape(3, ball.m, 3)
    T = np.einsum("dfb,fab->dfa", GV, Rt).reshape(-1, 3)
    want = G.T @ (np.tile(vol, 3)[:, None] * T)
    np.testing.assert_allclose(rotated_gradient_rhs(ball, R0, W), want, atol=1e-12 * np.abs(want).max(), rtol=0)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # one-vertex groups of the caps' rims
@pytest.mark.parametrize("kernel", [None, {"type": "exact", "penalty": "bilaplacian"},
                                    {"type": "spectral", "r": 40, "penalty": "gradient"}],
                         ids=["exact-gradient", "exact-bilaplacian", "spectral"])
def test_rigid_rotation_of_every_handle_turns_the_tet_mesh(ball, kernel):
    R = ag.scene.rotation_matrix([1, 2, 0.5], 70)
    t = np.array([0.3, -0.1, 0.2])
    H = np.concatenate([np.flatnonzero(ball.V[:, 2] > 0.6), np.flatnonzero(ball.V[:, 2] < -0.6)])
    C = ball.V[H] @ R.T + t
    res = ag.rotation_editing(ball, H, C, kernel=kernel)
    diag = ball.bbox_diagonal
    assert res.stop == "direct" and res.info["rotations"].shape == (ball.n, 3, 3)
    assert np.abs(res.info["rotations"] - R).max() < 1e-10
    assert np.abs(res.U - (ball.V @ R.T + t)).max() < 1e-10 * diag
    assert res.handle_residual == 0.0


def _tet_bar_twist(degrees):
    from arap_gle.mesh.tetmesh import tet_grid
    m = tet_grid([12, 3, 3], size=[4.0, 1.0, 1.0], jitter=0.05)
    x = m.V[:, 0]
    a, b = np.flatnonzero(x < x.min() + 1e-9), np.flatnonzero(x > x.max() - 1e-9)
    R = ag.scene.rotation_matrix([1, 0, 0], degrees)
    c = m.V[b].mean(axis=0)
    H = np.concatenate([a, b])
    return m, H, np.vstack([m.V[a], (m.V[b] - c) @ R.T + c])


def test_tet_bar_twist_90_beats_naive_laplacian_and_meets_the_handles():
    m, H, C = _tet_bar_twist(90)
    E = ag.arap_energy(m, "elements")
    res = ag.rotation_editing(m, H, C)
    naive = ag.naive_laplacian(m, H, C)
    grad = ag.gradient_editing(m, H, C)
    e_rot, e_naive, e_grad = E(res.U), E(naive), E(grad)
    assert e_rot < 0.5 * e_naive and e_rot < 0.5 * e_grad
    assert abs(res.energy - e_rot) <= 1e-12 * e_rot  # the result's energy is the elements one
    assert np.abs(res.U[H] - C).max() < 1e-10 * m.bbox_diagonal
    # the registry method on a tet mesh (a scene's [method] name = "rotation-gle")
    out = make_solver(m, {"name": "rotation-gle"}).solve(H, C)
    assert np.array_equal(out.U, res.U)
    # on the ROI whose boundary is the fixed end: the same edit (Dirichlet Poisson step)
    x = m.V[:, 0]
    fixed = np.flatnonzero(x < x.min() + 1e-9)
    moved = np.setdiff1d(H, fixed)
    on_roi = ag.rotation_editing(m, moved, C[np.isin(H, moved)], roi=ag.ROI.complement(m, fixed))
    assert np.abs(on_roi.U - res.U).max() < 1e-10 * m.bbox_diagonal


@pytest.mark.parametrize("energy", ["elements", "spokes"])
def test_arap_and_the_editor_start_from_rotations_on_tets(energy):
    """``init="rotations"`` on a tet mesh: ARAP starts from the global step of the propagated
    rotations (per tet for the elements energy — there it is the Poisson step itself —, per
    vertex for spokes), and ends at the default start's converged energy (1e-6 relative)."""
    import scipy.sparse.linalg as spla
    from arap_gle.methods.rotation_editing import rotation_start_state
    m, H, C = _tet_bar_twist(90)
    U0, st = rotation_start_state(m, H, C)
    E = ag.arap_energy(m, energy)
    R = st.for_energy(E)
    assert R.shape == (E.n_rot, 3, 3)
    free = np.setdiff1d(np.arange(m.n), H)
    A = m.A.tocsc()
    want = np.empty_like(m.V)
    want[H] = C
    want[free] = spla.spsolve(A[free][:, free], E.rhs(R)[free] - A[free][:, H] @ C)
    diag = m.bbox_diagonal
    if energy == "elements":  # one rotation per tet: the global step *is* the Poisson step
        assert np.abs(want - U0).max() < 1e-10 * diag
    one = ag.arap(m, H, C, energy=energy, iterations=1, tol=0, accelerate=None, init="rotations")
    ref = ag.arap(m, H, C, energy=energy, iterations=1, tol=0, accelerate=None, init=want)
    assert np.abs(one.U - ref.U).max() < 1e-10 * diag
    ed = ag.Editor(m, energy=energy, accelerate=None, init="rotations").solve(H, C, iterations=1, tol=0)
    assert np.abs(ed.U - ref.U).max() < 1e-9 * diag
    a = ag.arap(m, H, C, energy=energy, iterations=2000, tol=1e-10)
    b = ag.arap(m, H, C, energy=energy, iterations=2000, tol=1e-10, init="rotations")
    assert a.converged and b.converged
    assert abs(a.energy - b.energy) <= 1e-6 * a.energy


def test_rotation_gle_in_a_tet_scene(tmp_path):
    """The tet bar scene with ``[method] name = "rotation-gle"``: every frame a direct
    solve meeting the handles, below naive Laplacian editing's elements energy."""
    from pathlib import Path
    from arap_gle.scene.loader import load_scene
    from arap_gle.scene.runner import run_scene
    scenes = Path(__file__).resolve().parents[1] / "scenes"
    text = (scenes / "tet_bar_bend.toml").read_text().replace(
        'path = "meshes/tet_bar.mesh"', f'path = "{scenes / "meshes" / "tet_bar.mesh"}"')
    text = text.replace('name = "arap"\nenergy = "elements"\niterations = 300', 'name = "rotation-gle"')
    assert 'name = "rotation-gle"' in text
    (tmp_path / "rot.toml").write_text(text)
    s = load_scene(tmp_path / "rot.toml")
    run = run_scene(s, frames=2)
    res = run.results[1]
    assert res.stop == "direct" and res.handle_residual < 1e-10 * s.mesh.bbox_diagonal
    H, C = s.handles(), s.targets(1.0)
    E = ag.arap_energy(s.mesh, "elements")
    assert E(run.frames_U[1]) < E(ag.naive_laplacian(s.mesh, H, C))
