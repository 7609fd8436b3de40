"""Linear baselines, GLE kernels, the editor and regions of interest on tetrahedral meshes
(issue 24 step 1): the triangle code through the operators, checked against libigl and
against classic ARAP iterate by iterate."""
import igl
import numpy as np
import pytest
import scipy.linalg

import arap_gle as ag
from arap_gle.errors import MeshError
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


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_triangle_only_paths_are_errors(ball):
    H, C = _edit(ball)
    with pytest.raises(MeshError, match="tetrahedral mesh"):
        ag.rotation_editing(ball, H, C)
    with pytest.raises(MeshError, match="tetrahedral mesh"):
        ag.arap(ball, H, C, init="rotations")
