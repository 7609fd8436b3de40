"""The region subspace's products with ψ applied in place (issue 20 at scale): the
handle-independent blocks F are never copied per handle set (``Subspace(weight=)``), and
``Bᵀ Y = Fᵀ(ψ∘Y)``, ``B c = ψ∘(F c)``, ``B_H = ψ_H F_H`` equal the products of the formed
``ψ∘F``; the one-pass kernels (solvers/block_passes.py) give the same bits serial and
parallel for any thread count."""
import numba
import numpy as np
import pytest
import scipy.sparse as sp

from arap_gle import Editor, SpectralKernel
from solvers import block_passes, local_step
from solvers.block_passes import Blocks
from solvers.subspace import Subspace
from meshdata import mesh
from test_subspace_regions import region_edit


@pytest.fixture(scope="module")
def bumpy_region():
    m = mesh("bumpy.off")
    H, C = region_edit(m, "bend")
    ed = Editor(m, SpectralKernel(m, 40, "gradient", progress=False), step="subspace", lifted=5,
                accelerate=None)
    step = ed.set_handles(H, targets=C)
    return m, ed, step


def _formed(builder, S, psi):
    """B with ψ∘F formed from the builder's own blocks (independent of the subspace's code)."""
    q = len(builder._blocks)
    return np.hstack([psi[:, None] * np.asarray(b, dtype=np.float64) for b in builder._blocks]
                     + [np.asarray(b.toarray() if sp.issparse(b) else b, dtype=np.float64)
                        for b in S.stored[q:]])


def test_weighted_products_equal_the_formed_basis(bumpy_region):
    m, ed, step = bumpy_region
    S, psi, bld = step.subspace, step.psi, ed.subspace
    assert S.weighted == len(bld._blocks) and psi is not None
    # F is read where it is: the builder's arrays, not a per-handle-set copy
    assert all(a is b for a, b in zip(S.stored, bld._weighted_blocks()))
    B = _formed(bld, S, psi)
    rng = np.random.default_rng(0)
    Y, c = rng.standard_normal((m.n, 3)), rng.standard_normal((S.k, 3))
    H = np.flatnonzero((psi > 0) & (psi < 1))[:40]          # rows in the band: 0 < ψ < 1
    ref_p, ref_e, ref_r = B.T @ Y, B @ c, B[H]
    for got, ref in ((S.project(Y), ref_p), (S.expand(c), ref_e), (S.rows(H), ref_r)):
        assert np.abs(got - ref).max() <= 1e-12 * np.abs(ref).max()
    # two right-hand sides (a planar step) and six (an enrichment's [A Z | M Z])
    for w in (2, 6):
        Yw, cw = rng.standard_normal((m.n, w)), rng.standard_normal((S.k, w))
        assert np.abs(S.project(Yw) - B.T @ Yw).max() <= 1e-12 * np.abs(B.T @ Yw).max()
        assert np.abs(S.expand(cw) - B @ cw).max() <= 1e-12 * np.abs(B @ cw).max()
    # the comparison can fail: without ψ the products are far off
    B0 = np.hstack([np.asarray(b, dtype=np.float64) for b in S.stored])
    assert np.abs(B0.T @ Y - ref_p).max() > 1e6 * 1e-12 * np.abs(ref_p).max()
    assert np.abs(B0 @ c - ref_e).max() > 1e6 * 1e-12 * np.abs(ref_e).max()
    # the Gram matrices of the subspace are those of the formed basis
    G, W = B.T @ (m.A @ B), B.T @ (m.mass[:, None] * B)
    assert np.abs(S.G - G).max() <= 1e-10 * np.abs(G).max()
    assert np.abs(S.W - W).max() <= 1e-10 * np.abs(W).max()
    # materialised blocks (inspection) are the formed ones
    assert np.abs(np.hstack(S.blocks) - B).max() <= 1e-15 * np.abs(B).max()


def test_extended_weighted_subspace_equals_the_formed_basis(bumpy_region):
    """An enrichment's functions join a weighted subspace as a block of their own: Gram
    matrices and products equal the formed basis's."""
    m, ed, step = bumpy_region
    S = step.subspace
    rng = np.random.default_rng(1)
    Z1, Z2 = step.psi[:, None] * rng.standard_normal((m.n, 3)), rng.standard_normal((m.n, 3))
    E = S.extend(Z1).extend(Z2)
    B = np.hstack([_formed(ed.subspace, S, step.psi), Z1, Z2])
    assert E.weighted == S.weighted and len(E.stored) == len(S.stored) + 1
    G, W = B.T @ (m.A @ B), B.T @ (m.mass[:, None] * B)
    assert np.abs(E.G - G).max() <= 1e-10 * np.abs(G).max()
    assert np.abs(E.W - W).max() <= 1e-10 * np.abs(W).max()
    Y, c = rng.standard_normal((m.n, 3)), rng.standard_normal((E.k, 3))
    assert np.abs(E.project(Y) - B.T @ Y).max() <= 1e-12 * np.abs(B.T @ Y).max()
    assert np.abs(E.expand(c) - B @ c).max() <= 1e-12 * np.abs(B @ c).max()


@pytest.mark.parametrize("m", [3, 2, 5])
def test_block_passes_serial_and_parallel_give_the_same_bits_for_any_thread_count(m, monkeypatch):
    rng = np.random.default_rng(2)
    n = 3 * block_passes.SLAB + 17                          # several slabs, a partial one
    blocks = [rng.standard_normal((n, k)) for k in (37, 9, 1, 4)]
    psi = rng.random(n)
    B = Blocks(blocks, [True, True, False, False], psi)
    dense = np.hstack([psi[:, None] * blocks[0], psi[:, None] * blocks[1], blocks[2], blocks[3]])
    Y, c = rng.standard_normal((n, m)), rng.standard_normal((B.k, m))
    old = numba.get_num_threads()
    try:
        out = []
        for threads in sorted({1, old}):
            numba.set_num_threads(threads)
            out += [(B.project(Y, parallel=p), B.expand(c, parallel=p)) for p in (False, True)]
    finally:
        numba.set_num_threads(old)
    for p, e in out[1:]:
        assert np.array_equal(p, out[0][0]) and np.array_equal(e, out[0][1])
    assert np.abs(out[0][0] - dense.T @ Y).max() <= 1e-12 * np.abs(dense.T @ Y).max()
    assert np.abs(out[0][1] - dense @ c).max() <= 1e-12 * np.abs(dense @ c).max()
    # ψ matters: dropping it would be far off
    assert np.abs(np.hstack(blocks).T @ Y - dense.T @ Y).max() > 1e-3 * np.abs(dense.T @ Y).max()


def test_block_passes_refuse_what_they_cannot_read():
    a = np.zeros((10, 3))
    with pytest.raises(ValueError, match="C-contiguous float64"):
        Blocks([np.asfortranarray(np.zeros((10, 3)))], [False])
    with pytest.raises(ValueError, match="weight"):
        Blocks([a], [True])
    with pytest.raises(ValueError, match="C-contiguous float64"):
        Subspace([a[:, :2], np.ones((10, 1))], sp.eye(10, format="csr"), np.ones(10),
                 weight=(np.ones(10), 1))


def test_pass_choice_changes_no_bit_and_regions_are_met():
    """On a mesh of more than local_step.PARALLEL_MIN rows (where the passes may run
    parallel) the region step's iterates are bitwise the same whichever variant runs; the
    hard regions are met to 1e-10 of the diagonal, the energy is monotone."""
    m = mesh("fertility.off")
    assert m.n >= local_step.PARALLEL_MIN
    H, C = region_edit(m, "twist")
    K = SpectralKernel(m, 40, "gradient", progress=False)
    out = []
    old = local_step.FORCE
    try:
        for force in ("serial", "parallel", None):
            local_step.FORCE = force
            r = Editor(m, K, step="subspace", lifted=5, accelerate=None).solve(H, C, iterations=8, tol=0)
            assert r.handle_residual <= 1e-10 * m.bbox_diagonal
            e = np.array(r.energies)
            assert np.all(np.diff(e) <= 1e-11 * abs(e[0]))
            out.append(r.U)
    finally:
        local_step.FORCE = old
    assert np.array_equal(out[0], out[1]) and np.array_equal(out[0], out[2])


def test_rows_cross_matches_numpy_for_any_slab_count(monkeypatch):
    """The Gram rows of a function supported on few rows against row-scaled blocks (a
    region's functions against ψ∘F), a sparse block among them."""
    from solvers import gram
    rng = np.random.default_rng(6)
    n = 900
    F, E = rng.standard_normal((n, 7)), np.asfortranarray(rng.standard_normal((n, 3)))
    Sb = sp.random(n, 4, density=0.2, random_state=3, format="csr")
    s = rng.random(n)
    rows = np.sort(rng.choice(n, 500, replace=False))
    Y = rng.standard_normal((rows.size, 5))
    ref = np.hstack([s[:, None] * F, E, Sb.toarray()])[rows].T @ Y
    got = gram.rows_cross([F, E, Sb], [s, None, None], rows, Y)
    assert np.abs(got - ref).max() <= 1e-12 * np.abs(ref).max()
    monkeypatch.setattr(gram, "ROW_SLAB", 64)
    a = gram.rows_cross([F, E, Sb], [s, None, None], rows, Y)
    monkeypatch.setattr(gram, "_POOL", 1)
    assert np.array_equal(a, gram.rows_cross([F, E, Sb], [s, None, None], rows, Y))
    assert np.abs(a - ref).max() <= 1e-12 * np.abs(ref).max()
