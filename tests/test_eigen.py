"""Tests of solvers.eigen.smallest_eigenpairs (A phi = lam M phi, smallest r)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.linalg import eigsh

igl = pytest.importorskip("igl")
trimesh = pytest.importorskip("trimesh")

from solvers.eigen import smallest_eigenpairs  # noqa: E402
from solvers.threads import blas_threads  # noqa: E402

MESHES = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"


def _matrices(V, F):
    A = (-igl.cotmatrix(V, F)).tocsc()
    M = sp.csc_matrix(igl.massmatrix(V, F, igl.MASSMATRIX_TYPE_VORONOI))
    return A, M


def _icosphere(subdivisions, center=(0.0, 0.0, 0.0), radius=1.0):
    m = trimesh.creation.icosphere(subdivisions=subdivisions)
    V = np.asarray(m.vertices, dtype=np.float64) * radius + np.asarray(center)
    return V, np.asarray(m.faces, dtype=np.int64)


@pytest.fixture(scope="module")
def ico642():
    return _matrices(*_icosphere(3))


@pytest.fixture(scope="module")
def ico2562():
    return _matrices(*_icosphere(4))


def _shared(name):
    V, F = igl.read_triangle_mesh(str(MESHES / name))  # the shared meshes are required
    return _matrices(np.asarray(V, dtype=np.float64), np.asarray(F, dtype=np.int64))


@pytest.fixture(scope="module")
def knight():
    return _shared("decimated-knight.off")


@pytest.fixture(scope="module")
def max_planck():
    return _shared("decimated-max.obj")


def _lam_max(A, M):
    with blas_threads(1):  # multithreaded BLAS crawls on shared cores
        return float(eigsh(A, k=1, M=M, which="LA", return_eigenvectors=False, tol=1e-6)[0])


def _reference(A, M, r):
    """eigsh shift-invert with eigenvectors (the eigenvalues returned without
    eigenvectors are noticeably less accurate)."""
    with blas_threads(1):
        lam, _ = eigsh(A, k=r, M=M, sigma=-1e-8, which="LM")
    return np.sort(lam)


def _check_pairs(A, M, lam, Phi, r):
    n = A.shape[0]
    assert lam.shape == (r,) and lam.dtype == np.float64
    assert Phi.shape == (n, r) and Phi.dtype == np.float64
    # M-orthonormal
    G = Phi.T @ (M @ Phi)
    assert np.max(np.abs(G - np.eye(r))) < 1e-8
    # ascending
    assert np.all(np.diff(lam) >= 0)
    # residuals small relative to lambda_max
    lmax = _lam_max(A, M)
    R = A @ Phi - (M @ Phi) * lam[None, :]
    rel = np.linalg.norm(R, axis=0) / (lmax * np.linalg.norm(M @ Phi, axis=0))
    assert np.max(rel) < 1e-8, np.max(rel)


def _clusters(lam, rel_gap=0.05):
    """Sizes of the clusters of lam separated by relative gaps > rel_gap."""
    sizes, cur = [], 1
    for a, b in zip(lam[:-1], lam[1:]):
        if b - a > rel_gap * max(abs(b), 1e-12):
            sizes.append(cur)
            cur = 1
        else:
            cur += 1
    sizes.append(cur)
    return sizes


# --------------------------------------------------------------------------
# orthonormality, residuals, order
# --------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["auto", "dense", "bands"])
def test_icosphere642_pairs(ico642, method):
    A, M = ico642
    r = 40
    lam, Phi = smallest_eigenpairs(A, M, r, method=method)
    _check_pairs(A, M, lam, Phi, r)


@pytest.mark.parametrize("method", ["auto", "bands"])
def test_knight_pairs(knight, method):
    A, M = knight
    r = 60
    lam, Phi = smallest_eigenpairs(A, M, r, method=method)
    _check_pairs(A, M, lam, Phi, r)
    # one closed component: exactly one zero eigenvalue, then positive ones
    assert lam[0] == 0.0 and lam[1] > 0


def test_dense_allows_r_equal_n():
    V, F = _icosphere(1)  # 42 vertices
    A, M = _matrices(V, F)
    n = A.shape[0]
    lam, Phi = smallest_eigenpairs(A, M, n)
    _check_pairs(A, M, lam, Phi, n)


# --------------------------------------------------------------------------
# multiplicities of the sphere: 1, 3, 5, 7, ...
# --------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["dense", "bands"])
def test_sphere_multiplicities(ico2562, method):
    A, M = ico2562
    lam, Phi = smallest_eigenpairs(A, M, 16, method=method)
    assert _clusters(lam) == [1, 3, 5, 7]
    # and they sit near l(l+1) for the unit sphere
    means = [lam[0], lam[1:4].mean(), lam[4:9].mean(), lam[9:16].mean()]
    np.testing.assert_allclose(means, [0, 2, 6, 12], rtol=0.02, atol=1e-12)


def test_sphere_multiplicities_25_bands(ico2562):
    A, M = ico2562
    lam, _ = smallest_eigenpairs(A, M, 25, method="bands")
    assert _clusters(lam) == [1, 3, 5, 7, 9]


# --------------------------------------------------------------------------
# agreement with eigsh on the iterative path (forced on small meshes)
# --------------------------------------------------------------------------


def _assert_matches(lam, ref):
    zero = np.abs(ref) <= 1e-8 * np.max(np.abs(ref))
    assert np.array_equal(zero, lam <= 1e-8 * np.max(np.abs(ref)))
    np.testing.assert_allclose(lam[~zero], ref[~zero], rtol=1e-8, atol=0)
    assert np.max(np.abs(lam[zero] - ref[zero]), initial=0) <= 1e-10 * np.max(np.abs(ref))


def test_bands_match_eigsh_icosphere(ico2562):
    A, M = ico2562
    r = 120  # several bands, cuts between and inside the sphere's clusters
    info = {}
    lam, Phi = smallest_eigenpairs(A, M, r, method="bands", info=info)
    assert info["bands"] >= 2  # the stitching of bands is exercised
    _assert_matches(lam, _reference(A, M, r))
    _check_pairs(A, M, lam, Phi, r)


def test_bands_match_eigsh_max_planck(max_planck):
    A, M = max_planck
    r = 80
    info = {}
    lam, Phi = smallest_eigenpairs(A, M, r, method="bands", info=info, band_size=30)
    assert info["bands"] >= 2
    _assert_matches(lam, _reference(A, M, r))
    _check_pairs(A, M, lam, Phi, r)


def test_bands_without_cholmod(ico2562, monkeypatch):
    """The SuperLU fallback (no scikit-sparse, no qdldl) gives the same eigenvalues."""
    monkeypatch.setenv("ARAP_GLE_NO_CHOLMOD", "1")
    monkeypatch.setenv("ARAP_GLE_NO_QDLDL", "1")
    A, M = ico2562
    r = 50
    info = {}
    lam, Phi = smallest_eigenpairs(A, M, r, method="bands", info=info)
    assert info["backend"] == "superlu"
    _assert_matches(lam, _reference(A, M, r))
    _check_pairs(A, M, lam, Phi, r)


def test_progress_reports_bands(ico2562):
    A, M = ico2562
    calls = []
    smallest_eigenpairs(A, M, 60, method="bands", band_size=20, progress=lambda d, t: calls.append((d, t)))
    assert len(calls) >= 2
    assert all(t == 60 for _, t in calls)
    done = [d for d, _ in calls]
    assert done == sorted(done) and done[-1] == 60


# --------------------------------------------------------------------------
# null space: one zero eigenvalue per connected component
# --------------------------------------------------------------------------


def _union(*meshes):
    Vs, Fs, off = [], [], 0
    for V, F in meshes:
        Vs.append(V)
        Fs.append(F + off)
        off += V.shape[0]
    return np.vstack(Vs), np.vstack(Fs)


@pytest.mark.parametrize("method,subdiv", [("dense", 3), ("auto", 3), ("bands", 4)])
def test_two_components(method, subdiv):
    V1, F1 = _icosphere(subdiv)
    V2, F2 = _icosphere(subdiv, center=(3.0, 0.0, 0.0), radius=0.5)
    V, F = _union((V1, F1), (V2, F2))
    A, M = _matrices(V, F)
    info = {}
    lam, Phi = smallest_eigenpairs(A, M, 12, method=method, info=info)
    if method == "bands":
        # solved component by component, each with the iterative method
        assert [c["method"] for c in info["component_info"]] == ["bands", "bands"]
    _check_pairs(A, M, lam, Phi, 12)
    assert np.count_nonzero(lam == 0.0) == 2
    assert lam[2] > 1.0  # the first nonzero eigenvalue is 2 (unit sphere)
    # the null space is spanned by the two component indicators
    ind = np.zeros((V.shape[0], 2))
    ind[: V1.shape[0], 0] = 1
    ind[V1.shape[0]:, 1] = 1
    P = Phi[:, :2]
    proj = ind @ np.linalg.lstsq(ind, P, rcond=None)[0]
    assert np.max(np.abs(proj - P)) < 1e-8 * np.max(np.abs(P))


def test_many_identical_components():
    """14 identical spheres: every eigenvalue is 14-fold (more than a Lanczos
    block holds); the zero eigenvalue must come out exactly 14 times."""
    spheres = [_icosphere(2, center=(3.0 * k, 0.0, 0.0)) for k in range(14)]
    A, M = _matrices(*_union(*spheres))
    r = 30
    lam, Phi = smallest_eigenpairs(A, M, r, method="bands")
    _check_pairs(A, M, lam, Phi, r)
    assert np.count_nonzero(lam == 0.0) == 14
    # then the l = 1 eigenvalue of a sphere, 3 x 14 = 42 times (16 of them returned)
    np.testing.assert_allclose(lam[14:], lam[14], rtol=1e-10)
    assert 1.8 < lam[14] < 2.2


# --------------------------------------------------------------------------
# errors
# --------------------------------------------------------------------------


def test_r_larger_than_n_raises(ico642):
    A, M = ico642
    n = A.shape[0]
    with pytest.raises(ValueError, match="r="):
        smallest_eigenpairs(A, M, n + 1)
    with pytest.raises(ValueError):
        smallest_eigenpairs(A, M, 0)


def test_not_psd_raises(ico642):
    A, M = ico642
    with pytest.raises(ValueError, match="positive semidefinite"):
        smallest_eigenpairs(-A, M, 5, method="dense")
    with pytest.raises(ValueError, match="positive semidefinite"):
        smallest_eigenpairs(-A, M, 5, method="bands")


def test_unknown_method_raises(ico642):
    A, M = ico642
    with pytest.raises(ValueError, match="method"):
        smallest_eigenpairs(A, M, 5, method="lanczos")


@pytest.mark.parametrize("method", ["dense", "bands"])
def test_inputs_are_not_modified(method):
    """The solver drops explicit zeros and duplicates from a copy: the caller's matrices keep
    their arrays. (It once did so in place: an ROI's A lost its explicit zeros under another
    matrix sharing its arrays, and a later slice of that one corrupted the heap.)"""
    n = 2500 if method == "bands" else 60
    main = 2.0 * np.ones(n)
    off = -np.ones(n - 1)
    off[::7] = 0.0                              # explicit zeros in the stored pattern
    i = np.arange(n - 1)
    rows = np.concatenate([np.arange(n), i, i + 1])
    cols = np.concatenate([np.arange(n), i + 1, i])
    A = sp.csc_matrix((np.concatenate([main, off, off]), (rows, cols)), shape=(n, n))
    assert np.count_nonzero(A.data == 0) > 0
    M = sp.eye(n, format="csc")
    before = [x.copy() for x in (A.data, A.indices, A.indptr, M.data, M.indices, M.indptr)]
    ids = [id(x) for x in (A.data, A.indices, A.indptr)]
    lam, _ = smallest_eigenpairs(A, M, 5, method=method)
    after = (A.data, A.indices, A.indptr, M.data, M.indices, M.indptr)
    assert all(np.array_equal(a, b) for a, b in zip(before, after))
    assert [id(x) for x in (A.data, A.indices, A.indptr)] == ids
    assert np.all(np.diff(lam) >= 0)


def test_residuals_at_their_floor_inside_tol_are_accepted(ico642, monkeypatch):
    """A band whose residuals cannot reach the margin below the tolerance (their round-off
    floor: the 164k icosphere without CHOLMOD stopped at 5.3e-11 relative against a margin
    of 2.5e-11, and `figure scale` failed) is accepted when they are within the tolerance
    itself; the final residual check still judges the result. Made reproducible here by a
    margin no residual can reach."""
    from solvers.eigen import slicing

    A, M = ico642
    monkeypatch.setattr(slicing, "MARGIN", 1e-7)
    info = {}
    lam, Phi = smallest_eigenpairs(A, M, 30, method="bands", info=info)
    assert info["residual_floor"] <= 1e-10 and info["max_residual"] <= 1e-10
    # dense reference: ARPACK's shift-invert from a random start sometimes missed one copy of
    # the 5-fold eigenvalue at 28.67 that the 30th cuts through (1 run in 3 or so)
    import scipy.linalg as sla
    ref = sla.eigh(A.toarray(), M.toarray(), eigvals_only=True, subset_by_index=[0, 29])
    assert np.allclose(lam, ref, atol=1e-8)
    assert np.abs(Phi.T @ (M @ Phi) - np.eye(30)).max() <= 1e-10
