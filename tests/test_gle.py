"""GLE: the closed form reproduces the linear methods exactly with the null-space
correction (NOTES.md §1–3); the paper's plain system does not."""
import numpy as np
import pytest
import scipy.linalg as sla

import arap_gle as ag
from arap_gle import ExactKernel, GLEProblem, SpectralKernel, gle_solve
from meshdata import max_planck, mesh


def _full(m):
    lam, Phi = sla.eigh(m.A.toarray(), m.M.toarray())
    return lam, Phi


def _handles(m, l, seed):
    rng = np.random.default_rng(seed)
    H = rng.choice(m.n, l, replace=False)
    D = 0.05 * m.bbox_diagonal * rng.standard_normal((l, 3))
    return H, D


@pytest.fixture(scope="module")
def knight_full():
    m = mesh("decimated-knight.off")
    return m, _full(m)


@pytest.mark.parametrize("penalty, method", [("bilaplacian", ag.naive_laplacian),
                                             ("gradient", ag.gradient_editing)])
@pytest.mark.parametrize("gamma, weighted", [(0.0, False), (1e-3, False), (1e-2, True)])
def test_full_spectrum_equals_linear_method(knight_full, penalty, method, gamma, weighted):
    m, eig = knight_full
    K = SpectralKernel(m, m.n, penalty, eig=eig)
    assert K.null_space.shape == (m.n, 1)
    H, D = _handles(m, 15, 1)
    w = np.random.default_rng(2).uniform(0.3, 3.0, H.size) if weighted else None
    f = gle_solve(K, H, D, gamma=gamma, weights=w)
    U = method(m, H, m.V[H] + D, gamma=gamma, weights=w)
    assert np.abs(m.V + f - U).max() <= 1e-9 * m.bbox_diagonal


@pytest.mark.parametrize("name, l", [("decimated-max.obj", 40), ("armadillo.obj", 12)])
@pytest.mark.parametrize("kind, method", [("bilaplacian", ag.naive_laplacian),
                                          ("gradient", ag.gradient_editing)])
def test_exact_kernel_equals_linear_method_at_scale(name, l, kind, method):
    m = mesh(name)
    K = ExactKernel(m, kind)
    H, D = _handles(m, l, 5)
    for gamma in (0.0, 1e-3 * m.bbox_diagonal**2):
        f = gle_solve(K, H, D, gamma=gamma)
        U = method(m, H, m.V[H] + D, gamma=gamma)
        assert np.abs(m.V + f - U).max() <= 1e-9 * m.bbox_diagonal, gamma


def test_exact_kernel_on_tutorial_401_targets():
    m, H, bc = max_planck()
    # 2371 handles: the hard bi-Laplacian solve through the kernel equals libigl's
    K = ExactKernel(m, "bilaplacian")
    import igl
    f = gle_solve(K, H, bc - m.V[H])
    ref = igl.harmonic(m.V, m.F, H, bc - m.V[H], 2)
    assert np.abs(f - ref).max() <= 1e-8 * m.bbox_diagonal


def test_paper_system_is_wrong_and_null_space_fixes_it():
    m = ag.shapes.icosphere(3)
    assert m.n == 642
    eig = _full(m)
    K = SpectralKernel(m, m.n, "bilaplacian", eig=eig)
    H = np.array([m.V[:, 2].argmin(), m.V[:, 2].argmax()])
    D = np.array([[0, 0, 0], [0, 0, 1.0]])
    U = ag.naive_laplacian(m, H, m.V[H] + D, gamma=1e-3)
    paper = m.V + gle_solve(K, H, D, gamma=1e-3, null_space=False)
    ours = m.V + gle_solve(K, H, D, gamma=1e-3)
    assert np.linalg.norm(paper - U, axis=1).max() == pytest.approx(0.66, abs=0.01)  # NOTES.md §2
    assert np.abs(ours - U).max() <= 1e-9 * m.bbox_diagonal
    # the paper's system forces a zero area-weighted mean displacement
    assert np.abs(m.mass @ (paper - m.V)).max() < 1e-10


@pytest.mark.parametrize("kernel", ["exact-gradient", "exact-bilaplacian", "spectral"])
def test_single_handle_translates_rigidly(kernel):
    m = mesh("decimated-knight.off")
    K = (ExactKernel(m, kernel.split("-")[1]) if kernel.startswith("exact")
         else SpectralKernel(m, 60, "bilaplacian", eig=tuple(a[..., :60] for a in _full(m))))
    d = np.array([[0.1, -0.2, 0.3]])
    f = gle_solve(K, [17], d, gamma=0.0)
    assert np.abs(f - d).max() < 1e-10
    f_paper = gle_solve(K, [17], d, gamma=0.0, null_space=False)
    assert np.abs(f_paper - d).max() > 1e-2


def test_two_components():
    a = ag.shapes.icosphere(2)
    m = ag.Mesh(np.vstack([a.V, a.V + [3, 0, 0]]), np.vstack([a.F, a.F + a.n]), name="two")
    lam, Phi = _full(m)
    assert np.sum(lam < 1e-9) == 2
    K = SpectralKernel(m, m.n, "bilaplacian", eig=(lam, Phi))
    assert K.null_space.shape[1] == 2
    assert ExactKernel(m, "gradient").null_space.shape[1] == 2
    # issue 18: the component with no handle stays at rest (its field is 0 exactly)
    D2 = np.array([[0, 0, 0], [0, 0, 0.2]])
    for K2 in (K, ExactKernel(m, "bilaplacian")):
        f = gle_solve(K2, [0, 5], D2)
        assert np.all(f[a.n:] == 0) and np.abs(f[[0, 5]] - D2).max() < 1e-10
    H = np.array([0, 5, a.n + 3])
    D = np.array([[0, 0, 0], [0, 0, 0.2], [0.1, 0, 0]])
    f = gle_solve(ExactKernel(m, "bilaplacian"), H, D)
    U = ag.naive_laplacian(m, H, m.V[H] + D)
    assert np.abs(m.V + f - U).max() < 1e-10
    # the second sphere has one handle: it translates rigidly
    assert np.abs(f[a.n:] - D[2]).max() < 1e-10


def test_penalty_forms_and_interactive_resolve(knight_full):
    m, (lam, Phi) = knight_full
    r = 80
    eig = (lam[:r], Phi[:, :r])
    K2 = SpectralKernel(m, r, "bilaplacian", eig=eig)
    Kp = SpectralKernel(m, r, ("power", 2), eig=eig)
    Kf = SpectralKernel(m, r, lambda l: l**2, eig=eig)
    Ka = SpectralKernel(m, r, np.where(lam[:r] < 1e-9, 0, lam[:r]) ** 2, eig=eig)
    H, D = _handles(m, 10, 4)
    ref = gle_solve(K2, H, D, gamma=1e-3)
    for K in (Kp, Kf, Ka):
        assert np.abs(gle_solve(K, H, D, gamma=1e-3) - ref).max() < 1e-12
    # new penalties reuse the eigenpairs; the kernel equals the dense E diag(1/mu) E^T
    Kg = K2.with_penalty("gradient")
    assert np.shares_memory(Kg.E, K2.E)  # no new eigen-solve, no copy
    mu = Kg.mu.copy()
    dense = Phi[:, 1:r] @ np.diag(1 / mu[1:]) @ Phi[:, 1:r].T
    assert np.abs(Kg.columns(H) - dense[:, H]).max() < 1e-10
    assert np.abs(Kg.block(H) - dense[np.ix_(H, H)]).max() < 1e-10
    prob = ag.GLEProblem(Kg, H, gamma=1e-3)
    f1 = prob.solve(D)
    f2 = prob.solve(2 * D)
    assert np.abs(f2 - 2 * f1).max() < 1e-12
    with pytest.raises(ValueError, match="one per eigenpair"):
        SpectralKernel(m, r, np.ones(3), eig=eig)
    with pytest.raises(ValueError, match="unknown penalty"):
        SpectralKernel(m, r, "laplace", eig=eig)


def test_tall_matmul_equals_numpy():
    from solvers.dense import tall_matmul
    rng = np.random.default_rng(3)
    E = rng.standard_normal((1000, 40))
    C = rng.standard_normal((40, 3))
    assert np.abs(tall_matmul(E, C) - E @ C).max() <= 1e-13 * np.abs(E @ C).max()
    assert np.abs(tall_matmul(E, C[5:], 5) - E[:, 5:] @ C[5:]).max() <= 1e-13 * np.abs(E @ C).max()
    assert tall_matmul(E, C[:, 0]).shape == (1000,)
    E32 = E.astype(np.float32)  # widened entry by entry: the float64 product of the float32 values
    assert np.abs(tall_matmul(E32, C) - E32.astype(np.float64) @ C).max() <= 1e-13 * np.abs(E @ C).max()
    big = rng.standard_normal((40, 9))  # more than 8 columns: BLAS
    assert np.allclose(tall_matmul(E, big), E @ big)
    with pytest.raises(ValueError):
        tall_matmul(E, C, 1)


def test_float32_basis_storage(knight_full):
    m, (lam, Phi) = knight_full
    H, D = _handles(m, 12, 5)
    K64 = SpectralKernel(m, 200, "bilaplacian", eig=(lam, Phi))
    K32 = SpectralKernel(m, 200, "bilaplacian", eig=(lam, Phi), dtype=np.float32)
    assert K32.E.dtype == np.float32 and K32.E.nbytes * 2 == K64.E.nbytes
    scale = np.abs(K64.columns(H)).max()
    for f in (lambda K: K.columns(H), lambda K: K.block(H), lambda K: K.apply(H, D)):
        assert np.abs(f(K32) - f(K64)).max() <= 1e-5 * max(scale, np.abs(f(K64)).max())
    f64, f32 = gle_solve(K64, H, D, gamma=1e-3), gle_solve(K32, H, D, gamma=1e-3)
    assert np.abs(f32 - f64).max() <= 1e-6 * m.bbox_diagonal
    # new penalties share the stored basis (no n×r copy), in the same precision
    K2 = K32.with_penalty(("power", 1.5))
    assert K2.dtype == np.float32 and np.shares_memory(K2.E, K32.E) and np.shares_memory(K2._Ek, K32.E)
    with pytest.raises(ValueError, match="float64 or float32"):
        SpectralKernel(m, 20, "gradient", eig=(lam, Phi), dtype=np.int32)


def test_scene_kernel_table_spectral_dtype():
    from arap_gle.kernels.spec import make_kernel
    m = ag.shapes.icosphere(2)
    K = make_kernel(m, {"type": "spectral", "r": 30, "dtype": "float32"})
    assert K.E.dtype == np.float32 and K.r == 30
    assert make_kernel(m, {"type": "spectral", "r": 30}).E.dtype == np.float64
    with pytest.raises(ValueError, match="dtype must be 'float64' or 'float32'"):
        make_kernel(m, {"type": "spectral", "r": 30, "dtype": "half"})
    with pytest.raises(ValueError, match="unknown key 'dtyp'.*did you mean 'dtype'"):
        make_kernel(m, {"type": "spectral", "r": 30, "dtyp": "float32"})


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_field_in_one_pass_and_shared_null_space(knight_full, dtype):
    m, (lam, Phi) = knight_full
    H, D = _handles(m, 9, 6)
    K = SpectralKernel(m, 120, "bilaplacian", eig=(lam, Phi), dtype=dtype)
    a = np.random.default_rng(1).standard_normal((H.size, 3))
    b = np.random.default_rng(2).standard_normal((K.null_space.shape[1], 3))
    ref = K.apply(H, a) + K.null_space @ b
    assert np.abs(K.apply_field(H, a, b) - ref).max() <= 1e-12 * np.abs(ref).max()
    K2 = K.with_penalty("gradient")
    assert K2._N is K._N  # same zero pattern: the null space is not gathered again
    # GLEProblem's re-solve takes the one-pass field and equals the two-pass one
    prob = ag.GLEProblem(K2, H, gamma=1e-3)
    a2, b2 = prob.coefficients(D)
    assert np.abs(prob.solve(D) - (K2.apply(H, a2) + K2.null_space @ b2)).max() <= 1e-12 * m.bbox_diagonal


def test_tall_matmul_parallel_paths(monkeypatch):
    import solvers.dense as dense
    monkeypatch.setattr(dense, "PARALLEL_MIN", 0)  # the paths large bases take
    rng = np.random.default_rng(4)
    E = rng.standard_normal((3000, 64))
    C = rng.standard_normal((64, 3))
    ref = E @ C
    assert np.abs(dense.tall_matmul(E, C) - ref).max() <= 1e-13 * np.abs(ref).max()
    assert np.abs(dense.tall_matmul(E, C[:, :2]) - ref[:, :2]).max() <= 1e-13 * np.abs(ref).max()
    E32 = E.astype(np.float32)  # float32 sums: within a few float32 roundings
    ref32 = E32.astype(np.float64) @ C
    err = np.abs(dense.tall_matmul(E32, C) - ref32).max() / np.abs(ref32).max()
    assert 0 < err <= 2e-6


@pytest.mark.parametrize("gamma", [0.0, 1e-3])
def test_coefficient_space_solve_equals_the_gle_system(knight_full, gamma):
    # the fallback for ill-conditioned K[H, H] solves the same problem: forced here on a
    # well-conditioned one, it must give the LU path's field (spectral: with a null space;
    # dense wavelets: without)
    from arap_gle.kernels.wavelets import WaveletKernel
    m, (lam, Phi) = knight_full
    H, D = _handles(m, 12, 8)
    w = np.linspace(0.5, 2.0, H.size)
    for K in (SpectralKernel(m, 150, "bilaplacian", eig=(lam, Phi)),
              WaveletKernel(m, "mesh", penalty=("alpha", 2), progress=False, construction="dense")):
        prob = ag.GLEProblem(K, H, gamma=gamma, weights=w)
        ref = prob.solve(D)
        B = K.block_factor(H)
        assert np.abs(B @ B.T - K.block(H)).max() <= 1e-10 * np.abs(K.block(H)).max()
        prob._factor_map = prob._coefficient_space_map(B)
        f = prob.solve(D)
        assert np.abs(f - ref).max() <= 1e-8 * m.bbox_diagonal, type(K).__name__
        if gamma == 0:
            assert np.abs(f[H] - D).max() <= 1e-9 * m.bbox_diagonal


def test_ill_conditioned_wavelet_system_solved_without_least_squares():
    # the paper's Fig. 3a: alpha = 16 on the longitude-latitude sphere, 386 hard handles;
    # weights over ~17 orders of magnitude make LU of K[H, H] fail, coefficient space meets
    # the handles without a warning (the linear operator I − τS: the heat default's merged
    # finest levels, kernels/heat.py, leave weights over ~5 orders there, and LU succeeds)
    import warnings

    from arap_gle.study.figures import _constraints, _scene
    from arap_gle.kernels.wavelets import WaveletKernel
    sc = _scene("paper_fig3a")
    m, (H, C) = sc.mesh, _constraints(sc)
    K = WaveletKernel(m, "mesh-linear", levels=12, penalty=("alpha", 16), progress=False,
                      construction="dense")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        prob = ag.GLEProblem(K, H)
        f = prob.solve(C - m.V[H])
    assert prob._factor_map is not None  # the fallback was taken
    assert np.all(np.isfinite(f)) and np.abs(f[H] - (C - m.V[H])).max() <= 1e-12 * m.bbox_diagonal


# ---------------------------------------------------------------- validation
GLE_BAD = [
    # (keyword overrides of gle_solve(K, H, D) / GLEProblem(K, H), exception, words of the message)
    ({"displacements": np.zeros((2, 2))}, ag.HandleError, ["displacements must have shape (3, 3)", "(2, 2)"]),
    ({"displacements": [[0, 0, 0], [0, np.nan, 0], [0, 0, 0]]}, ag.HandleError,
     ["displacements must be finite", "handle #1 (vertex 40)"]),
    ({"displacements": [[0, 0, 0], [0, 0, 0], [np.inf, 0, 0]]}, ag.HandleError,
     ["displacements must be finite", "handle #2 (vertex 80)", "inf"]),
    ({"gamma": -1e-3}, ValueError, ["gamma must be >= 0", "-0.001"]),
    ({"gamma": np.nan}, ValueError, ["gamma must be a finite number"]),
    ({"handles": [0, 40, 0]}, ag.HandleError, ["vertex 0 appears twice among the handles"]),
    ({"handles": [0, 40, 162]}, ag.HandleError, ["out of range (mesh has 162 vertices)", "handle #2 is vertex 162"]),
    ({"handles": [0, -1, 40]}, ag.HandleError, ["out of range", "handle #1 is vertex -1"]),
    ({"handles": [[0, 40, 80]]}, ag.HandleError, ["1-D array"]),
    ({"handles": [0.5, 40, 80]}, ag.HandleError, ["must be integers"]),
    ({"weights": [1.0, 1.0]}, ag.HandleError, ["weights must have shape (3,) (one per handle)", "(2,)"]),
    ({"weights": [1.0, 0.0, 1.0]}, ag.HandleError, ["positive and finite", "weight #1 is 0.0"]),
    ({"weights": [1.0, 1.0, np.inf]}, ag.HandleError, ["positive and finite", "weight #2 is inf"]),
]


@pytest.mark.parametrize("over, exc, words", GLE_BAD, ids=[f"case{i}" for i in range(len(GLE_BAD))])
def test_gle_solve_and_problem_reject_bad_input_naming_it(over, exc, words):
    m = ag.shapes.icosphere(2)
    K = ExactKernel(m, "bilaplacian")
    args = {"handles": [0, 40, 80], "displacements": np.zeros((3, 3)), "gamma": 1e-3, "weights": None}
    args.update(over)
    with pytest.raises(exc) as e:
        gle_solve(K, **args)
    for w in words:
        assert w in str(e.value), str(e.value)
    # the problem object checks the same things (displacements when solving)
    with pytest.raises(exc) as e2:
        GLEProblem(K, args["handles"], args["gamma"], args["weights"]).solve(np.asarray(args["displacements"]))
    assert str(e2.value) == str(e.value) or "displacements" in over


def test_gle_problem_solve_and_coefficients_refuse_non_finite_or_misshapen_displacements():
    m = ag.shapes.icosphere(2)
    prob = GLEProblem(ExactKernel(m, "bilaplacian"), [0, 40, 80])
    D = np.zeros((3, 2))
    D[1, 1] = np.nan
    for fn in (prob.solve, prob.coefficients):
        with pytest.raises(ag.HandleError, match=r"handle #1 \(vertex 40\)"):
            fn(D)
        with pytest.raises(ag.HandleError, match=r"shape \(3, k\)"):
            fn(np.zeros(3))
    f = prob.solve(np.ones((3, 2)))  # any number of columns; a constant displacement translates
    assert np.abs(f - 1.0).max() < 1e-10
