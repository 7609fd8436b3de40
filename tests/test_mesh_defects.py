"""Issue 18: meshes that are not clean load and every method edits them.

The synthetic corpus (arrays built here; the file-based cases are in the reader's tests):
a bowtie vertex, an edge in three and in four faces, a zero-area face, a sliver, a
duplicated face, unreferenced vertices and two components of which one has no handle. For
each: ``strict=True`` refuses it with the message of before, and the linear baselines, GLE
with an exact kernel, classic ARAP, the editor with both global steps and an ROI edit give
finite positions, handles met to 1e-10 of the diagonal, the unreferenced vertices and the
handle-free components at rest bit for bit, and energies that do not rise where the method
minimises one.
"""
from __future__ import annotations

import numpy as np
import pytest

import arap_gle as ag
from arap_gle import ROI, HandleError, Mesh, MeshError

BASE = ag.shapes.icosphere(2)
V0, F0 = np.array(BASE.V), np.array(BASE.F)
n0 = V0.shape[0]
SOUTH, NORTH = int(V0[:, 2].argmin()), int(V0[:, 2].argmax())


def _split(offset):
    """Face 0 (a, b, c) split at a point m of its edge (a, b), and the face (a, b, m) added:
    m at the midpoint (``offset`` 0) makes it zero-area; moved away from c by ``offset``
    edge lengths, a sliver. Every edge stays in two faces."""
    a, b, c = F0[0]
    mid = 0.5 * (V0[a] + V0[b])
    away = (mid - V0[c]) / np.linalg.norm(mid - V0[c])
    m = mid + offset * np.linalg.norm(V0[b] - V0[a]) * away
    F = np.vstack([F0[1:], [[a, n0, c], [n0, b, c], [a, b, n0]]])
    return np.vstack([V0, m]), F


def _fins(k):
    """k triangles hung on the edge (a, b) of face 0: that edge is in 2 + k faces."""
    a, b, c = F0[0]
    mid = 0.5 * (V0[a] + V0[b])
    V, F = [V0], [F0]
    for i in range(k):
        V.append((mid * (1.3 + 0.2 * i))[None])
        F.append([[a, b, n0 + i]])
    return np.vstack(V), np.vstack(F)


def _bowtie():
    """The sphere and its mirror image through its vertex of largest x, sharing only it."""
    v = int(V0[:, 0].argmax())
    W = 2 * V0[v] - V0
    keep = np.setdiff1d(np.arange(n0), [v])
    index = np.full(n0, -1)
    index[keep] = n0 + np.arange(keep.size)
    index[v] = v
    return np.vstack([V0, W[keep]]), np.vstack([F0, index[F0][:, [0, 2, 1]]])


def _unreferenced():
    """Three vertices in no face: one before the sphere's, two after."""
    V = np.vstack([[[9.0, 9, 9]], V0, [[5.0, 0, 0], [0, 5.0, 0]]])
    return V, F0 + 1


def _two_components():
    return np.vstack([V0, V0 + [3.0, 0, 0]]), np.vstack([F0, F0 + n0])


# name: (V, F, handles, strict needle or None, kinds found, vertices that must stay at rest)
def _corpus():
    out = {}
    V, F = _bowtie()
    out["bowtie"] = (V, F, [SOUTH, NORTH, V.shape[0] - 1], "non-manifold vertices", {"non-manifold-vertex"}, [])
    V, F = _fins(1)
    out["edge-in-3"] = (V, F, [SOUTH, NORTH], "non-manifold edges", {"non-manifold-edge"}, [])
    V, F = _fins(2)
    out["edge-in-4"] = (V, F, [SOUTH, NORTH], "non-manifold edges", {"non-manifold-edge"}, [])
    V, F = _split(0.0)
    out["zero-area"] = (V, F, [SOUTH, NORTH], "degenerate (zero-area) faces", {"degenerate-face"}, [])
    V, F = _split(1e-3)
    out["sliver"] = (V, F, [SOUTH, NORTH], None, {"negative-cotan-weight"}, [])
    out["duplicate"] = (V0, np.vstack([F0, F0[:1]]), [SOUTH, NORTH], "non-manifold edges",
                        {"duplicate-face", "non-manifold-edge"}, [])
    V, F = _unreferenced()
    out["unreferenced"] = (V, F, [SOUTH + 1, NORTH + 1], "unreferenced vertices (in no face): 0, 163, 164",
                           {"unreferenced-vertex"}, [0, n0 + 1, n0 + 2])
    V, F = _two_components()
    out["two-components"] = (V, F, [SOUTH, NORTH], None, set(), list(range(n0, 2 * n0)))
    return out


CORPUS = _corpus()
NAMES = list(CORPUS)


def _case(name):
    V, F, H, needle, kinds, rest = CORPUS[name]
    m = Mesh(V, F, name=name)
    H = np.asarray(H)
    C = m.V[H] + np.array([[0, 0, 0]] + [[0.1, 0, 0.3]] * (H.size - 1))
    return m, H, C, np.asarray(rest, dtype=np.int64)


def _check(m, U, H, C, rest, hard=True):
    assert U.shape == m.V.shape and np.all(np.isfinite(U))
    if hard:
        assert np.abs(U[H] - C).max() <= 1e-10 * m.bbox_diagonal
    if rest.size:
        assert np.array_equal(U[rest], m.V[rest])  # bit for bit


def _monotone(energies):
    e = np.asarray(energies)
    assert np.all(np.diff(e) <= 1e-10 * max(1.0, abs(e[0])))


@pytest.mark.parametrize("name", NAMES)
def test_loads_and_strict_refuses_with_the_old_message(name):
    V, F, H, needle, kinds, rest = CORPUS[name]
    m = Mesh(V, F, name=name)
    d = m.diagnosis
    assert {f.kind for f in d.findings} == kinds
    assert d.clean == (m.laplacian == "cotan")
    assert d.clean == (not (kinds - {"negative-cotan-weight"}))
    if needle is None:
        assert Mesh(V, F, name=name, strict=True).n == m.n
    else:
        with pytest.raises(MeshError, match=f"^{name}: " + needle.replace("(", r"\(").replace(")", r"\)")):
            Mesh(V, F, name=name, strict=True)
    assert np.all(m.mass > 0) and np.all(np.isfinite(m.L.data))
    assert abs(m.L - m.L.T).max() <= 1e-12 * abs(m.L).max()
    assert np.abs(np.asarray(m.L.sum(axis=1))).max() <= 1e-12 * abs(m.L).max()
    if m.laplacian == "intrinsic":  # all weights ≥ 0
        off = m.L - __import__("scipy.sparse", fromlist=["diags"]).diags(m.L.diagonal())
        assert off.min() >= 0
    import json
    json.dumps(d.to_dict())
    assert d.summary().startswith(f"{name}: ")
    assert (d.warning() == "") == (not (kinds - {"negative-cotan-weight"}))


def test_diagnosis_counts():
    d = Mesh(*_fins(2)).diagnosis
    f = d.finding("non-manifold-edge")
    a, b = sorted(F0[0][:2])
    assert f.count == 1 and f.ids == ((a, b),) and f.element == "edge"
    assert d.genus is None and not d.manifold
    d = Mesh(*_split(0.0)).diagnosis
    assert d.genus == 0 and d.manifold and d.finding("degenerate-face").ids == (F0.shape[0] + 1,)
    d = Mesh(*_two_components()).diagnosis
    assert (d.n_components, d.genus, d.boundary_loops, d.clean) == (2, 0, 0, True)
    d = Mesh(*_unreferenced()).diagnosis
    assert d.n_components == 1 and d.finding("unreferenced-vertex").ids == (0, n0 + 1, n0 + 2)
    d = Mesh(*_bowtie()).diagnosis
    assert d.finding("non-manifold-vertex").ids == (int(V0[:, 0].argmax()),)
    # an open square: one boundary loop, genus 0; the smallest angle is 45 degrees
    sq = Mesh([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.0]], [[0, 1, 2], [0, 2, 3]]).diagnosis
    assert (sq.boundary_loops, sq.genus, sq.n_components) == (1, 0, 1)
    assert sq.smallest_angle == pytest.approx(45.0)
    assert Mesh(*_split(1e-3)).diagnosis.smallest_angle < 0.2


def test_faces_with_a_repeated_index_are_only_degenerate():
    """[0, 1, 1] and [2, 2, 2] add no edge (the tetrahedron stays manifold, genus 0); a mesh
    whose every face is degenerate is refused."""
    V = V0[:4] * 0 + np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
    F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    for extra in ([0, 1, 1], [2, 2, 2]):
        d = Mesh(V, np.vstack([F, extra])).diagnosis
        assert [f.kind for f in d.findings] == ["degenerate-face"] and d.genus == 0 and d.manifold
    with pytest.raises(MeshError, match="every face is degenerate"):
        Mesh(np.zeros((4, 3)), F)


def test_cotan_on_degenerate_faces_is_refused_and_unknown_laplacian():
    with pytest.raises(MeshError, match="cotangent Laplacian is undefined on degenerate.*laplacian='intrinsic'"):
        Mesh(*_split(0.0), laplacian="cotan")
    with pytest.raises(MeshError, match="unknown laplacian 'robust'"):
        Mesh(V0, F0, laplacian="robust")


def test_unreferenced_vertex_is_no_handle():
    m, H, C, rest = _case("unreferenced")
    for call in (lambda: ag.naive_laplacian(m, [0, 5], m.V[[0, 5]]),
                 lambda: ag.arap(m, [5, n0 + 2], m.V[[5, n0 + 2]], energy="spokes"),
                 lambda: ag.gle_solve(ag.ExactKernel(m, "gradient"), [5, 0], np.zeros((2, 3)))):
        with pytest.raises(HandleError, match="vertex (0|164) is in no face"):
            call()


@pytest.mark.parametrize("name", NAMES)
def test_linear_baselines(name):
    m, H, C, rest = _case(name)
    for f in (ag.naive_laplacian, ag.gradient_editing):
        _check(m, f(m, H, C), H, C, rest)
        _check(m, f(m, H, C, gamma=0.1), H, C, rest, hard=False)


@pytest.mark.parametrize("name", NAMES)
def test_gle_exact_kernels(name):
    m, H, C, rest = _case(name)
    for kind in ("gradient", "bilaplacian"):
        K = ag.ExactKernel(m, kind)
        _check(m, m.V + ag.gle_solve(K, H, C - m.V[H]), H, C, rest)
    # GLE with the exact bi-Laplacian kernel is naive Laplacian editing
    U = m.V + ag.gle_solve(ag.ExactKernel(m, "bilaplacian"), H, C - m.V[H])
    assert np.abs(U - ag.naive_laplacian(m, H, C)).max() <= 1e-8 * m.bbox_diagonal


@pytest.mark.parametrize("name", NAMES)
def test_rotation_editing(name, monkeypatch):
    """rotation-gle on every defect, through K[H, H] and with the handles eliminated: before
    session 10 a zero-area face gave NaN gradients (a HandleError about NaN displacements),
    an unreferenced vertex or a component without handles a numpy shape error, and a
    component without handles was turned by the reference rotation."""
    import warnings

    import arap_gle.methods.linear as linear

    m, H, C, rest = _case(name)
    z = m.V[:, 2]
    caps = np.flatnonzero(z < z.min() + 0.3)                      # a region handle (no
    caps = caps[np.isin(caps, m.F) & ~np.isin(caps, rest)]        # rest, referenced)
    Hr = np.r_[H, np.setdiff1d(caps, H)]
    Cr = np.r_[C, m.V[np.setdiff1d(caps, H)]]
    for thr in (10 ** 9, 0):
        monkeypatch.setattr(linear, "ELIMINATION_HANDLES", thr)
        for HH, CC in ((H, C), (Hr, Cr)):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)   # point groups: no rotation
                res = ag.rotation_editing(m, HH, CC)
            assert res.stop == "direct", res.reason
            _check(m, res.U, HH, CC, rest)
            assert np.isfinite(res.energy)
            R = res.info["rotations"]
            if rest.size:
                assert np.abs(R[rest] - np.eye(3)).max() <= 1e-12


@pytest.mark.parametrize("name", NAMES)
def test_classic_arap(name):
    m, H, C, rest = _case(name)
    res = ag.arap(m, H, C, energy="spokes", iterations=15)
    _check(m, res.U, H, C, rest)
    _monotone(res.energies)
    if m.laplacian == "cotan":
        res = ag.arap(m, H, C, iterations=15)
        _check(m, res.U, H, C, rest)
        _monotone(res.energies)
    else:
        # named, spokes and rims is refused on the intrinsic Laplacian; not named, the
        # defaults run (spokes) with every entry point: arap, the editor, the registry
        with pytest.raises(MeshError, match="spokes_and_rims.*intrinsic.*energy='spokes'"):
            ag.arap(m, H, C, energy="spokes_and_rims", iterations=1)
        res = ag.arap(m, H, C, iterations=15)
        _check(m, res.U, H, C, rest)
        _monotone(res.energies)
        assert ag.Editor(m).energy.energy == "spokes"
        from arap_gle.methods.registry import make_solver
        for name in ("arap", "arap-gle"):
            solver = make_solver(m, {"name": name})
            assert solver.params["energy"] == "spokes"
            _check(m, solver.solve(H, C).U, H, C, rest)


@pytest.mark.parametrize("step", ["correction", "subspace"])
@pytest.mark.parametrize("name", NAMES)
def test_editor(name, step):
    m, H, C, rest = _case(name)
    kw = {"kernel": ag.SpectralKernel(m, 40, "gradient", progress=False)} if step == "subspace" else {}
    ed = ag.Editor(m, energy="spokes", step=step, **kw)
    res = ed.solve(H, C, iterations=15, tol=0)
    _check(m, res.U, H, C, rest)
    if ed.minimizes:
        _monotone(res.energies)


@pytest.mark.parametrize("name", NAMES)
def test_roi_edits(name):
    m, H, C, rest = _case(name)
    roi = ROI.grow(m, H, 3)
    for U in (ag.naive_laplacian(m, H, C, roi=roi).copy(),
              ag.arap(m, H, C, energy="spokes", iterations=10, roi=roi).U,
              ag.Editor(m, energy="spokes", roi=roi).solve(H, C, iterations=10).U):
        _check(m, U, H, C, rest)
        assert np.array_equal(U[roi.fixed], m.V[roi.fixed])


def test_free_component_with_spectral_and_wavelet_kernels():
    """Two identical components: the eigenbasis's two zero modes mix them; the handle-free
    one stays at rest anyway. Wavelets (soft constraints) on free components, unreferenced
    vertices and non-manifold edges; the eigenbasis skips unreferenced vertices."""
    m, H, C, rest = _case("two-components")
    for K in (ag.SpectralKernel(m, 30, "bilaplacian", progress=False),):
        U = m.V + ag.gle_solve(K, H, C - m.V[H])
        _check(m, U, H, C, rest)
    for name in ("two-components", "unreferenced", "edge-in-4"):
        m, H, C, rest = _case(name)
        # the τ-stepped operator with 8 levels, and the heat default (its levels by its rule)
        for K in (ag.WaveletKernel(m, "mesh-linear", levels=8, progress=False),
                  ag.WaveletKernel(m, "mesh", progress=False)):
            _check(m, m.V + ag.gle_solve(K, H, C - m.V[H], gamma=1e-3), H, C, rest, hard=False)
    m, H, C, rest = _case("unreferenced")
    lam, Phi = ag.eigenbasis(m, 10, cache=False, progress=False)
    assert np.all(Phi[rest] == 0) and abs(lam[0]) < 1e-9 and lam[1] > 1e-3
    U = m.V + ag.gle_solve(ag.SpectralKernel(m, 30, "bilaplacian", progress=False), H, C - m.V[H])
    _check(m, U, H, C, rest)
