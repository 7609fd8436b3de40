"""Linear baselines against libigl and against their normal equations (NOTES.md §2)."""
import igl
import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

import arap_gle as ag
from meshdata import max_planck, mesh


def test_naive_laplacian_hard_equals_libigl_harmonic_displacements():
    m, H, bc = max_planck()
    U = ag.naive_laplacian(m, H, bc)
    ref = m.V + igl.harmonic(m.V, m.F, H, bc - m.V[H], 2)
    assert np.abs(U - ref).max() <= 1e-8 * m.bbox_diagonal
    # the biharmonic *surface* (harmonic on positions) is a different method (NOTES.md §2)
    surf = igl.harmonic(m.V, m.F, H, bc, 2)
    assert np.linalg.norm(U - surf, axis=1).max() > 0.02 * m.bbox_diagonal  # 0.048 measured


def test_gradient_hard_equals_libigl_harmonic_k1():
    m, H, bc = max_planck()
    U = ag.gradient_editing(m, H, bc)
    ref = m.V + igl.harmonic(m.V, m.F, H, bc - m.V[H], 1)
    assert np.abs(U - ref).max() <= 1e-8 * m.bbox_diagonal


@pytest.mark.parametrize("kind", ["bilaplacian", "gradient"])
@pytest.mark.parametrize("weighted", [False, True])
def test_soft_equals_normal_equations(kind, weighted):
    m = mesh("decimated-knight.off")
    rng = np.random.default_rng(3)
    H = rng.choice(m.n, 12, replace=False)
    C = m.V[H] + 0.1 * rng.standard_normal((12, 3))
    w = rng.uniform(0.5, 2.0, 12) if weighted else None
    gamma = 1e-2
    fn = ag.naive_laplacian if kind == "bilaplacian" else ag.gradient_editing
    U = fn(m, H, C, gamma=gamma, weights=w)
    L, Minv = m.L, sp.diags(1.0 / m.mass)
    Q = (L @ Minv @ L) if kind == "bilaplacian" else -L
    ww = np.ones(12) if w is None else w
    S = sp.csr_matrix((np.ones(12), (np.arange(12), H)), shape=(12, m.n))
    lhs = (S.T @ sp.diags(ww) @ S + gamma * Q).tocsc()
    f = spla.spsolve(lhs, S.T @ (ww[:, None] * (C - m.V[H])))
    assert np.abs(U - (m.V + f)).max() <= 1e-10 * m.bbox_diagonal
    # soft: handles are not on their targets
    assert np.abs(U[H] - C).max() > 1e-6


def test_bad_handles_give_clear_errors():
    m = mesh("decimated-knight.off")
    V = m.V
    with pytest.raises(ag.HandleError, match="no handles"):
        ag.naive_laplacian(m, [], np.zeros((0, 3)))
    with pytest.raises(ag.HandleError, match="out of range.*vertex 9999"):
        ag.naive_laplacian(m, [0, 9999], V[[0, 0]])
    with pytest.raises(ag.HandleError, match=r"shape \(2, 3\)"):
        ag.gradient_editing(m, [0, 1], V[[0]])
    with pytest.raises(ag.HandleError, match="non-finite target for handle #1"):
        ag.gradient_editing(m, [0, 1], [[0, 0, 0], [np.inf, 0, 0]])
    with pytest.raises(ag.HandleError, match="vertex 5 is a handle twice with conflicting targets"):
        ag.arap(m, [5, 7, 5], np.vstack([V[5], V[7], V[5] + 1]), iterations=1)
    # the same vertex twice with the same target is fine
    U = ag.naive_laplacian(m, [5, 7, 5], np.vstack([V[5], V[7], V[5]]))
    assert np.isfinite(U).all()
    with pytest.raises(ValueError, match="gamma"):
        ag.naive_laplacian(m, [0], V[[0]], gamma=-1)
    with pytest.raises(ag.HandleError, match="weights"):
        ag.naive_laplacian(m, [0, 1], V[[0, 1]], gamma=1.0, weights=[1.0, -1.0])
