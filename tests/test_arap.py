"""Classic ARAP: agreement with libigl (NOTES.md §4), monotone energy, batched rotations,
factorisation reuse."""
import zlib

import numpy as np
import pytest

import arap_gle as ag
from arap_gle.methods.arap_energy import ArapEnergy
from meshdata import knight_frame, mesh
import solvers.cholesky as chol
from solvers.rotations import closest_rotations, closest_rotations_svd


@pytest.mark.parametrize("energy", ["spokes_and_rims", "spokes"])
def test_arap_matches_libigl_on_knight(energy):
    m, H, bc = knight_frame(0.3)
    ours = ag.arap(m, H, bc, energy=energy, iterations=100, tol=0, accelerate=None)  # libigl's iterations
    ref = ag.libigl_arap(m, H, bc, energy=energy, iterations=100)
    d = np.linalg.norm(ours.U - ref.U, axis=1).max() / m.bbox_diagonal
    assert d <= 1e-3  # measured 3.2e-5 (spokes and rims), 6.3e-5 (spokes)
    assert ours.energies[-1] == pytest.approx(ref.energies[-1], rel=5e-3)
    assert ours.iterations == ref.iterations == 100
    assert ours.handle_residual < 1e-12 and ref.handle_residual < 1e-9
    # it moved: not the rest pose
    assert np.linalg.norm(ours.U - m.V, axis=1).max() > 0.05 * m.bbox_diagonal


def test_energy_matches_brute_force_sum_of_terms():
    import igl
    m = mesh("decimated-knight.off")
    rng = np.random.default_rng(0)
    U = m.V + 0.01 * rng.standard_normal(m.V.shape)
    F = m.F
    C = igl.cotmatrix_entries(m.V, F)
    E = ArapEnergy(m, "spokes_and_rims")
    R, S = E.local(U)
    total = 0.0
    for e, (a, b) in enumerate([(1, 2), (2, 0), (0, 1)]):
        for c in range(3):
            res = (U[F[:, a]] - U[F[:, b]]) - np.einsum("nij,nj->ni", R[F[:, c]], m.V[F[:, a]] - m.V[F[:, b]])
            total += np.sum(C[:, e] * (res**2).sum(1))
    assert E.value(U, R, S) == pytest.approx(total, rel=1e-10)
    # rotations are optimal: perturbing them raises the energy
    R2 = closest_rotations(R + 0.05 * rng.standard_normal(R.shape))
    assert E.value(U, R2) > E.value(U, R)
    assert abs(E(m.V)) < 1e-10


@pytest.mark.parametrize("name", ["decimated-knight.off", "bumpy.off", "fertility.off"])
@pytest.mark.parametrize("energy", ["spokes_and_rims", "spokes"])
def test_energy_never_increases(name, energy):
    m = mesh(name)
    rng = np.random.default_rng(zlib.crc32(name.encode()))  # same handles every run
    for trial in range(2):
        H = rng.choice(m.n, rng.integers(2, 30), replace=False)
        C = m.V[H] + rng.normal(scale=0.1 * m.bbox_diagonal, size=(H.size, 3))
        res = ag.arap(m, H, C, energy=energy, iterations=15)
        e = np.array(res.energies)
        scale = max(abs(e).max(), 1e-300)
        assert np.all(np.diff(e) <= 1e-10 * scale), (name, trial)
        assert np.isfinite(res.U).all()


def test_rotations_batched_match_svd_including_reflections():
    rng = np.random.default_rng(1)
    X = rng.standard_normal((2000, 3, 3))           # about half have det < 0
    X[:5] = 0.0                                     # degenerate covariances
    X[5] = np.diag([1.0, 1.0, 0.0])                 # rank deficient
    R = closest_rotations(X)
    R2 = closest_rotations_svd(X)
    assert np.abs(np.linalg.det(R) - 1).max() < 1e-12
    assert np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max() < 1e-12
    ok = slice(6, None)
    assert np.abs(R[ok] - R2[ok]).max() < 1e-10
    assert np.abs(R[5] - np.eye(3)).max() < 1e-12  # rank 2: the flat-neighbourhood case
    # rank-2 covariances in any orientation, as flat neighbourhoods produce
    Q1 = closest_rotations_svd(rng.standard_normal((500, 3, 3)))
    Q2 = closest_rotations_svd(rng.standard_normal((500, 3, 3)))
    Y = Q1 @ np.diag([2.0, 0.7, 0.0]) @ Q2
    assert np.abs(closest_rotations(Y) - closest_rotations_svd(Y)).max() < 1e-10
    assert (np.linalg.det(X) < 0).sum() > 500


def test_factorisation_made_once_per_handle_set():
    m, H, bc = knight_frame(0.1)
    ag.arap(m, H, bc, iterations=2)
    _, _, bc2 = knight_frame(0.2)
    with chol.count_factorizations() as made:
        res = ag.arap(m, H, bc2, iterations=3, init=m.V)
    assert made.count == 0
    with chol.count_factorizations() as made:
        ag.arap(m, H[:-1], bc2[:-1], iterations=1)
    assert made.count == 1
    assert res.iterations == 3


def test_tol_stops_and_reports():
    m, H, bc = knight_frame(0.3)
    res = ag.arap(m, H, bc, iterations=500, tol=1e-4)
    assert res.converged and res.iterations < 500 and "tol" in res.reason
    res = ag.arap(m, H, bc, iterations=3, tol=1e-12)
    assert not res.converged and "limit" in res.reason


def test_arap_bad_init():
    m, H, bc = knight_frame(0.3)
    with pytest.raises(ValueError, match="init must have shape"):
        ag.arap(m, H, bc, init=np.zeros((3, 3)))
    bad = m.V.copy()
    bad[7] = np.nan
    with pytest.raises(ValueError, match="vertex 7"):
        ag.arap(m, H, bc, init=bad)
    with pytest.raises(ValueError, match="energy"):
        ag.arap(m, H, bc, energy="elements")


def test_parallel_rotation_fit_is_the_serial_one(monkeypatch):
    import solvers.rotations as rot
    rng = np.random.default_rng(7)
    X = rng.standard_normal((3000, 3, 3))
    X[::7, :, 2] = 0.0  # rank-2 covariances take the Jacobi fallback
    serial = closest_rotations(X)
    monkeypatch.setattr(rot, "PARALLEL_MIN", 0)
    assert np.array_equal(rot.closest_rotations(X), serial)
    assert np.abs(serial - closest_rotations_svd(X)).max() < 1e-12
