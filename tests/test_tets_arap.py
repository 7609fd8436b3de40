"""Classic ARAP on tetrahedral meshes (issue 24 step 1): the elements energy (one rotation
per tet) and the spokes energy (per vertex) against libigl's arap_solve."""
import numpy as np
import pytest

import arap_gle as ag
from arap_gle.errors import MeshError
from arap_gle.methods.arap_energy import energy_terms
from arap_gle.mesh.tetmesh import tet_ball, tet_grid
from solvers.rotations import closest_rotations_svd

SOLIDS = {"cube": lambda: tet_grid(4, jitter=0.1), "ball": lambda: tet_ball(8),
          "jittered ball": lambda: tet_ball(8, jitter=0.05)}


@pytest.fixture(scope="module", params=list(SOLIDS))
def solid(request):
    return SOLIDS[request.param]()


def _edit(m):
    H = np.array([m.V[:, 2].argmin(), m.V[:, 2].argmax(), m.V[:, 0].argmax()])
    C = m.V[H] + [[0, 0, 0], [0.3, 0.2, 0.5], [0.1, -0.2, 0.0]]
    return H, C


@pytest.mark.parametrize("energy", ["elements", "spokes"])
def test_equals_libigl_after_100_iterations(solid, energy):
    H, C = _edit(solid)
    ref = ag.libigl_arap(solid, H, C, energy=energy, iterations=100)
    ours = ag.arap(solid, H, C, energy=energy, iterations=100, tol=0, accelerate=None)
    assert ours.iterations == ref.iterations == 100
    assert np.abs(ours.U - ref.U).max() < 1e-5 * solid.bbox_diagonal
    assert abs(ours.energies[-1] - ref.energies[-1]) < 1e-5 * abs(ref.energies[-1])
    # plain iterations of one energy never increase it
    assert np.all(np.diff(ours.energies) <= 1e-12 * ours.energies[0])


def test_default_energy_on_tets_is_elements():
    m = tet_grid(3, jitter=0.1)
    H, C = _edit(m)
    a = ag.arap(m, H, C, iterations=5, tol=0, accelerate=None)
    b = ag.arap(m, H, C, energy="elements", iterations=5, tol=0, accelerate=None)
    assert np.array_equal(a.U, b.U)
    ref = ag.libigl_arap(m, H, C, iterations=5)  # libigl's default for tets: elements too
    assert np.abs(ref.U - a.U).max() < 1e-5 * m.bbox_diagonal
    assert ag.arap_energy(m, "elements").n_rot == m.m


def test_elements_energy_is_its_definition():
    """E(U, R) = Σ_t Σ_e w ‖(u_j − u_k) − R_t (v_j − v_k)‖² with the rotations fitted per tet."""
    m = tet_ball(6, jitter=0.1)
    E = ag.arap_energy(m, "elements")
    rng = np.random.default_rng(1)
    U = m.V + 0.05 * rng.standard_normal(m.V.shape)
    R, S = E.local(U)
    r, j, k, w, c = energy_terms(m, "elements")
    assert c == 1.0 and r.size == 6 * m.m
    d = (U[j] - U[k]) - np.einsum("rab,rb->ra", R[r], m.V[j] - m.V[k])
    direct = float(np.sum(w * np.sum(d * d, axis=1)))
    assert abs(E.value(U, R, S) - direct) < 1e-12 * direct
    # the local step maximises tr(R_t S_t): the SVD's rotations
    assert np.abs(R - closest_rotations_svd(S.transpose(1, 2, 0))).max() < 1e-10
    # zero at rest and for rigid motions, the global step's rhs makes A u = b the minimiser
    Q = ag.scene.rotation_matrix([1, 2, 3], 40)
    assert abs(E(m.V @ Q.T + 1.0)) < 1e-12 and abs(E(m.V)) < 1e-12
    b = E.rhs(R)
    g = 2 * (m.A @ U - b)  # the gradient of E(·, R)
    eps = 1e-6
    dU = rng.standard_normal(U.shape)
    fd = (E.value(U + eps * dU, R) - E.value(U - eps * dU, R)) / (2 * eps)
    assert abs(fd - float(np.sum(g * dU))) < 1e-6 * abs(fd)


def test_spokes_and_rims_refused_on_tets():
    m = tet_grid(2)
    H, C = _edit(m)
    for f in (ag.arap, ag.libigl_arap):
        with pytest.raises(MeshError, match="spokes_and_rims .* tet mesh"):
            f(m, H, C, energy="spokes_and_rims", iterations=1)


def test_elements_refused_on_triangles():
    m = ag.shapes.icosphere(1)
    for f in (ag.arap, ag.libigl_arap):
        with pytest.raises(ValueError, match="'elements' ARAP energy .* needs a tet mesh"):
            f(m, [0, 1], m.V[[0, 1]], energy="elements", iterations=1)


def test_converged_tet_arap():
    m = tet_ball(8)
    H, C = _edit(m)
    res = ag.arap(m, H, C)
    assert res.stop == "energy" and res.handle_residual < 1e-12
    plain = ag.arap(m, H, C, iterations=2000, tol=1e-12, accelerate=None)
    assert res.energies[-1] <= plain.energies[-1] * (1 + 1e-6)


def test_element_local_step_equals_the_scatter_matrix_one():
    """The elements energy's local step is made from per-tet coefficients
    (LocalStep.from_elements), with no covariance scatter matrix: the same covariances,
    rotations and b(R) as LocalStep on that matrix, bit for bit."""
    from solvers.local_step import LocalStep

    m = tet_ball(6, jitter=0.1)
    E = ag.arap_energy(m, "elements")
    assert E._CSM is None  # not made for the local step
    ref = LocalStep(E.CSM, m.m)
    U = m.V + 0.05 * np.random.default_rng(2).standard_normal(m.V.shape)
    (R1, X1), (R2, X2) = E.local_step.fit(U), ref.fit(U)
    assert np.array_equal(X1, X2) and np.array_equal(R1, R2)
    assert np.array_equal(E.local_step.rhs(R1), ref.rhs(R1))
