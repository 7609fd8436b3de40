"""Sparse subspace blocks (solvers/sparse_blocks.py): the localised frame's products are
sparse, and give what the same functions stored dense give, to round-off."""
import numpy as np
import pytest
import scipy.sparse as sp

from arap_gle.kernels.localized import LocalWaveletKernel
from arap_gle.methods.editor import Editor
from arap_gle.mesh.shapes import icosphere
from arap_gle.study.figures import _cap_bump
from solvers import sparse_blocks as sb
from solvers.subspace import Subspace


def _problem(n=400, seed=0):
    rng = np.random.default_rng(seed)
    main = 2.0 + rng.random(n)
    A = sp.diags([-np.ones(n - 1), main, -np.ones(n - 1)], [-1, 0, 1]).tocsr()
    mass = 0.5 + rng.random(n)
    dense = rng.standard_normal((n, 7))
    # localised functions: each supported on a window of rows
    S = np.zeros((n, 11))
    for j in range(11):
        a = 30 * j
        S[a:a + 40, j] = rng.standard_normal(40)
    return A, mass, dense, S


def test_a_sparse_block_is_the_dense_one():
    A, mass, D, S = _problem()
    n = mass.size
    ref = Subspace([D, S, D[:, :2] * 0.5 + S[:, :2]], A, mass)
    sub = Subspace([D, sb.as_sparse_block(S), D[:, :2] * 0.5 + S[:, :2]], A, mass)
    assert sp.issparse(sub.blocks[1])
    scale = np.abs(ref.G).max()
    assert np.abs(sub.G - ref.G).max() <= 1e-13 * scale
    assert np.abs(sub.W - ref.W).max() <= 1e-13 * np.abs(ref.W).max()
    assert sub.rank == ref.rank
    rng = np.random.default_rng(1)
    Y = rng.standard_normal((n, 3))
    c = rng.standard_normal((sub.k, 3))
    assert np.allclose(sub.project(Y), ref.project(Y), rtol=0, atol=1e-12)
    assert np.allclose(sub.expand(c), ref.expand(c), rtol=0, atol=1e-12)
    H = np.array([3, 50, 333])
    assert np.array_equal(sub.rows(H), ref.rows(H))
    Z = rng.standard_normal((n, 2))
    e1, e2 = sub.extend(Z), ref.extend(Z)
    assert e1.rank == e2.rank and np.abs(e1.G - e2.G).max() <= 1e-13 * np.abs(e2.G).max()


def test_sparse_block_after_a_known_stiffness_block():
    """A sparse block beside a block whose stiffness is given (the handle columns' path)."""
    A, mass, D, S = _problem(seed=2)
    n = mass.size
    EH = sp.csc_matrix((np.ones(2), ([5, 200], [0, 1])), shape=(n, 2))
    X = np.asarray(sp.linalg.spsolve(A.tocsc(), EH.toarray()))
    known = {1: (EH, np.zeros((n, 0)), np.zeros((2, 0)))}
    ref = Subspace([D, X, S], A, mass, stiffness=known)
    sub = Subspace([D, X, sb.as_sparse_block(S)], A, mass, stiffness=known)
    assert np.abs(sub.G - ref.G).max() <= 1e-12 * np.abs(ref.G).max()
    assert np.abs(sub.W - ref.W).max() <= 1e-13 * np.abs(ref.W).max()


def test_weighted_drops_the_vanishing_functions():
    S = np.zeros((5, 3))
    S[0, 0], S[1:3, 1], S[4, 2] = 1.0, 2.0, 3.0
    psi = np.array([0.0, 0.5, 1.0, 1.0, 0.0])
    W = sb.weighted(sb.as_sparse_block(S), psi)
    Wd = sb.weighted(S, psi)
    assert sp.issparse(W) and W.shape == (5, 1) and Wd.shape == (5, 1)
    assert np.array_equal(W.toarray(), Wd)
    assert sb.weighted(sb.as_sparse_block(S), np.zeros(5)) is None


@pytest.fixture(scope="module")
def sphere():
    return icosphere(4)


def test_the_frame_edit_is_the_dense_frames(sphere, monkeypatch):
    """The subspace step with the frame as one sparse block (the default) gives the edit of
    the same frame stored dense and packed (before), to round-off; its block is sparse."""
    mesh = sphere
    geo, H, C, _ = _cap_bump(mesh, 0.4)
    K = LocalWaveletKernel(mesh)
    ed = Editor(mesh, K, step="subspace", handle_functions=(), lifted=0)
    res = ed.solve(H, C, iterations=8)
    blocks = ed.global_step.subspace.blocks
    assert any(sp.issparse(b) for b in blocks)
    nnz = sum(b.nnz for b in blocks if sp.issparse(b))
    assert nnz < 0.5 * mesh.n * K.frame(H).r          # not n × r
    monkeypatch.setattr(LocalWaveletKernel, "local_basis", lambda self, H: self.frame(H).Phi)
    ref = Editor(mesh, K, step="subspace", handle_functions=(), lifted=0).solve(H, C, iterations=8)
    assert res.iterations == ref.iterations
    assert np.abs(res.U - ref.U).max() <= 1e-10
    assert np.allclose(res.energies, ref.energies, rtol=1e-10, atol=0)
    assert res.handle_residual <= 1e-10
