"""The fused local step (solvers/local_step.py) and the quaternion rotation fit
(solvers/rotation_kernels.py) against their definitions: scipy's products with the
covariance scatter matrix and the SVD."""
import numpy as np
import pytest
import scipy.sparse as sp

import arap_gle as ag
from arap_gle.methods.arap_energy import ArapEnergy
from arap_gle.methods.roi_energy import RoiArapEnergy
from solvers import local_step as ls
from solvers import rotations as rot
from solvers.local_step import LocalStep, csr_quadratic
from solvers.rotations import closest_rotations, closest_rotations_svd

from meshdata import mesh


def _deformed(m, seed=0):
    rng = np.random.default_rng(seed)
    Q = closest_rotations_svd(rng.standard_normal((1, 3, 3)))[0]
    return (m.V * [1.3, 1.0, 0.8]) @ Q.T + 0.01 * m.bbox_diagonal * rng.standard_normal(m.V.shape)


@pytest.mark.parametrize("name", ["decimated-knight.off", "bumpy.off"])
@pytest.mark.parametrize("energy", ["spokes_and_rims", "spokes"])
def test_fused_local_step_is_the_scatter_matrix_products(name, energy):
    m = mesh(name)
    E = ArapEnergy(m, energy)
    U = _deformed(m)
    R, S = E.local(U)
    S_ref = (E.CSM @ U).reshape(3, m.n, 3)
    assert np.abs(S - S_ref).max() <= 1e-13 * np.abs(S_ref).max()
    assert np.abs(R - closest_rotations_svd(S_ref.transpose(1, 2, 0))).max() < 1e-12
    Rt = np.ascontiguousarray(R.transpose(2, 0, 1)).reshape(3 * m.n, 3)
    b_ref = (E.CSM.T @ Rt) / E.c
    assert np.abs(E.rhs(R) - b_ref).max() <= 1e-13 * np.abs(b_ref).max()
    value_ref = (E.c * float(np.sum(U * (m.A @ U))) + E._const
                 - 2.0 * float(np.einsum("rba,arb->", R, S_ref)))
    assert E.value(U, R, S) == pytest.approx(value_ref, rel=1e-12, abs=1e-12)
    # a covariance stack in the old layout (not the fused view) gives the same value
    assert E.value(U, R, np.ascontiguousarray(S)) == pytest.approx(value_ref, rel=1e-12, abs=1e-12)


def test_roi_local_step_rows_are_the_roi_rows():
    m = mesh("decimated-knight.off")
    roi = ag.ROI.grow(m, [int(np.argmax(m.V[:, 1]))], 4)
    E = RoiArapEnergy(roi)
    x = _deformed(m)[roi.vertices]
    R, S = E.local(x)
    S_ref = (E.CSM @ E.positions(x)).reshape(3, E.nRB, 3)
    assert np.abs(S - S_ref).max() <= 1e-13 * np.abs(S_ref).max()
    Rt = np.ascontiguousarray(R.transpose(2, 0, 1)).reshape(3 * E.nRB, 3)
    b_ref = (E.CSM.T.tocsr()[:E.nR] @ Rt) / E.c - E.fixed_rhs
    assert E.rhs(R).shape == (roi.n, 3)
    assert np.abs(E.rhs(R) - b_ref).max() <= 1e-13 * np.abs(b_ref).max()


def test_parallel_kernels_equal_the_serial_ones(monkeypatch):
    """Bit for bit: every row is one thread's, so results do not depend on the threads."""
    m = mesh("bumpy.off")
    E = ArapEnergy(m)
    U = _deformed(m, 3)
    step = LocalStep(E.CSM, m.n)
    monkeypatch.setattr(ls, "PARALLEL_MIN", 10 ** 9)
    R1, X1 = step.fit(U)
    b1, q1 = step.rhs(R1), csr_quadratic(sp.csr_matrix(m.A), U)
    monkeypatch.setattr(ls, "PARALLEL_MIN", 0)
    R2, X2 = step.fit(U)
    assert np.array_equal(R1, R2) and np.array_equal(X1, X2)
    assert np.array_equal(step.rhs(R2), b1)
    assert csr_quadratic(sp.csr_matrix(m.A), U) == q1


def test_local_step_checks_shapes():
    m = mesh("decimated-knight.off")
    step = ArapEnergy(m).local_step
    with pytest.raises(ValueError, match="U has shape"):
        step.fit(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="R has shape"):
        step.rhs(np.zeros((2, 3, 3)))
    with pytest.raises(ValueError, match="3·n_rot"):
        LocalStep(sp.csr_matrix((4, 5)), 2)


def _quaternion_rotation(q):
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([[w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z]])


@pytest.mark.parametrize("k", range(4))
def test_quaternion_fit_every_adjugate_column(k):
    """Rotations whose quaternion is dominated by each component in turn take each of the
    four adjugate columns; with a stretch, a reflection and a flat (rank-2) factor."""
    rng = np.random.default_rng(k)
    qs = 0.3 * rng.standard_normal((200, 4))
    qs[:, k] = np.sign(qs[:, k] + 1e-300) * (1.0 + np.abs(qs[:, k]))
    Q = np.array([_quaternion_rotation(q) for q in qs])
    P = closest_rotations_svd(rng.standard_normal((200, 3, 3)))
    for sig in ([3.0, 2.0, 1.0], [2.0, 1.0, -0.5], [1.5, 1.0, 0.0]):
        X = Q @ (P @ np.diag(sig) @ P.transpose(0, 2, 1))   # X = Q · symmetric
        R = closest_rotations(X)
        if min(sig) >= 0:
            assert np.abs(R - Q).max() < 1e-13
        assert np.abs(R - closest_rotations_svd(X)).max() < 1e-12
        assert np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max() < 1e-14
        assert np.abs(np.linalg.det(R) - 1.0).max() < 1e-14


def test_quaternion_fit_is_as_accurate_as_the_svd():
    """Optimality means RᵀX symmetric: the refined quaternion fit is at least as close to
    that as the SVD on ARAP covariances, and agrees with the polar iteration."""
    m = ag.shapes.icosphere(4)
    E = ArapEnergy(m)
    _, S = E.local(_deformed(m, 5))
    X = np.ascontiguousarray(S.transpose(1, 2, 0))

    def skew(R):
        Y = np.einsum("nji,njk->nik", R, X)
        return np.abs(Y - Y.transpose(0, 2, 1)).max() / np.abs(X).max()
    Rq, Rp, Rs = closest_rotations(X), closest_rotations(X, method="polar"), closest_rotations_svd(X)
    assert skew(Rq) <= max(skew(Rs), 1e-15)
    assert np.abs(Rq - Rp).max() < 1e-13
    with pytest.raises(ValueError, match="rotation method"):
        closest_rotations(X, method="svd")


def test_ill_separated_matrices_leave_the_quaternion_fit():
    """Near rank 1 the top eigenvalue of Horn's matrix is not separated: those go to the
    polar iteration / Jacobi fit / SVD and still give the SVD's rotation."""
    rng = np.random.default_rng(11)
    Q1 = closest_rotations_svd(rng.standard_normal((300, 3, 3)))
    Q2 = closest_rotations_svd(rng.standard_normal((300, 3, 3)))
    X = Q1 @ np.diag([2.0, 1e-3, 1e-4]) @ Q2
    from solvers import rotation_kernels as rk
    out = np.empty((3, 3))
    assert not any(rk._quat_one(x, out) for x in X)   # all of them leave the quaternion fit
    Y = Q1 @ np.diag([2.0, 1.0, 0.5]) @ Q2
    assert all(rk._quat_one(y, out) for y in Y)       # well separated ones stay
    R = closest_rotations(X)
    assert np.abs(R - closest_rotations_svd(X)).max() < 1e-9
    assert np.abs(R - rot.closest_rotations(X, method="polar")).max() < 1e-9


def test_openmp_spin_count_is_set_unless_the_user_did():
    """numba's parallel passes need their workers awake between passes (solvers/threads.py):
    importing solvers sets libgomp's spin count before any parallel loop runs, and keeps a
    value the user set."""
    import os
    import subprocess
    import sys
    code = "import os, solvers; print(os.environ['GOMP_SPINCOUNT'])"
    env = {k: v for k, v in os.environ.items() if k != "GOMP_SPINCOUNT"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "300000"
    out = subprocess.run([sys.executable, "-c", code], env={**env, "GOMP_SPINCOUNT": "7"},
                         capture_output=True, text=True, check=True).stdout.strip()
    assert out == "7"


def test_row_blocks_with_different_patterns():
    """A scatter matrix whose three row blocks do not share a pattern (zeros dropped from
    one) takes the general regrouping and gives the same products."""
    m = mesh("decimated-knight.off")
    E = ArapEnergy(m)
    CSM = sp.csr_matrix(E.CSM, copy=True)
    lo, hi = CSM.indptr[m.n], CSM.indptr[2 * m.n]
    CSM.data[lo:hi:5] = 0.0
    CSM.eliminate_zeros()
    step = LocalStep(CSM, m.n)
    assert step.nnz == E.local_step.nnz  # the union of the patterns: the same pairs
    U = _deformed(m, 9)
    R, X = step.fit(U)
    S_ref = (CSM @ U).reshape(3, m.n, 3)
    assert np.abs(X - S_ref.transpose(1, 2, 0)).max() <= 1e-13 * np.abs(S_ref).max()
    Rt = np.ascontiguousarray(R.transpose(2, 0, 1)).reshape(3 * m.n, 3)
    b_ref = CSM.T @ Rt
    assert np.abs(step.rhs(R) - b_ref).max() <= 1e-13 * np.abs(b_ref).max()


def test_measured_choice_runs_both_variants_with_equal_results(monkeypatch):
    """The pass choice (serial or parallel, by measurement) times both variants and hands
    back the same bits whichever runs; ``FORCE`` pins one."""
    m = mesh("bumpy.off")
    E = ArapEnergy(m)
    U = _deformed(m, 3)
    monkeypatch.setattr(ls, "PARALLEL_MIN", 0)
    out = {}
    for force in ("serial", "parallel"):
        monkeypatch.setattr(ls, "FORCE", force)
        step = LocalStep(E.CSM, m.n)
        R, X = step.fit(U)
        out[force] = (R, X, step.rhs(R))
    monkeypatch.setattr(ls, "FORCE", None)
    step = LocalStep(E.CSM, m.n)
    for _ in range(12):
        R, X = step.fit(U)
        b = step.rhs(R)
        for a, c in zip((R, X, b), out["serial"]):
            assert np.array_equal(a, c)
    assert all(np.array_equal(a, c) for a, c in zip(out["serial"], out["parallel"]))
    choice = step._choices["fit"]
    assert choice.seen[0] >= 2 and choice.seen[1] >= 2 and choice.calls == 12
