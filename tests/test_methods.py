"""Methods by name (scenes and the CLI), eigenbasis caching, the truncation study."""
import numpy as np
import pytest

import arap_gle as ag
from arap_gle.methods.registry import METHODS, make_solver
from arap_gle.study.truncation import truncation_study
from meshdata import knight_frame


def test_every_method_solves_through_the_registry():
    m, H, bc = knight_frame(0.3)
    ref = ag.arap(m, H, bc, iterations=10).U
    for name in ["naive-laplacian", "gradient", "arap", "libigl-arap", "gle", "arap-gle"]:
        params = {"name": name}
        if name in ("arap", "libigl-arap", "arap-gle"):
            params["iterations"] = 10
        if name == "arap-gle":
            params["tol"] = 0.0
        res = make_solver(m, params).solve(H, bc)
        assert np.isfinite(res.U).all() and res.energies and res.reason, name
        if name in ("arap", "arap-gle"):
            assert np.abs(res.U - ref).max() < 1e-9 * m.bbox_diagonal, name
    gle = make_solver(m, {"name": "gle", "kernel": {"type": "exact", "penalty": "bilaplacian"}}).solve(H, bc)
    assert np.abs(gle.U - ag.naive_laplacian(m, H, bc)).max() < 1e-9 * m.bbox_diagonal


@pytest.mark.parametrize("params, needle", [
    ({"name": "arapp"}, "did you mean 'arap'"),
    ({"name": "arap", "iteratons": 3}, "did you mean 'iterations'"),
    ({"name": "arap", "iterations": "many"}, "'iterations' must be a number"),
    ({"name": "gle", "kernel": {"type": "spectal"}}, "did you mean 'spectral'"),
    ({"name": "gle", "kernel": {"type": "spectral", "rr": 3}}, "did you mean 'r'"),
    ({"name": "gle", "kernel": {"type": "spectral", "r": 0}}, "r must be a whole number"),
    ({"name": "arap-gle", "accelerate": "fast"}, "'accelerate' must be one of"),
])
def test_bad_method_parameters(params, needle):
    m, _, _ = knight_frame(0.3)
    with pytest.raises(ValueError) as e:
        make_solver(m, params)
    assert needle in str(e.value)


def test_registry_lists_parameters():
    assert {"kernel", "gamma", "accelerate", "energy", "iterations", "tol"} <= METHODS["arap-gle"].keys
    assert "null_space" in METHODS["gle"].keys


def test_eigenbasis_disk_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("ARAP_GLE_CACHE", str(tmp_path))
    m = ag.shapes.icosphere(2)
    lam, Phi = ag.eigenbasis(m, 30, progress=False)
    assert list(tmp_path.glob("eigenbasis-*.npz"))
    import solvers.eigen as se

    def boom(*a, **k):
        raise AssertionError("eigen-solver called although the basis is cached")
    monkeypatch.setattr(se, "smallest_eigenpairs", boom)
    m2 = ag.Mesh(m.V, m.F)  # a fresh mesh object: no in-memory cache, same content
    lam2, Phi2 = ag.eigenbasis(m2, 30, progress=False)
    assert np.array_equal(lam, lam2) and np.array_equal(Phi, Phi2)
    with pytest.raises(ValueError, match="between 1 and n"):
        ag.eigenbasis(m2, m.n + 1)


def test_eigenbasis_multiplicities_and_orthonormality():
    m = ag.shapes.icosphere(4)  # 2562 vertices
    lam, Phi = ag.eigenbasis(m, 25, progress=False)
    assert np.abs(Phi.T @ (m.mass[:, None] * Phi) - np.eye(25)).max() < 1e-8
    res = np.linalg.norm(m.A @ Phi - m.M @ Phi * lam, axis=0)
    assert res.max() < 1e-8 * abs(lam).max()
    # clusters of the sphere's spectrum: 1, 3, 5, 7, 9 (l(l+1) with multiplicity 2l+1)
    gaps = np.flatnonzero(np.diff(lam) > 0.05 * np.maximum(lam[1:], 1.0)) + 1
    sizes = np.diff(np.r_[0, gaps, 25])
    assert list(sizes) == [1, 3, 5, 7, 9]
    assert abs(lam[0]) < 1e-9
    import scipy.sparse.linalg as spla
    ref = np.sort(spla.eigsh(m.A, k=25, M=m.M, sigma=-1e-3, which="LM")[0])
    assert np.abs(lam - ref).max() < 1e-8 * ref.max()


def test_truncation_study_converges_to_exact():
    m = ag.shapes.icosphere(2)
    H = np.array([m.V[:, 2].argmin(), m.V[:, 2].argmax()])
    C = m.V[H] + [[0, 0, 0], [0, 0, 1.0]]
    rows = truncation_study(m, H, C, [5, 20, 80, m.n], progress=False)
    d = [r["max"] for r in rows]
    assert d[-1] < 1e-9            # all eigenpairs: the exact kernel
    assert d[0] > d[1] > d[-1] and d[0] > 1e-3
    assert all(r["handle"] < 1e-9 for r in rows)   # two handles: still interpolated
