"""The fast paths on the README's set-up (no CHOLMOD: qdldl's LDLᵀ) give what CHOLMOD gives.

Every quantity is computed with CHOLMOD hidden (``ARAP_GLE_NO_CHOLMOD=1``: qdldl), with
neither (``ARAP_GLE_NO_QDLDL=1`` too: SuperLU / back-substitution) and, when scikit-sparse
is installed, with CHOLMOD, and compared to round-off; the factors against dense inverses
and eigenvalue counts. No timing is asserted.
"""
from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

import arap_gle as ag
from solvers import backends
from solvers.cholesky import FactorizationError, count_factorizations
from solvers.ldlt import ShiftedLDLT, SingularShift
from solvers.triangular import LowerCholesky, lower_cholesky, qdldl_factors, unit_ldlt_solve

pytest.importorskip("qdldl")

CHOLMOD = backends._importable("sksparse.cholmod")
SETUPS = ["qdldl", "neither"] + (["cholmod"] if CHOLMOD else [])


def _setup(monkeypatch, which):
    """Make the environment of one set-up: ``qdldl`` (the README's), ``neither`` or ``cholmod``."""
    monkeypatch.setenv("ARAP_GLE_NO_CHOLMOD", "0" if which == "cholmod" else "1")
    monkeypatch.setenv("ARAP_GLE_NO_QDLDL", "1" if which == "neither" else "0")
    assert backends.factor_backend() == {"qdldl": "qdldl", "cholmod": "cholmod", "neither": None}[which]


def grid_laplacian(nx, ny, ground=True):
    def path(k):
        return sp.diags([-np.ones(k - 1), 2 * np.ones(k), -np.ones(k - 1)], [-1, 0, 1])
    Q = sp.kron(sp.identity(ny), path(nx)) + sp.kron(path(ny), sp.identity(nx))
    if ground:
        Q = Q + sp.csc_matrix(([1.0], ([0], [0])), shape=Q.shape)
    return sp.csc_matrix(Q)


# ------------------------------------------------------------------ which backend
def test_environment_decides_and_the_summary_says_so(monkeypatch):
    _setup(monkeypatch, "qdldl")
    assert backends.has_qdldl() and not backends.has_cholmod()
    s = backends.backend_summary()
    assert "K[H, H] factor: qdldl" in s and "LDLᵀ inertia: qdldl" in s and "CHOLMOD: no" in s
    _setup(monkeypatch, "neither")
    s = backends.backend_summary()
    assert "K[H, H] factor: none (back-substitution)" in s and "LDLᵀ inertia: SuperLU" in s
    from arap_gle.bench.harness import backend_label, backends as bench_backends
    assert bench_backends() == s and backend_label() == "SuperLU (neither)"


# ------------------------------------------------------------------ the lower factor
def test_qdldl_lower_factor_is_a_cholesky_factor(monkeypatch):
    _setup(monkeypatch, "qdldl")
    Q = grid_laplacian(13, 11)
    with count_factorizations() as c:
        lc = lower_cholesky(Q)
    assert c.count == 1 and lc.backend == "qdldl"
    L = sp.csc_matrix((lc._dx, lc._ix, lc._ip), shape=Q.shape)
    P = Q[lc.perm][:, lc.perm]
    assert abs(L @ L.T - P).max() <= 1e-13 * abs(Q).max()       # P Q Pᵀ = L Lᵀ
    H = np.array([3, 40, 77, 100, 142])
    Qi = np.linalg.inv(Q.toarray())
    np.testing.assert_allclose(lc.inverse_block(H), Qi[np.ix_(H, H)], rtol=0, atol=1e-13 * abs(Qi).max())
    X = np.random.default_rng(1).standard_normal((Q.shape[0], 3))
    Y = lc.forward(X)          # L^{-1} P X: ‖Y‖² = Xᵀ Q^{-1} X
    np.testing.assert_allclose(Y.T @ Y, X.T @ Qi @ X, rtol=1e-11)


def test_qdldl_lower_factor_refuses_what_is_not_spd(monkeypatch):
    _setup(monkeypatch, "qdldl")
    Q = grid_laplacian(5, 4) - 1.5 * sp.identity(20, format="csc")  # indefinite, positive diagonal
    with pytest.raises(FactorizationError, match="not positive definite"):
        LowerCholesky(Q)
    with pytest.raises(FactorizationError, match="non-positive diagonal"):
        LowerCholesky(-grid_laplacian(3, 3))
    A = ag.shapes.icosphere(2).A  # singular: the constants are its null space
    with pytest.raises(FactorizationError, match="singular"):
        LowerCholesky(A)


@pytest.mark.skipif(not CHOLMOD, reason="the comparison needs scikit-sparse")
def test_qdldl_and_cholmod_give_the_same_inverse_block(monkeypatch):
    Q = grid_laplacian(40, 30)
    H = np.arange(0, 1200, 37)
    _setup(monkeypatch, "qdldl")
    a = LowerCholesky(Q).inverse_block(H)
    _setup(monkeypatch, "cholmod")
    b = LowerCholesky(Q).inverse_block(H)
    assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max()


# ------------------------------------------------------------------ the LDLᵀ inertia
def test_unit_ldlt_solve_and_inertia_by_sylvester(monkeypatch):
    S = grid_laplacian(9, 7, ground=False)
    lam = np.linalg.eigvalsh(S.toarray())
    for sigma in (-0.3, 0.05, 1.234, 3.3, 7.9):
        Lu, d, perm = qdldl_factors(S - sigma * sp.identity(S.shape[0]))
        assert int(np.sum(d < 0)) == int(np.sum(lam < sigma))
        b = np.random.default_rng(0).standard_normal((S.shape[0], 2))
        x = unit_ldlt_solve(Lu, d, perm, b)
        np.testing.assert_allclose((S - sigma * sp.identity(S.shape[0])) @ x, b, atol=1e-9)
    _setup(monkeypatch, "qdldl")
    f = ShiftedLDLT(S)
    assert f.backend == "qdldl"
    for sigma in (0.05, 2.5, 5.01):
        solve, n_neg = f.factor(sigma)
        assert n_neg == int(np.sum(lam < sigma)) and not f.fallbacks
        b = np.arange(S.shape[0], dtype=float)
        np.testing.assert_allclose(f.matrix(sigma) @ solve(b), b, atol=1e-8 * np.abs(b).max())


def test_inertia_falls_back_to_superlu_when_qdldl_breaks_down(monkeypatch):
    _setup(monkeypatch, "qdldl")
    S = grid_laplacian(6, 5, ground=False)
    lam = np.linalg.eigvalsh(S.toarray())
    f = ShiftedLDLT(S)
    import solvers.triangular as tri

    def broken(Q):
        raise RuntimeError("Input matrix is not quasi-definite, factor_status = -1")
    monkeypatch.setattr(tri, "qdldl_factors", broken)
    solve, n_neg = f.factor(1.1)
    assert n_neg == int(np.sum(lam < 1.1))
    assert f.fallbacks == [(1.1, "qdldl: Input matrix is not quasi-definite, factor_status = -1")]
    b = np.ones(S.shape[0])
    np.testing.assert_allclose(f.matrix(1.1) @ solve(b), b, atol=1e-9)


def test_a_real_breakdown_is_refused_with_both_reasons(monkeypatch):
    _setup(monkeypatch, "qdldl")
    S = sp.csc_matrix(np.array([[0.0, 1.0], [1.0, 0.0]]))  # nonsingular, zero pivot in any order
    f = ShiftedLDLT(S)
    with pytest.raises(SingularShift, match="qdldl: .*; SuperLU: "):
        f.factor(0.0)
    assert len(f.fallbacks) == 1 and f.fallbacks[0][0] == 0.0
    solve, n_neg = f.factor(0.5)   # eigenvalues ±1: one below 0.5
    assert n_neg == 1


# ------------------------------------------------------------------ the same quantities
def _roi_handle_change(which, monkeypatch):
    _setup(monkeypatch, which)
    m = ag.shapes.icosphere(4)
    cap = np.flatnonzero(m.V[:, 2] < -0.8)
    roi = ag.ROI.complement(m, cap)
    ed = ag.Editor(m, roi=roi, accelerate=None)
    top = np.flatnonzero(m.V[:, 2] > 0.7)
    H1, H2 = top[::5][:12], top[2::5][:12]
    C1, C2 = m.V[H1] + [0, 0, 0.2], m.V[H2] + [0.1, 0, 0.25]
    U = ed.solve(H1, C1, iterations=3, tol=0).U
    ed.reset()
    out = ed.solve(H2, C2, iterations=3, tol=0, init=U)
    return out.U, ed.kernel.local.blocks_from_factor


def test_roi_handle_set_change_is_the_same_on_every_set_up(monkeypatch):
    res = {w: _roi_handle_change(w, monkeypatch) for w in SETUPS}
    U0, blocks = res["qdldl"]
    assert blocks >= 1                      # K[H, H] from qdldl's factor, not from columns
    assert res["neither"][1] == 0           # back-substitution
    for w in SETUPS:
        assert np.abs(res[w][0] - U0).max() <= 1e-10, w


def test_eigenpairs_are_the_same_on_every_set_up(monkeypatch):
    from solvers.eigen import smallest_eigenpairs
    m = ag.shapes.icosphere(4)
    out = {}
    for w in SETUPS:
        _setup(monkeypatch, w)
        info = {}
        lam, Phi = smallest_eigenpairs(m.A, m.M, 60, method="bands", info=info)
        assert info["backend"] == {"qdldl": "qdldl", "neither": "superlu", "cholmod": "cholmod"}[w]
        out[w] = lam
        R = m.A @ Phi - (m.M @ Phi) * lam
        assert np.linalg.norm(R, axis=0).max() <= 1e-8 * lam.max()
    for w in SETUPS:
        assert np.abs(out[w] - out["qdldl"]).max() <= 1e-10 * out["qdldl"].max(), w
