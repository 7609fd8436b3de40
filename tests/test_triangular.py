"""Forward solves along the elimination tree (solvers.triangular), without CHOLMOD.

``L`` comes from ``np.linalg.cholesky`` of a permuted grounded grid Laplacian, stored on
the symbolic pattern of its Cholesky factor; the solves are compared with SciPy's
``spsolve_triangular`` and with dense inverses. No test here imports scikit-sparse.
"""
from __future__ import annotations

import sys

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.linalg import spsolve_triangular

from solvers import cholesky as chol
from solvers.triangular import LowerFactor, lower_cholesky


@pytest.fixture(autouse=True)
def _no_sksparse(monkeypatch):
    """Any import of scikit-sparse during a test fails (the code under test must not need
    it); CHOLMOD is hidden for the duration."""
    monkeypatch.setenv("ARAP_GLE_NO_CHOLMOD", "1")
    monkeypatch.setitem(sys.modules, "sksparse", None)
    monkeypatch.setitem(sys.modules, "sksparse.cholmod", None)


def grid_laplacian(nx, ny):
    """5-point Laplacian of an nx × ny grid, grounded at vertex 0 (SPD)."""
    def path(k):
        return sp.diags([-np.ones(k - 1), 2 * np.ones(k), -np.ones(k - 1)], [-1, 0, 1])
    Q = sp.kron(sp.identity(ny), path(nx)) + sp.kron(path(ny), sp.identity(nx))
    Q = sp.lil_matrix(Q)
    Q[0, 0] += 1.0
    return sp.csc_matrix(Q)


def symbolic_cholesky_pattern(A):
    """Boolean pattern of the Cholesky factor of ``A`` (dense, lower), by the column
    recurrence ``struct(L_j) = struct(A_{j:, j}) ∪ ⋃_{children c} struct(L_c) \\ {c}``."""
    n = A.shape[0]
    P = np.tril(A.toarray() != 0)
    parent = np.full(n, -1)
    for j in range(n):
        for c in np.flatnonzero(parent == j):
            P[j:, j] |= P[j:, c]
        below = np.flatnonzero(P[j + 1:, j])
        if below.size:
            parent[j] = j + 1 + below[0]
    return P


@pytest.fixture(scope="module")
def problem():
    Q = grid_laplacian(17, 13)  # 221 rows
    n = Q.shape[0]
    perm = np.random.default_rng(3).permutation(n)
    Qp = Q[perm][:, perm]
    Ld = np.linalg.cholesky(Qp.toarray())
    pattern = symbolic_cholesky_pattern(Qp)
    assert np.all(Ld[~pattern] == 0)  # the symbolic pattern holds every nonzero
    rows, cols = np.nonzero(pattern)
    L = sp.csc_matrix((Ld[rows, cols], (rows, cols)), shape=(n, n))  # structural zeros kept
    return Q, perm, L


def test_forward_unit_matches_spsolve_triangular(problem):
    Q, perm, L = problem
    n = Q.shape[0]
    lf = LowerFactor(L, perm)
    rows = np.array([0, 5, 17, 100, 220, 37])
    Y = lf.forward_unit(rows)
    assert sp.issparse(Y) and Y.shape == (n, rows.size)
    E = np.zeros((n, rows.size))
    E[rows, np.arange(rows.size)] = 1.0
    ref = spsolve_triangular(L.tocsr(), E[perm], lower=True)
    np.testing.assert_allclose(Y.toarray(), ref, rtol=0, atol=1e-12 * np.abs(ref).max())
    # column k lives on the elimination-tree path of iperm[rows[k]]
    for k, h in enumerate(rows):
        path, p = [], lf.iperm[h]
        while p >= 0:
            path.append(p)
            p = lf.parent[p]
        assert set(Y[:, k].indices) <= set(path)


def test_forward_unit_in_chunks_and_empty(problem):
    Q, perm, L = problem
    lf = LowerFactor(L, perm)
    rows = np.arange(0, Q.shape[0], 2)
    whole = lf.forward_unit(rows).toarray()
    lf.chunk = 7  # several chunks must give the same columns
    np.testing.assert_array_equal(lf.forward_unit(rows).toarray(), whole)
    assert lf.forward_unit([]).shape == (Q.shape[0], 0)


def test_forward_dense_matches_spsolve_triangular(problem):
    Q, perm, L = problem
    n = Q.shape[0]
    lf = LowerFactor(L, perm)
    B = np.random.default_rng(0).standard_normal((n, 3))
    ref = spsolve_triangular(L.tocsr(), B[perm], lower=True)
    np.testing.assert_allclose(lf.forward(B), ref, rtol=0, atol=1e-12 * np.abs(ref).max())
    np.testing.assert_allclose(lf.forward(B[:, 0]), ref[:, 0], rtol=0, atol=1e-12 * np.abs(ref).max())
    # and L^{-1} P solves Q: Q^{-1} b = Pᵀ L^{-T} (L^{-1} P b)
    y = lf.forward(B[:, 1])
    x = np.empty(n)
    x[perm] = spsolve_triangular(L.T.tocsr(), y, lower=False)
    np.testing.assert_allclose(Q @ x, B[:, 1], atol=1e-10)


def test_inverse_block_matches_the_dense_inverse(problem):
    Q, perm, L = problem
    lf = LowerFactor(L, perm)
    H = np.array([220, 3, 64, 65, 150])
    B = lf.inverse_block(H)
    ref = np.linalg.inv(Q.toarray())[np.ix_(H, H)]
    np.testing.assert_allclose(B, ref, rtol=0, atol=1e-12 * np.abs(ref).max())
    assert np.array_equal(B, B.T)


def test_pattern_that_is_not_a_cholesky_factors_is_refused():
    # column 0 reaches rows 1 and 2, column 1 (its etree parent) does not reach row 2:
    # a forward solve from row 0 would touch row 2 off the etree path
    L = sp.csc_matrix(np.array([[2.0, 0, 0], [1.0, 1.0, 0], [1.0, 0, 1.0]]))
    with pytest.raises(ValueError, match="Cholesky factor"):
        LowerFactor(L, np.arange(3))
    with pytest.raises(ValueError, match="lower triangular"):
        LowerFactor(sp.csc_matrix(np.array([[1.0, 1.0], [0, 1.0]])), np.arange(2))
    with pytest.raises(ValueError, match="permutation"):
        LowerFactor(sp.identity(3, format="csc"), [0, 0, 1])
    # the same L with its structural zero stored is fine
    rows, cols = np.array([0, 1, 2, 1, 2, 2]), np.array([0, 0, 0, 1, 1, 2])
    vals = np.array([2.0, 1.0, 1.0, 1.0, 0.0, 1.0])
    lf = LowerFactor(sp.csc_matrix((vals, (rows, cols)), shape=(3, 3)), np.arange(3))
    Ld = np.array([[2.0, 0, 0], [1.0, 1.0, 0], [1.0, 0, 1.0]])
    np.testing.assert_allclose(lf.forward_unit([0]).toarray()[:, 0], np.linalg.solve(Ld, [1.0, 0, 0]))


def test_lower_cholesky_is_none_without_cholmod(problem, monkeypatch):
    monkeypatch.setenv("ARAP_GLE_NO_QDLDL", "1")  # and without qdldl
    Q, _, _ = problem
    with chol.count_factorizations() as c:
        assert lower_cholesky(Q) is None
    assert c.count == 0


def test_count_factorizations_nests():
    Q = grid_laplacian(4, 3)
    with chol.count_factorizations() as outer:
        chol.cholesky(Q, backend="superlu")
        with chol.count_factorizations() as inner:
            chol.cholesky(Q, backend="superlu")
            chol.Factor(Q, backend="superlu")
        chol.cholesky(Q, backend="superlu")
    with chol.count_factorizations() as after:
        chol.cholesky(Q, backend="superlu")  # after the blocks: counted by neither of them
    assert (outer.count, inner.count, after.count) == (4, 2, 1) and int(outer) == 4
    assert "superlu" in chol.available_backends() and "cholmod" not in chol.available_backends()
