"""The set-up of a new handle set with handle regions (issue 20): the Gram matrices of ψ·F
from the kept ones equal the direct products, the helpers of solvers/gram.py, and the
packed new blocks' Gram rows."""
import numpy as np
import pytest
import scipy.sparse as sp

from arap_gle import Editor, SpectralKernel
from solvers import gram
from solvers.gram import gram_sym, weighted_rows
from solvers.subspace import Subspace
from meshdata import mesh
from test_subspace_regions import region_edit


def _reference(builder, psi):
    """(ψF)ᵀ A (ψF) and (ψF)ᵀ M (ψF) over the whole mesh, from scratch."""
    dom = builder.domain
    X = np.hstack([psi[:, None] * np.asarray(b, dtype=np.float64) for b in builder._blocks])
    return X.T @ (dom.A @ X), X.T @ (np.asarray(dom.mass)[:, None] * X)


@pytest.fixture(scope="module")
def bumpy_step():
    m = mesh("bumpy.off")
    H, C = region_edit(m, "bend")
    ed = Editor(m, SpectralKernel(m, 40, "gradient", progress=False), step="subspace", lifted=5)
    step = ed.set_handles(H, targets=C)
    return m, ed, step


@pytest.mark.parametrize("direct", [False, True, None])
def test_weighted_gram_equals_the_direct_products(bumpy_step, direct):
    m, ed, step = bumpy_step
    b, psi = ed.subspace, step.psi
    band = (psi > 0) & (psi < 1)
    assert band.sum() >= 50 and (psi == 0).sum() >= 50   # a band and regions to test
    G0, W0 = _reference(b, psi)
    G, W, p = b._weighted_gram(psi, direct=direct)
    assert p == len(b._blocks) and G.shape == G0.shape
    tol_g, tol_w = 1e-12 * np.abs(G0).max(), 1e-12 * np.abs(W0).max()
    assert np.abs(G - G0).max() <= tol_g and np.abs(W - W0).max() <= tol_w
    assert np.array_equal(G, G.T) and np.array_equal(W, W.T)
    # the band's part matters far beyond the tolerance: ψ rounded to 0 / 1 on the band (its
    # part dropped) is far off, so the comparison above would catch a formula without it
    cut = np.where(band, np.round(psi), psi)
    G1, W1 = _reference(b, cut)
    assert np.abs(G1 - G0).max() > 1e6 * tol_g and np.abs(W1 - W0).max() > 1e6 * tol_w


def test_both_gram_paths_give_the_same_iterates_and_meet_the_regions(bumpy_step):
    """The band path and the direct path (chosen by row counts) give the same subspace
    step to round-off; hard regions met to 1e-10 of the diagonal, energy monotone."""
    m, ed, step = bumpy_step
    H, C = region_edit(m, "bend")
    out = []
    for direct in (False, True):
        e = Editor(m, ed.kernel, step="subspace", lifted=5, accelerate=None)
        orig = e.subspace._weighted_gram
        e.subspace._weighted_gram = lambda psi, direct=direct, f=orig: f(psi, direct=direct)
        r = e.solve(H, C, iterations=15, tol=0)
        assert r.handle_residual <= 1e-10 * m.bbox_diagonal
        en = np.array(r.energies)
        assert np.all(np.diff(en) <= 1e-11 * abs(en[0]))
        out.append(r.U)
    assert np.abs(out[0] - out[1]).max() <= 1e-9 * m.bbox_diagonal


def test_gram_sym_matches_numpy_for_any_slab_count(monkeypatch):
    rng = np.random.default_rng(1)
    X = rng.standard_normal((1000, 7))
    d = rng.random(1000)
    ref = X.T @ (d[:, None] * X)
    one = gram_sym(X, d)
    assert np.abs(one - ref).max() <= 1e-12 * np.abs(ref).max()
    assert np.array_equal(one, one.T)
    # float32 input, a column slice (not contiguous), no weights
    X32 = rng.standard_normal((900, 12)).astype(np.float32)
    S = X32[:, 2:9]
    ref = S.astype(np.float64).T @ S.astype(np.float64)
    assert np.abs(gram_sym(S) - ref).max() <= 1e-12 * np.abs(ref).max()
    # slabs: the same sums whatever the pool size
    monkeypatch.setattr(gram, "SLAB", 128)
    a = gram_sym(X, d)
    monkeypatch.setattr(gram, "_POOL", 1)
    b = gram_sym(X, d)
    assert np.array_equal(a, b) and np.abs(a - X.T @ (d[:, None] * X)).max() <= 1e-12 * np.abs(a).max()
    with pytest.raises(ValueError, match="weights"):
        gram_sym(X, -d)


def test_weighted_rows_matches_scipy_for_any_thread_count():
    import numba
    m = mesh("bumpy.off")
    A = sp.csr_matrix(m.A)
    rng = np.random.default_rng(2)
    F64 = rng.standard_normal((m.n, 9))
    F32 = rng.standard_normal((m.n, 11)).astype(np.float32)
    blocks = [F64[:, 1:7], F32, np.asfortranarray(F64[:, :3])]
    w = rng.random(m.n)
    rows = np.sort(rng.choice(m.n, 300, replace=False))
    full = np.hstack([np.asarray(b, dtype=np.float64) for b in blocks])
    ref = np.asarray(A @ (w[:, None] * full))[rows]
    got = weighted_rows(A, rows, w, blocks)
    assert np.abs(got - ref).max() <= 1e-12 * np.abs(ref).max()
    old = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        assert np.array_equal(weighted_rows(A, rows, w, blocks), got)
    finally:
        numba.set_num_threads(old)


def test_packed_new_blocks_gram_equals_the_per_block_products():
    """Subspace(packed=) forms the new blocks' Gram rows in one pass (blocks nonzero on few
    rows over their support only): equal to the per-block products to round-off."""
    m = mesh("bumpy.off")
    rng = np.random.default_rng(4)
    n = m.n
    F = [rng.standard_normal((n, 6)), rng.standard_normal((n, 3))]
    local = np.zeros((n, 2))
    near = np.argsort(m.V[:, 1])[:n // 10]                 # a block nonzero on 10 % of rows
    local[near] = rng.standard_normal((near.size, 2))
    wide = rng.standard_normal((n, 4))
    P = np.empty((n, 15))
    for a, blk in zip((0, 6, 9, 11), F + [local, wide]):
        P[:, a:a + blk.shape[1]] = blk
    blocks = [P[:, :6], P[:, 6:9], P[:, 9:11], P[:, 11:]]
    X = P[:, :9]
    gram0 = (X.T @ (m.A @ X), X.T @ (m.mass[:, None] * X), 2)
    a = Subspace(blocks, m.A, m.mass, gram=gram0, packed=P)
    b = Subspace(blocks, m.A, m.mass, gram=gram0)
    ref_g = P.T @ (m.A @ P)
    ref_w = P.T @ (m.mass[:, None] * P)
    for S in (a, b):
        assert np.abs(S.G - ref_g).max() <= 1e-12 * np.abs(ref_g).max()
        assert np.abs(S.W - ref_w).max() <= 1e-12 * np.abs(ref_w).max()
    assert np.abs(a.G - b.G).max() <= 1e-13 * np.abs(ref_g).max()


def test_row_grams_match_numpy_for_any_slab_count(monkeypatch):
    m = mesh("bumpy.off")
    A = sp.csr_matrix(m.A)
    rng = np.random.default_rng(5)
    blocks = [rng.standard_normal((m.n, 5)), rng.standard_normal((m.n, 3)).astype(np.float32)]
    F = np.hstack([np.asarray(b, dtype=np.float64) for b in blocks])
    rows = np.sort(rng.choice(m.n, 700, replace=False))
    u, w, d = rng.random(700), rng.random(m.n), rng.random(700)
    Gr = (u[:, None] * F[rows]).T @ np.asarray(A @ (w[:, None] * F))[rows]
    Wr = F[rows].T @ (d[:, None] * F[rows])
    G, W = gram.row_grams(A, rows, u, w, d, blocks)
    assert np.abs(G - Gr).max() <= 1e-12 * np.abs(Gr).max()
    assert np.abs(W - Wr).max() <= 1e-12 * np.abs(Wr).max() and np.array_equal(W, W.T)
    monkeypatch.setattr(gram, "ROW_SLAB", 100)
    G2, W2 = gram.row_grams(A, rows, u, w, d, blocks)
    monkeypatch.setattr(gram, "_POOL", 1)
    G3, W3 = gram.row_grams(A, rows, u, w, d, blocks)
    assert np.array_equal(G2, G3) and np.array_equal(W2, W3)
    assert np.abs(G2 - Gr).max() <= 1e-12 * np.abs(Gr).max()


def test_blocks_without_columns_make_empty_grams_silently(capfd):
    """A block set with no columns (a local frame's subspace with lifted = 0 and no handle
    functions): BLAS syrk refused its leading dimension of 0 and printed "On entry to DSYRK
    parameter number 7 had an illegal value" (8 times in `figure scale` at 164k)."""
    import scipy.sparse as sp

    from solvers.gram import gram_sym, row_grams

    A = sp.random(8, 8, density=0.4, random_state=1, format="csr")
    assert gram_sym(np.zeros((5, 0))).shape == (0, 0)
    G, W = row_grams(A, np.array([1, 4]), np.ones(2), np.ones(8), np.ones(2), [np.zeros((8, 0))])
    assert G.shape == W.shape == (0, 0)
    assert "DSYRK" not in capfd.readouterr().err
