"""Handle regions in the subspace step (issue 20): four functions per region, every other
function vanishing on the regions, hard constraints met without a column per vertex."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from arap_gle import Editor, SpectralKernel
from arap_gle.methods.subspace import region_weights
from arap_gle.scene import load_scene
from conftest import REPO
from meshdata import mesh


def _regions(m, frac=0.1, axis=1):
    """The lowest and the highest ``frac`` of the vertices along ``axis``."""
    o = np.argsort(m.V[:, axis], kind="stable")
    k = int(frac * m.n)
    return o[:k], o[-k:]


def region_edit(m, kind, frac=0.1):
    """A fixed region and a moved region of ``frac`` of the vertices each: bend (60° about
    z), twist (90° about the long axis y) or pull (a translation)."""
    F, Mv = _regions(m, frac)
    X, d = m.V[Mv], m.bbox_diagonal
    c = X.mean(axis=0)
    if kind == "pull":
        Y = X + [0.0, 0.2 * d, 0.1 * d]
    else:
        R = Rotation.from_euler("z" if kind == "bend" else "y", 60 if kind == "bend" else 90,
                                degrees=True).as_matrix()
        Y = (X - c) @ R.T + c
    return np.concatenate([F, Mv]), np.vstack([m.V[F], Y])


@pytest.mark.parametrize("name", ["decimated-knight.off", "bumpy.off", "camelhead.off"])
@pytest.mark.parametrize("kind", ["bend", "twist", "pull"])
def test_region_edits_meet_the_regions_with_monotone_energy(name, kind):
    m = mesh(name)
    H, C = region_edit(m, kind)
    # region_size 16: the knight's 50-vertex regions fall apart in pieces of 20 or more
    ed = Editor(m, SpectralKernel(m, 100, "gradient", progress=False), step="subspace",
                accelerate=None, region_size=16)
    res = ed.solve(H, C, iterations=40, tol=0)
    assert res.handle_residual <= 1e-10 * m.bbox_diagonal
    e = np.array(res.energies)
    assert np.all(np.diff(e) <= 1e-11 * abs(e[0])), np.diff(e).max()
    step = ed.global_step
    # four functions per region (a region may split into connected pieces; pieces smaller
    # than region_size keep their columns): no row per region vertex in the small system
    in_regions = sum(rows.size for _, rows in step.regions)
    assert len(step.regions) >= 2 and in_regions >= 0.9 * H.size
    assert step.problem.constraint_rank <= 4 * len(step.regions) + H.size - in_regions
    # basis, lifted, constants; four per region and four of blend; at most a column and
    # skinning per other handle
    assert step.size <= 100 + 3 * 30 + 1 + 8 * len(step.regions) + 4 * (H.size - in_regions)


def test_full_eigenbasis_with_regions_is_classic_arap_iterate_by_iterate():
    m = mesh("decimated-knight.off")
    H, C = region_edit(m, "bend")
    K = SpectralKernel(m, m.n, "gradient", progress=False)
    a = Editor(m, accelerate=None).begin(H, C, iterations=15, tol=0)
    b = Editor(m, K, step="subspace", accelerate=None, region_size=16).begin(H, C, iterations=15,
                                                                            tol=0)
    for _ in range(15):
        a.step()
        b.step()
        assert np.abs(a.U - b.U).max() <= 1e-9 * m.bbox_diagonal
    assert len(b.editor.global_step.regions) >= 2


def test_non_affine_region_gets_its_columns_and_is_met_exactly():
    m = mesh("bumpy.off")
    H, C = region_edit(m, "pull")
    rng = np.random.default_rng(3)
    k = H.size // 2
    C = C.copy()
    C[k:] += 0.01 * m.bbox_diagonal * rng.standard_normal((H.size - k, 3))  # each its own offset
    ed = Editor(m, SpectralKernel(m, 60, "gradient", progress=False), step="subspace",
                accelerate=None)
    res = ed.solve(H, C, iterations=20, tol=0)
    step = ed.global_step
    # the moved group has its columns back, the fixed one stays a region
    assert len(step.regions) >= 1 and len(step.points) >= 1
    assert all(rows.max() < k for _, rows in step.regions)
    assert res.handle_residual <= 1e-10 * m.bbox_diagonal
    e = np.array(res.energies)
    assert np.all(np.diff(e[1:]) <= 1e-11 * abs(e[0]))


def test_point_handles_are_as_before():
    """Groups smaller than ``region_size`` keep their columns: bit for bit today's step."""
    m = mesh("bumpy.off")
    rng = np.random.default_rng(0)
    H = rng.choice(m.n, 12, replace=False)
    C = m.V[H] + 0.05 * m.bbox_diagonal * rng.standard_normal((12, 3))
    K = SpectralKernel(m, 60, "gradient", progress=False)
    a = Editor(m, K, step="subspace").solve(H, C, iterations=10, tol=0)
    b = Editor(m, K, step="subspace", region_size=None).solve(H, C, iterations=10, tol=0)
    assert np.array_equal(a.U, b.U)


def test_region_weights_partition_of_unity_and_vanishing():
    m = mesh("decimated-knight.off")
    F, Mv = _regions(m)
    psi, W = region_weights(m.A, m.V, [F, Mv], 0.1 * m.bbox_diagonal)
    assert np.all(psi[F] == 0) and np.all(psi[Mv] == 0)
    assert np.all(W[F, 0] == 1) and np.all(W[Mv, 0] == 0) and np.all(W[Mv, 1] == 1)
    assert np.abs(psi + W.sum(axis=1) - 1).max() <= 1e-14
    assert np.all((psi >= 0) & (psi <= 1))


def test_packed_hand_is_a_region():
    """The armadillo's hand (2,019 packed handles, a rigid target): one region of four
    functions instead of 2,019 nearly dependent columns, met to round-off."""
    sc = load_scene(REPO / "scenes" / "armadillo_arm.toml")
    m, roi = sc.mesh, sc.roi
    H, C = sc.solver_handles(), sc.solver_targets(1.0)
    K = SpectralKernel(m, 20, "gradient", roi=roi, progress=False)
    ed = Editor(m, K, roi=roi, step="subspace", accelerate=None)
    res = ed.solve(H, C, iterations=5, tol=0)
    assert res.handle_residual <= 1e-10 * m.bbox_diagonal
    step = ed.global_step
    assert sum(rows.size for _, rows in step.regions) == H.size
    assert step.problem.constraint_rank <= 4 * len(step.regions) < 20
    e = np.array(res.energies)
    assert np.all(np.diff(e) <= 1e-11 * abs(e[0]))


def test_weighted_gram_matches_the_direct_products():
    """The Gram matrices of ψ·F made from F's kept ones (rows near the regions only) equal
    the products over the whole mesh."""
    from solvers.subspace import Subspace
    m = mesh("bumpy.off")
    H, C = region_edit(m, "bend")
    ed = Editor(m, SpectralKernel(m, 40, "gradient", progress=False), step="subspace", lifted=5)
    step = ed.set_handles(H)
    S = step.subspace
    direct = Subspace(S.blocks, m.A, m.mass, rank_tol=S.rank_tol)
    assert np.abs(S.G - direct.G).max() <= 1e-10 * np.abs(direct.G).max()
    assert np.abs(S.W - direct.W).max() <= 1e-10 * np.abs(direct.W).max()
    # both ways of forming them (the kept Gram corrected on the band, or the direct
    # products over the rows where ψ > 0) agree
    psi = step.psi
    for d in (True, False):
        G, W, p = ed.subspace._weighted_gram(psi, direct=d)
        kp = int(S.offsets[p])
        assert np.abs(G - direct.G[:kp, :kp]).max() <= 1e-10 * np.abs(direct.G).max()
        assert np.abs(W - direct.W[:kp, :kp]).max() <= 1e-10 * np.abs(direct.W).max()


# ------------------------------------------------------------ fixed groups (issue 20 step 2)
def _lockstep(a, b, iterations, tol):
    worst = 0.0
    for _ in range(iterations):
        a.step()
        b.step()
        worst = max(worst, float(np.abs(a.U - b.U).max()))
        assert worst <= tol, worst
    return worst


@pytest.mark.parametrize("kind", ["bend", "twist"])
def test_fixed_group_as_boundary_is_the_same_classic_arap_iterate_by_iterate(kind):
    """A group given as handles with its rest positions as targets is the ROI's boundary
    (an inner editor on the other vertices) with the exact gradient kernel: the same
    iterates as with it as hard handles, to 1e-9 of the diagonal."""
    m = mesh("bumpy.off")
    H, C = region_edit(m, kind)
    k = H.size // 2                    # the first half: the lowest 10%, at rest
    a = Editor(m, accelerate=None, fixed_groups="handles").begin(H, C, iterations=15, tol=0)
    ed = Editor(m, accelerate=None)
    b = ed.begin(H, C, iterations=15, tol=0)
    assert a.editor is not None and a.editor.roi is None
    # the boundary path was taken: an ROI of every vertex but the fixed group
    assert b.editor is ed.last_editor and b.editor is not ed
    assert b.editor.roi.n == m.n - k and not np.isin(H[:k], b.editor.roi.vertices).any()
    _lockstep(a, b, 15, 1e-9 * m.bbox_diagonal)
    res = b.result()
    assert np.array_equal(res.U[H[:k]], m.V[H[:k]])
    assert np.abs(res.energies[-1] - a.result().energies[-1]) <= 1e-9 * a.result().energies[-1]
    # the same fixed set again: the inner editor (its factorisation) is kept
    inner = b.editor
    assert ed.begin(H, C, iterations=1).editor is inner


def test_fixed_group_detection_needs_rest_targets_and_size():
    m = mesh("bumpy.off")
    H, C = region_edit(m, "bend")
    ed = Editor(m)
    k = H.size // 2
    fix = ed.fixed_handles(H, C)
    assert fix[:k].all() and not fix[k:].any()
    C2 = C.copy()
    C2[0] += 1e-6 * m.bbox_diagonal    # one vertex off: the group moves
    assert not ed.fixed_handles(H, C2).any()
    assert not ed.fixed_handles(H[:10], C[:10]).any()     # too small: point handles
    # opt-out, and kernels for which the boundary would change the result
    assert not Editor(m, fixed_groups="handles").boundary_applies()
    assert not Editor(m, gamma=0.1).boundary_applies()
    from arap_gle import ExactKernel
    assert not Editor(m, ExactKernel(m, "bilaplacian")).boundary_applies()
    with pytest.raises(ValueError, match="fixed_groups"):
        Editor(m, fixed_groups="roi")


def test_fixed_region_in_the_subspace_has_no_functions_and_the_same_iterates():
    """In the subspace step a region at rest gets neither its four functions nor
    constraint rows (everything else vanishes there): the same iterates as with it as a
    region of four functions (then constrained to zero), to 1e-9 of the diagonal."""
    m = mesh("bumpy.off")
    H, C = region_edit(m, "bend")
    K = SpectralKernel(m, 60, "gradient", progress=False)
    a = Editor(m, K, step="subspace", accelerate=None, fixed_groups="handles").begin(
        H, C, iterations=12, tol=0)
    b = Editor(m, K, step="subspace", accelerate=None).begin(H, C, iterations=12, tol=0)
    sa, sb = a.problem, b.problem
    assert not sa.fixed and len(sb.fixed) >= 1
    assert sb.problem.constraint_rank < sa.problem.constraint_rank
    assert sb.subspace.k == sa.subspace.k - 4 * len(sb.fixed)
    _lockstep(a, b, 12, 1e-9 * m.bbox_diagonal)
    assert b.result().handle_residual <= 1e-10 * m.bbox_diagonal


def test_fixed_region_that_moves_gets_its_functions_back():
    m = mesh("bumpy.off")
    H, C = region_edit(m, "pull")
    ed = Editor(m, SpectralKernel(m, 40, "gradient", progress=False), step="subspace",
                accelerate=None)
    run = ed.begin(H, C, iterations=5, tol=0)
    run.step(5)
    assert len(run.problem.fixed) >= 1
    C2 = C + [0.0, 0.0, 0.05 * m.bbox_diagonal]           # now every group moves
    run.retarget(C2)
    run.step(5)
    assert not run.problem.fixed
    assert run.result().handle_residual <= 1e-10 * m.bbox_diagonal


# ------------------------------------------------------------ enrichment (issue 20, session 8)
@pytest.mark.parametrize("kind", ["bend", "twist"])
def test_enrichment_lowers_the_energy_where_the_span_stalls(kind):
    """A small span (r = 20) stalls well above classic ARAP's energy; enriching it with the
    full-space descent directions of the stalled iterates (ψ·A⁺ of the residual) goes on
    lowering it, monotone, with the regions still met to round-off."""
    m = mesh("bumpy.off")
    H, C = region_edit(m, kind)
    K = SpectralKernel(m, 20, "gradient", progress=False)
    plain = Editor(m, K, step="subspace", lifted=5, enrich=0).solve(H, C, iterations=200, tol=1e-7)
    ed = Editor(m, K, step="subspace", lifted=5, enrich=20)
    res = ed.solve(H, C, iterations=200, tol=1e-7)
    classic = Editor(m).solve(H, C, iterations=200, tol=1e-7)
    step = ed.global_step
    assert step.rounds >= 5 and step.enriched >= 10
    assert res.handle_residual <= 1e-10 * m.bbox_diagonal
    e = np.array(res.energies)
    assert np.all(np.diff(e) <= 1e-11 * abs(e[0])), np.diff(e).max()
    Ec, Ep, Ee = classic.energies[-1], plain.energies[-1], res.energies[-1]
    assert Ep > 1.2 * Ec                     # the plain span stalls far from classic ARAP
    assert Ee - Ec <= 0.25 * (Ep - Ec)        # enrichment closes most of the gap


def test_enrichment_is_nested_and_meets_point_handles():
    """:meth:`Subspace.extend` keeps the old basis as the first directions (its stiffness
    block unchanged), so the minimiser over the extended span is at most the old one's; with
    point handles too (their rows gain the new columns) every handle stays met."""
    m = mesh("bumpy.off")
    H, C = region_edit(m, "bend")
    rng = np.random.default_rng(1)
    P = np.setdiff1d(rng.choice(m.n, 6, replace=False), H)
    H2 = np.concatenate([H, P])
    C2 = np.vstack([C, m.V[P] + 0.02 * m.bbox_diagonal * rng.standard_normal((P.size, 3))])
    ed = Editor(m, SpectralKernel(m, 30, "gradient", progress=False), step="subspace",
                accelerate=None, enrich=0)
    res = ed.solve(H2, C2, iterations=10, tol=0)
    step = ed.global_step
    S0, U, P0 = step.subspace, res.U, step.problem
    E = ed.energy
    R, _ = E.local(U)
    b = E.rhs(R)
    U1 = step.step(b, C2)
    got = step.enrich(b, U)
    assert got == 3 and step.subspace.rank == S0.rank + 3
    S1 = step.subspace
    assert np.array_equal(S1.T[:S0.k, :S0.rank], S0.T) and not S1.T[S0.k:, :S0.rank].any()
    assert np.array_equal(S1.Gt[:S0.rank, :S0.rank], S0.Gt)
    M = S1.T.T @ S1.W @ S1.T
    assert np.abs(M - np.eye(S1.rank)).max() <= 1e-8
    U2 = step.step(b, C2)
    assert E.value(U2, R) <= E.value(U1, R) * (1 + 1e-12)
    assert np.abs(U2[H2] - C2).max() <= 1e-10 * m.bbox_diagonal
    # the problem was updated (the old Cholesky factor is the new one's leading block), and
    # it is the problem factored afresh to round-off
    from solvers.subspace import SubspaceProblem
    z0 = P0._Z.shape[1]
    assert np.array_equal(step.problem._chol[0][:z0, :z0], np.triu(P0._chol[0]))
    prob = step.problem
    fresh = SubspaceProblem(S1, prob.H, prob.w, prob.gamma, prob.x0, BtAx0=prob.BtAx0,
                            rows=prob.rows)
    assert np.abs(fresh.positions(b, C2) - U2).max() <= 1e-10 * m.bbox_diagonal


def test_full_eigenbasis_with_enrichment_on_is_still_classic_arap():
    """With the full eigenbasis the descent direction is already in the span: enrichment
    (here triggered on every iteration) adds nothing and the iterates stay classic ARAP's."""
    m = mesh("decimated-knight.off")
    H, C = region_edit(m, "twist")
    K = SpectralKernel(m, m.n, "gradient", progress=False)
    a = Editor(m, accelerate=None).begin(H, C, iterations=12, tol=0)
    b = Editor(m, K, step="subspace", accelerate=None, region_size=16, enrich=50,
               enrich_tol=1e300).begin(H, C, iterations=12, tol=1e-300)
    _lockstep(a, b, 12, 1e-9 * m.bbox_diagonal)
    assert b.problem.rounds >= 10 and b.problem.enriched == 0


def test_enrich_options_are_checked_and_zero_is_the_plain_span():
    m = mesh("bumpy.off")
    K = SpectralKernel(m, 20, "gradient", progress=False)
    for bad in ({"enrich": -1}, {"enrich": 1.5}, {"enrich_tol": -1e-3}):
        with pytest.raises(ValueError, match="enrich"):
            Editor(m, K, step="subspace", **bad)
    H, C = region_edit(m, "bend")
    ea = Editor(m, K, step="subspace", lifted=5, enrich=0)
    a = ea.solve(H, C, iterations=60, tol=1e-7)
    eb = Editor(m, K, step="subspace", lifted=5, enrich=5, enrich_tol=0.0)
    b = eb.solve(H, C, iterations=60, tol=1e-7)
    assert ea.global_step.rounds == eb.global_step.rounds == 0
    assert np.array_equal(a.U, b.U) and a.iterations == b.iterations
