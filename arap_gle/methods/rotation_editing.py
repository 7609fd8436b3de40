"""Rotation-aware linear editing: handle rotations propagated over the surface by GLE, then
one Poisson solve of the rotated rest gradients (issue 22, steps 1–2; paper §9).

1. **Group rotations.** Every handle group gets a rotation ``R_g``: given (``rotations=``),
   or the best-fit (Kabsch) rotation of the group's rest positions onto its targets. A group
   whose rest positions are fewer than three non-collinear points has no rotation (in an
   in-plane edit of a planar mesh: fewer than two distinct points): it constrains positions
   only (a ``RuntimeWarning`` says so).
2. **Propagation.** Rotations are blended in the log map relative to a reference ``R₀``:
   ``ω_g = log(R₀ᵀ R_g)`` is spread by GLE with hard constraints (any kernel: exact, spectral,
   wavelets, on an ROI), and every vertex gets ``R(v) = R₀ exp(ω(v))``, a proper rotation
   by construction. ``R₀`` is the identity on an ROI (the fixed region does not turn, and ROI
   kernels vanish there) and otherwise the chordal mean of the group rotations
   (sign-aligned quaternions, averaged): a single rotation is then ``ω = 0`` everywhere and
   propagates exactly as itself with *any* kernel, whether or not it reproduces constants.
   Two quaternions orthogonal in R⁴ (rotations half a turn apart) cannot be sign-aligned;
   the first group's sign is kept and a ``RuntimeWarning`` names the groups. A relative
   rotation of exactly π (``|ω| = π``) has an ambiguous direction (a half-turn clockwise
   or anticlockwise gives the same targets); scipy's choice is kept and a warning says so.
3. **Poisson solve** (Yu et al. 2004; Zayer et al. 2005): every face ``f`` (every tet on a
   :class:`~arap_gle.mesh.tetmesh.TetMesh`) gets ``R_f = R₀ exp(mean of ω at its corners)``
   and the positions minimise ``Σ_f |f| ‖∇U_f − R_f ∇V_f‖²`` (``|f|`` its area or volume),
   i.e. ``A u = Gᵀ D (∇V R_fᵀ)`` (``A = GᵀDG`` the cotangent stiffness, of the surface or
   the volume: igl's ``grad`` on tets with the tet volumes gives libigl's tet ``cotmatrix``). ``u`` is solved without handles (the mesh's one
   factorisation of ``A``; on an ROI the Dirichlet problem) and the handles are met by the GLE
   correction ``U = u + K[:, H] a + N b`` with the same kernel (NOTES.md §4). With the exact
   gradient kernel this is the handle-constrained minimiser itself: the Poisson editor with
   harmonically interpolated rotations (Zayer et al.), :func:`harmonic_poisson_editing`.

Also here: :func:`laplacian_surface_editing`, Sorkine et al. 2004 (implicitly linearised
per-vertex similarity transforms), the classic linear rotation-aware baseline.
"""
from __future__ import annotations

import warnings

import igl
import numba
import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial.transform import Rotation

from solvers.cholesky import cholesky
from solvers.threads import single_threaded_blas

from ..errors import HandleError
from ..gle import GLEProblem
from ..handles import check_handles
from ..kernels.roi import check_kernel_roi
from ..mesh.poisson import poisson_solver
from ..mesh.roi import edge_graph, resolve_roi
from ..cache import memo, array_key
from ..result import HARD_TOL, EditResult
from ..validate import check_gamma
from .arap_energy import arap_energy, default_energy, planar_edit
from . import linear
from .roi_energy import roi_arap_energy

__all__ = ["rotation_editing", "DirectEditResult", "LazyInfo", "rotation_start", "rotation_start_state", "StartRotations", "harmonic_poisson_editing",
           "laplacian_surface_editing", "handle_groups", "group_rotations", "propagate_rotations"]


# ---------------------------------------------------------------------------- lazy results
class DirectEditResult(EditResult):
    """An :class:`~arap_gle.result.EditResult` whose ``energies`` may be given as a function
    (no argument, returning the list), called when ``energies`` (or ``energy``) is first read.

    A direct edit's cost is then its solves: the ARAP energy of the shape (0.15–0.3 s at 164k
    vertices, as much as a solve) is paid by whoever reads it, once. Pickled, copied and
    compared as a plain ``EditResult`` with the energies evaluated.

    >>> import numpy as np
    >>> r = DirectEditResult(U=np.zeros((2, 3)), energies=lambda: [1.5])
    >>> r.energy, r.__reduce__()[0].__name__
    (1.5, 'EditResult')
    """

    @property
    def energies(self):
        e = self.__dict__.get("_energies")
        if callable(e):
            e = self.__dict__["_energies"] = list(e())
        return e

    @energies.setter
    def energies(self, value):
        self.__dict__["_energies"] = value

    def __reduce__(self):
        import dataclasses
        return EditResult, tuple(getattr(self, f.name) for f in dataclasses.fields(EditResult))


class LazyInfo(dict):
    """A result's ``info`` dict with entries made when first read (``lazy``: key → function
    of no argument): ``info["rotations"]`` of :func:`rotation_editing`, n Rodrigues formulas
    that no step of the edit needs. Every read (``[]``, ``get``, ``items``, ``values``,
    iteration into another dict, pickling) sees the made value.

    >>> d = LazyInfo({"a": 1}, b=lambda: 2)
    >>> sorted(d), d["b"], dict(d) == {"a": 1, "b": 2}
    (['a', 'b'], 2, True)
    """

    def __init__(self, items, **lazy):
        super().__init__(items)
        self._lazy = lazy
        for k in lazy:
            dict.__setitem__(self, k, None)

    def _make(self, key=None):
        for k in ([key] if key is not None else list(self._lazy)):
            make = self._lazy.pop(k, None)
            if make is not None and dict.__contains__(self, k):
                dict.__setitem__(self, k, make())

    def __getitem__(self, key):
        if key in self._lazy:
            self._make(key)
        return dict.__getitem__(self, key)

    def get(self, key, default=None):
        return self[key] if key in self else default

    def __iter__(self):  # not dict's own iterator: dict(d) and {**d} then read through []
        return iter(list(dict.keys(self)))

    def items(self):
        self._make()
        return dict.items(self)

    def values(self):
        self._make()
        return dict.values(self)

    def copy(self):
        self._make()
        return dict(dict.items(self))

    def setdefault(self, key, default=None):
        if key in self._lazy:  # dict's own would hand back the placeholder
            self._make(key)
        return dict.setdefault(self, key, default)

    def popitem(self):
        self._make()
        return dict.popitem(self)

    def pop(self, key, *default):
        if key in self._lazy:
            self._make(key)
        return dict.pop(self, key, *default)

    def __setitem__(self, key, value):
        self._lazy.pop(key, None)
        dict.__setitem__(self, key, value)

    def __eq__(self, other):
        self._make()
        return dict.__eq__(self, other)

    __hash__ = None

    def __repr__(self):
        self._make()
        return dict.__repr__(self)

    def __reduce__(self):
        self._make()
        return dict, (dict(dict.items(self)),)


# ---------------------------------------------------------------------------- groups
def handle_groups(mesh, H) -> np.ndarray:
    """(l,) group label of every handle: the connected components of the mesh's edge graph
    restricted to the handles, numbered in order of first appearance in ``H``."""
    G = edge_graph(mesh)[H][:, H]
    _, lab = connected_components(G, directed=False)
    _, first, inv = np.unique(lab, return_index=True, return_inverse=True)
    order = np.argsort(np.argsort(first))  # renumber by first appearance
    return order[inv].astype(np.int64)


def _check_groups(groups, l):
    g = np.asarray(groups)
    if g.shape != (l,) or not np.issubdtype(g.dtype, np.integer):
        raise HandleError(f"groups must be an integer array of shape ({l},) (one label per handle), "
                          f"got {g.dtype} of shape {g.shape}")
    _, inv = np.unique(g, return_inverse=True)
    return inv.astype(np.int64)


def group_rotations(mesh, H, C, groups):
    """``(R, defined)``: (g, 3, 3) the best-fit rotation of every group (Kabsch: the proper
    rotation minimising ``Σ ‖R (v − v̄) − (c − c̄)‖²`` over its handles) and (g,) whether it is
    defined (at least three non-collinear rest positions; in an in-plane edit of a planar
    mesh, :func:`~arap_gle.methods.arap_energy.planar_edit`, two distinct ones: the rotation
    about z, ``θ = atan2(Σ p × q, Σ p · q)``, e.g. of a clamped straight edge)."""
    k = int(groups.max()) + 1
    R = np.tile(np.eye(3), (k, 1, 1))
    ok = np.zeros(k, bool)
    plane = planar_edit(mesh, C)
    for g in range(k):
        ids = np.flatnonzero(groups == g)
        P = mesh.V[H[ids]] - mesh.V[H[ids]].mean(axis=0)
        Q = C[ids] - C[ids].mean(axis=0)
        s = np.linalg.svd(P, compute_uv=False)
        if plane and ids.size >= 2 and s[0] > 0:
            t = np.arctan2(np.sum(P[:, 0] * Q[:, 1] - P[:, 1] * Q[:, 0]), np.sum(P[:, :2] * Q[:, :2]))
            R[g, :2, :2] = [[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]]
            ok[g] = True
            continue
        if ids.size < 3 or s[1] <= 1e-10 * max(s[0], 1e-300):
            continue
        U_, _, Vt = np.linalg.svd(P.T @ Q)
        d = np.sign(np.linalg.det(Vt.T @ U_.T)) or 1.0
        R[g] = Vt.T @ np.diag([1.0, 1.0, d]) @ U_.T
        ok[g] = True
    return R, ok


def _reference(Rg, use_identity):
    """``R₀``: the identity, or the normalised sum of the group quaternions sign-aligned to
    the first group's (module docstring); warns about groups that cannot be aligned."""
    if use_identity or Rg.shape[0] == 0:
        return np.eye(3)
    q = Rotation.from_matrix(Rg).as_quat()
    dots = q @ q[0]
    tied = np.flatnonzero(np.abs(dots) < 1e-8)
    if tied.size:
        warnings.warn(f"handle groups {tied.tolist()} are half a turn from group 0 (antipodal-"
                      "orthogonal quaternions: no sign alignment exists); their quaternion sign is "
                      "kept as given and the reference rotation is the resulting mean",
                      RuntimeWarning, stacklevel=4)
    q = np.where(dots[:, None] < 0, -q, q)
    m = q.sum(axis=0)
    if np.linalg.norm(m) < 1e-12:
        return Rg[0]
    return Rotation.from_quat(m / np.linalg.norm(m)).as_matrix()


def _log_rotations(Rg, reference, stacklevel=6):
    """(g, 3) ``ω_g = log(R₀ᵀ R_g)``; a half turn's direction is ambiguous (a warning at the
    caller of :func:`rotation_editing`: ``stacklevel`` counts the frames from here)."""
    W = Rotation.from_matrix(reference.T @ Rg).as_rotvec()
    half = np.flatnonzero(np.linalg.norm(W, axis=1) > np.pi - 1e-9)
    if half.size:
        warnings.warn(f"handle groups {half.tolist()} are turned by half a turn from the reference "
                      "rotation: the direction of the turn cannot be told from positions; taking "
                      f"rotation vectors {W[half].round(6).tolist()} (pass rotations= to choose)",
                      RuntimeWarning, stacklevel=stacklevel)
    return W


def propagate_rotations(kernel, H, Rg, group_of, reference):
    """(n, 3) the log-map field ``ω`` (module docstring, step 2): GLE with hard constraints of
    ``ω_g = log(R₀ᵀ R_g)`` on the handles ``H`` (mesh ids; ``group_of`` their groups)."""
    W = _log_rotations(Rg, reference)
    prob = gle_problem(kernel, H, 0.0)
    f = gle_field(prob, W[group_of])
    roi = prob.roi
    return (f if roi is None else roi.expand(f, base=0)), prob


#: handle sets whose problem a kernel keeps (``kernel._rotation_problems``: on the kernel, not
#: in a module-level weak map, whose values would keep their kernel alive)
_KEEP = 2


def gle_problem(kernel, H, gamma):
    """The :class:`~arap_gle.gle.GLEProblem` of ``(kernel, H, gamma)``, kept on the kernel
    for its last ``_KEEP`` handle sets: ``K[H, H]`` is made once for the rotations' GLE and
    the position correction of one edit, and once for all the frames of a handle set (an
    animation, a dragged handle: same handles, new targets)."""
    kept = getattr(kernel, "_rotation_problems", None)
    if kept is None:
        kept = {}
        try:
            kernel._rotation_problems = kept
        except AttributeError:  # a kernel that takes no attribute: nothing kept
            return GLEProblem(kernel, H, gamma)
    key = (np.asarray(H, dtype=np.int64).tobytes(), float(gamma))
    prob = kept.pop(key, None)
    if prob is None:
        prob = GLEProblem(kernel, H, gamma)
        prob.edits = 0
    kept[key] = prob  # most recent last
    while len(kept) > _KEEP:
        kept.pop(next(iter(kept)))
    return prob


def gle_field(prob, D):
    """``K[:, H] a + N b`` of a :class:`~arap_gle.gle.GLEProblem` on its own (local) ids.

    In the first edit of a problem by ``kernel.apply``: a one-shot edit does not pay for
    keeping ``K[:, H]`` (l solves for an exact kernel). From a problem's second edit on (an
    animation, a dragged handle) by ``GLEProblem.solve_local``, which keeps ``K[:, H]`` when
    it is cheaper than what ``apply`` reads: the rotations and the correction are then two
    products with it, and the Poisson solve is the edit's only solve."""
    if prob.solver != "lu" or getattr(prob, "edits", 0) >= 1:
        return prob.solve_local(D)
    return prob.field(*prob.coefficients(D))


@numba.njit(cache=True, inline="always")
def _rodrigues(wx, wy, wz, out):
    """``out`` (3, 3) := ``exp([ω]×)`` (Rodrigues; Taylor terms below 1e-6 rad, where
    ``sin θ / θ`` and ``(1 − cos θ) / θ²`` lose digits)."""
    t2 = wx * wx + wy * wy + wz * wz
    if t2 < 1e-12:
        a, b = 1.0 - t2 / 6.0, 0.5 - t2 / 24.0
    else:
        t = np.sqrt(t2)
        a, b = np.sin(t) / t, (1.0 - np.cos(t)) / t2
    out[0, 0] = 1.0 - b * (wy * wy + wz * wz)
    out[1, 1] = 1.0 - b * (wx * wx + wz * wz)
    out[2, 2] = 1.0 - b * (wx * wx + wy * wy)
    out[0, 1] = b * wx * wy - a * wz
    out[1, 0] = b * wx * wy + a * wz
    out[0, 2] = b * wx * wz + a * wy
    out[2, 0] = b * wx * wz - a * wy
    out[1, 2] = b * wy * wz - a * wx
    out[2, 1] = b * wy * wz + a * wx


@numba.njit(cache=True)
def _exp_all(R0, W, out):
    """``out[i] = R₀ exp(W[i])`` for (k, 3) ``W``."""
    E = np.empty((3, 3))
    for i in range(W.shape[0]):
        _rodrigues(W[i, 0], W[i, 1], W[i, 2], E)
        for r in range(3):
            for c in range(3):
                out[i, r, c] = R0[r, 0] * E[0, c] + R0[r, 1] * E[1, c] + R0[r, 2] * E[2, c]


@numba.njit(cache=True)
def _rotated_divergence(R0, W, F, P, b):
    """``b := Σ_f Σ_c e_{F[f, c]} (E_f P[f, c])ᵀ`` with ``E_f = exp(mean of W at the corners of
    F[f])``: the divergence ``Gᵀ D T`` of the rotated rest gradients ``T_f = ∇V_f E_fᵀ`` in
    one pass over the elements, no (3m, 3) ``T`` and no sparse product. ``P[f, c] =
    |f| ∇V_fᵀ ∇φ_c`` (:func:`_divergence_weights`), since ``Σ_d ∂_d φ_c (|f| ∇V_f E_fᵀ)[d, a]
    = (E_f P[f, c])[a]``; the reference ``R₀`` (``R_f = R₀ E_f``) is applied once per
    vertex to the sum, not per element. Triangles or tets: ``F`` (m, 3) or (m, 4)."""
    m, k = F.shape
    b[:] = 0.0
    E = np.empty((3, 3))
    for f in range(m):
        w0 = w1 = w2 = 0.0
        for c in range(k):
            v = F[f, c]
            w0 += W[v, 0]
            w1 += W[v, 1]
            w2 += W[v, 2]
        _rodrigues(w0 / k, w1 / k, w2 / k, E)
        for c in range(k):
            v = F[f, c]
            p0, p1, p2 = P[f, c, 0], P[f, c, 1], P[f, c, 2]
            for a in range(3):
                b[v, a] += E[a, 0] * p0 + E[a, 1] * p1 + E[a, 2] * p2
    for v in range(b.shape[0]):
        y0, y1, y2 = b[v, 0], b[v, 1], b[v, 2]
        for a in range(3):
            b[v, a] = R0[a, 0] * y0 + R0[a, 1] * y1 + R0[a, 2] * y2


def _exp(reference, W):
    """(k, 3, 3) ``R₀ exp(ω)`` for (k, 3) ``ω``."""
    W = np.ascontiguousarray(W, dtype=np.float64)
    out = np.empty((W.shape[0], 3, 3))
    _exp_all(np.ascontiguousarray(reference, dtype=np.float64), W, out)
    return out


# ---------------------------------------------------------------------------- Poisson step
def elements(mesh):
    """(m, 3) faces or (m, 4) tets: the elements whose gradients the Poisson step rotates."""
    T = getattr(mesh, "T", None)
    return mesh.F if T is None else T


def _element_gradients(mesh, F):
    """``(GP, vol, GV)`` of the elements ``F`` (faces or tets): ``GP[f, c]`` the gradient of
    corner ``c``'s hat function on ``f`` (the entries of igl's (3m, n) ``grad``), their areas
    or volumes, and the rest gradients (m, 3, 3) ``GV[f, d] = ∂V/∂x_d`` on ``f``."""
    m, k = F.shape
    G = sp.csr_matrix(igl.grad(mesh.V, F))
    rows = (np.arange(3)[None, None, :] * m + np.arange(m)[:, None, None]).repeat(k, axis=1)
    cols = np.broadcast_to(F[:, :, None], (m, k, 3))
    GP = np.ascontiguousarray(np.asarray(G[rows.ravel(), cols.ravel()]).reshape(m, k, 3))
    vol = np.abs(np.ravel(igl.volume(mesh.V, F) if k == 4 else 0.5 * igl.doublearea(mesh.V, F)))
    GV = np.ascontiguousarray((G @ mesh.V).reshape(3, m, 3).transpose(1, 0, 2))
    # a zero-area (zero-volume) element has no gradient (igl divides by its area): it
    # contributes nothing to the Poisson step, |f| = 0, instead of NaN
    flat = ~(np.isfinite(GP).all(axis=(1, 2)) & np.isfinite(GV).all(axis=(1, 2))) | (vol == 0)
    if flat.any():
        GP[flat], GV[flat], vol[flat] = 0.0, 0.0, 0.0
    return GP, np.ascontiguousarray(vol, dtype=np.float64), GV


def rotated_gradient_rhs(mesh, reference, W, faces=None):
    """(n, 3) ``Gᵀ D T``: the divergence of the rest gradients rotated per element,
    ``T_f = ∇V_f R_fᵀ`` with ``R_f = R₀ exp(mean of ω at the corners of f)`` (the
    right-hand side of ``A u = b`` for ``min Σ_f |f| ‖∇U_f − R_f ∇V_f‖²``, ``|f|`` the
    element's area, or volume on a tet mesh; ``D = diag(|f|)``).

    Parameters
    ----------
    mesh : Mesh or TetMesh
    reference : (3, 3) ``R₀``
    W : (n, 3) ``ω``, the log-map field
    faces : (m',) int, optional — only these elements (an ROI's)
    """
    key = ("divergence_weights",) if faces is None else ("divergence_weights", array_key(faces))
    F, P = memo(mesh, key, lambda: _divergence_weights(mesh, faces))
    b = np.empty((mesh.n, 3))
    _rotated_divergence(np.ascontiguousarray(reference, dtype=np.float64),
                        np.ascontiguousarray(W, dtype=np.float64), F, P, b)
    return b


def _divergence_weights(mesh, faces=None):
    """``(F, P)``: the elements (int64, contiguous) and (m, k, 3) ``P[f, c] = |f| ∇V_fᵀ ∇φ_c``
    (``∇φ_c`` the gradient of corner ``c``'s hat function on ``f``, ``∇V_f`` (3, 3) the rest
    gradients there: :func:`_element_gradients`), what :func:`_rotated_divergence` reads —
    per mesh, so that an edit reads one (m, k, 3) array instead of three."""
    F = np.ascontiguousarray(elements(mesh) if faces is None else elements(mesh)[faces], dtype=np.int64)
    GP, vol, GV = _element_gradients(mesh, F)
    P = np.ascontiguousarray(vol[:, None, None] * np.einsum("fcd,fde->fce", GP, GV))
    return F, P


def _fix_translation(mesh, u, H, C):
    """Shift every component of ``u`` so its handles' mean residual is 0 (the translation of
    ``u`` is free; kernels without unpenalised constants then correct no translation)."""
    if mesh.n_components == 1:  # one shift: no (n,) masks
        u += (C - u[H]).mean(axis=0)
        return u
    comp = mesh.component_labels
    for c in np.unique(comp[H]):
        sel = comp[H] == c
        u[comp == c] += (C[sel] - u[H[sel]]).mean(axis=0)
    return u


def rotation_editing(mesh, handles, targets, kernel=None, roi=None, *, groups=None, rotations=None,
                     gamma=0.0) -> EditResult:
    """Rotation-aware linear editing: group rotations propagated by GLE, then one Poisson
    solve of the rotated rest gradients (module docstring; Yu et al. 2004, Zayer et al. 2005).

    Parameters
    ----------
    mesh : Mesh or TetMesh
    handles : (l,) array_like of int
    targets : (l, 3) array_like of float
    kernel : kernel object, ``dict`` (a ``[method.kernel]`` table) or None
        Propagates the rotations and corrects the handles; default the exact gradient kernel
        (then the result is the exact Poisson editor, :func:`harmonic_poisson_editing`).
        Built on ``roi`` when given as a table or None.
    roi : ROI, optional
        Vertices outside stay at rest bit for bit; the reference rotation is the identity.
    groups : (l,) array_like of int, optional
        Handle group labels; default: connected components of the handles on the mesh.
    rotations : (g, 3, 3) array_like, optional
        One rotation per group (in label order), e.g. from a scene's transforms; default the
        best-fit rotation of each group (undefined for fewer than three non-collinear
        vertices: such a group constrains positions only, with a ``RuntimeWarning``).
    gamma : float ≥ 0
        Soft handles for the position correction (rotations are always interpolated hard).

    Returns
    -------
    EditResult
        ``stop="direct"``; ``energies`` = [the ARAP energy of ``U``: spokes and rims, spokes
        on an intrinsic-Laplacian mesh], evaluated when first read (a
        :class:`DirectEditResult`: the edit's cost is its solves); ``stop="non-finite"`` (and
        the rest pose) if the solve is not finite; ``info["rotations"]`` (n, 3, 3) the
        propagated per-vertex rotations (identity outside an ROI; made when first read,
        :class:`LazyInfo`), ``info["log_rotations"]`` (n, 3) ``ω``, ``info["reference"]``
        ``R₀``, ``info["groups"]`` (l,), ``info["group_rotations"]`` (g, 3, 3),
        ``info["rotation_defined"]`` (g,) bool.

    Examples
    --------
    A rigid turn of every handle turns the whole mesh:

    >>> import numpy as np, arap_gle
    >>> mesh = arap_gle.shapes.icosphere(2)
    >>> R = arap_gle.scene.rotation_matrix([0, 0, 1], 90)
    >>> H = np.flatnonzero(mesh.V[:, 2] > 0.8)
    >>> res = arap_gle.rotation_editing(mesh, H, mesh.V[H] @ R.T)
    >>> bool(np.abs(res.U - mesh.V @ R.T).max() < 1e-10), res.stop
    (True, 'direct')
    """
    with single_threaded_blas():  # small products only: OpenBLAS's spinning threads would slow
        # the solves and numba passes between them (as in GLEProblem)
        res = _rotation_editing(mesh, handles, targets, kernel, roi, groups, rotations, gamma)
    res.U = mesh.output(res.U)  # n x 2 on a mesh given as n x 2, as every method's result
    return res


def _rotation_editing(mesh, handles, targets, kernel, roi, groups, rotations, gamma):
    H, C = check_handles(mesh, handles, targets)
    roi = resolve_roi(mesh, roi)
    gamma = check_gamma(gamma)
    if kernel is None or isinstance(kernel, dict):
        from ..kernels.spec import make_kernel
        kernel = make_kernel(mesh, kernel, roi=roi)
    check_kernel_roi(kernel, roi, "rotation_editing")
    lab = handle_groups(mesh, H) if groups is None else _check_groups(groups, H.size)
    k = int(lab.max()) + 1
    if rotations is None:
        Rg, ok = group_rotations(mesh, H, C, lab)
        if not ok.all():
            bad = np.flatnonzero(~ok)
            ex = [int(H[np.flatnonzero(lab == g)[0]]) for g in bad[:5]]
            warnings.warn(f"{bad.size} handle group(s) (e.g. group {int(bad[0])} at vertex {ex[0]}) "
                          "have fewer than three non-collinear vertices: no rotation is defined for "
                          "them; they constrain positions only", RuntimeWarning, stacklevel=3)
    else:
        Rg = np.asarray(rotations, dtype=np.float64)
        if Rg.shape != (k, 3, 3) or not np.isfinite(Rg).all():
            raise HandleError(f"rotations must be {k} finite 3×3 matrices (one per handle group), "
                              f"got shape {Rg.shape}")
        err = np.abs(np.einsum("gba,gbc->gac", Rg, Rg) - np.eye(3)).max(axis=(1, 2))
        bad = np.flatnonzero((err > 1e-8) | (np.linalg.det(Rg) < 0))
        if bad.size:
            raise HandleError(f"rotation of handle group {int(bad[0])} is not a proper rotation "
                              f"(RᵀR − I: {err[bad[0]]:.2g}, det {np.linalg.det(Rg[bad[0]]):.3g})")
        ok = np.ones(k, bool)
    R0 = _reference(Rg[ok], roi is not None)
    rot_h = ok[lab]
    route = _eliminated if _eliminates(mesh, kernel, roi, H, gamma) else _gle_route
    W, x, prob = route(mesh, kernel, roi, H, C, lab, Rg, rot_h, R0, gamma)
    U = x if roi is None else roi.expand(x)
    # a component no handle reaches (and unreferenced vertices) stays at rest bit for bit, as
    # in every method; its rotations are the identity (R₀ exp(ω) = I)
    rest = mesh.free_vertices(H) if roi is None else \
        roi.vertices[roi.domain.free_vertices(roi.to_local(H))]
    if rest.size:
        U[rest] = mesh.V[rest]
        if roi is not None:
            x[roi.to_local(rest)] = mesh.V[rest]
        W = np.array(W, dtype=np.float64)
        W[rest] = Rotation.from_matrix(R0.T).as_rotvec()
    if not np.all(np.isfinite(U)):  # never handed back: the rest pose, said to be a failure
        bad = int(np.flatnonzero(~np.isfinite(U).all(axis=1))[0])
        U0 = mesh.V.copy()
        return EditResult(U=U0, handle_residual=float(np.linalg.norm(U0[H] - C, axis=1).max()),
                          iterations=1, converged=False, stop="non-finite",
                          reason=f"direct solve: the solution is not finite (vertex {bad} first); "
                                 "the result is the rest pose")
    # the energy the mesh's Laplacian supports (spokes on the intrinsic one), as every method
    energy = default_energy(mesh)

    def _info():
        # the per-vertex rotations are made when read: no step of the edit needs them (the
        # Poisson step rotates per element)
        return LazyInfo({"log_rotations": W, "reference": R0, "groups": lab, "group_rotations": Rg,
                         "rotation_defined": ok, "gle_solver": prob.solver},
                        rotations=lambda: _exp(R0, W))

    def _energy(U_):
        # evaluated when first read (DirectEditResult): an edit's cost is its solves
        Ue = U_.copy()
        return lambda: [arap_energy(mesh, energy)(Ue) if roi is None else roi_arap_energy(roi, energy)(Ue)]

    res = float(np.linalg.norm(U[H] - C, axis=1).max())
    if gamma == 0.0:
        if not res <= HARD_TOL * mesh.bbox_diagonal:
            # the constraints were not met (a singular GLE system solved in least squares):
            # snapping the handles onto their targets would hide it
            return DirectEditResult(U=U, energies=_energy(U if roi is None else x), handle_residual=res,
                                    iterations=1, converged=False,
                                    reason=f"direct solve: hard handles missed: the farthest is {res:.3g} "
                                           f"from its target ({res / mesh.bbox_diagonal:.2g} of the diagonal, "
                                           f"more than {HARD_TOL:g})", stop="handles-missed", residuals=[res],
                                    info=_info())
        U[H] = C  # round-off only: the energy is of the shape handed back
        res = float(np.linalg.norm(U[H] - C, axis=1).max())
    return DirectEditResult(U=U, energies=_energy(U if roi is None else U[roi.vertices]), handle_residual=res,
                            iterations=1, converged=True,
                            reason="direct solve: rotations propagated by GLE, one Poisson solve "
                                   f"(energy: {energy.replace('_', '-')} ARAP energy of the result)",
                            stop="direct", residuals=[res], info=_info())


def _poisson_rhs(mesh, roi, R0, W):
    """The right-hand side of the Poisson step for the rotations ``R₀ exp(ω)`` (``W`` (n, 3)
    ``ω``): on an ROI its domain's rows, the fixed vertices' part moved to the right."""
    if roi is None:
        return rotated_gradient_rhs(mesh, R0, W)
    faces = np.flatnonzero(roi.mask[elements(mesh)].any(axis=1))
    return rotated_gradient_rhs(mesh, R0, W, faces)[roi.vertices] - roi.domain.fixed_values


def _gle_route(mesh, kernel, roi, H, C, lab, Rg, rot_h, R0, gamma):
    """``(ω (n, 3), x, problem)``: the rotations' GLE, the Poisson solve and its GLE
    correction (module docstring; ``x`` on the domain's rows)."""
    prob = None
    if rot_h.any():
        W, prob = propagate_rotations(kernel, H[rot_h], Rg, lab[rot_h], R0)
    else:
        W = np.zeros((mesh.n, 3))
    b = _poisson_rhs(mesh, roi, R0, W)
    if roi is None:
        ps = poisson_solver(mesh)
        u = _fix_translation(mesh, ps.solve(ps.project_rhs(b), project=True), H, C)
        h = H
    else:
        dom = roi.domain
        ps = poisson_solver(dom)
        u = ps.solve(ps.project_rhs(b), project=True)
        h = roi.to_local(H)
        if dom.null_space.shape[1]:
            u += dom.null_space @ (dom.null_space.T @ (dom.mass[:, None] * dom.V))
    rot_prob = prob
    if prob is None or gamma != 0.0 or not rot_h.all():
        prob = gle_problem(kernel, H, gamma)
    x = u + gle_field(prob, C - u[h])
    for pr in {id(p): p for p in (rot_prob, prob) if p is not None}.values():
        pr.edits = getattr(pr, "edits", 0) + 1
    return W, x, prob


class _Eliminated:
    """What an eliminated edit used (``info["gle_solver"]`` reads ``solver``)."""

    solver = "elimination"


def _eliminates(mesh, kernel, roi, H, gamma) -> bool:
    """Whether the edit takes :func:`_eliminated`: the exact gradient kernel (on the mesh or
    an ROI), hard handles, from :data:`~arap_gle.methods.linear.ELIMINATION_HANDLES` handles
    or when the dense GLE system would not fit the memory budget, and every component (of the
    ROI: every one touching no fixed vertex) with a handle (where both are the same problem)."""
    local = getattr(kernel, "local", kernel) if roi is not None else kernel
    if not (getattr(local, "gradient_inverse", False) and gamma == 0.0 and linear.eliminates(H.size)):
        return False
    dom = mesh if roi is None else roi.domain
    return not dom.free_vertices(H if roi is None else roi.to_local(H)).size


def _eliminated(mesh, kernel, roi, H, C, lab, Rg, rot_h, R0, gamma):
    """``(ω (n, 3), x, marker)`` of an edit whose GLE steps are Dirichlet problems
    (:func:`_eliminates`). With the exact gradient kernel and hard handles GLE's
    interpolation is the minimiser of the Dirichlet energy with the handle rows held
    (NOTES.md §4; what :class:`~arap_gle.methods.editor.Elimination` uses): the rotations'
    field is ``ω_f = −A_ff⁻¹ A_fH ω_H`` and the corrected Poisson solve
    ``x_f = A_ff⁻¹ (b_f − A_fH C)``, ``x_H = C``, through one factorisation of ``A_ff`` per
    handle set (kept on the domain with classic ARAP's, :func:`~arap_gle.methods.linear.free_factor`),
    no ``K[H, H]``."""
    dom = mesh if roi is None else roi.domain
    h = H if roi is None else roi.to_local(H)
    W = np.zeros((dom.n, 3))
    if rot_h.any():
        hr = h[rot_h]
        W[hr] = _log_rotations(Rg, R0, stacklevel=5)[lab[rot_h]]
        # a component whose handles have no rotation (point handles only) gets ω = 0, as GLE
        # gives it: held at 0 (else A_ff is singular there)
        hr = np.r_[hr, dom.free_vertices(hr)]
        free, fac, AfH = linear.free_factor(dom, hr)
        if free.size:
            W[free] = fac(-(AfH @ W[hr]))
    Wn = W if roi is None else roi.expand(W, base=0)
    b = _poisson_rhs(mesh, roi, R0, Wn)
    x = np.empty((dom.n, 3))
    x[h] = C
    free, fac, AfH = linear.free_factor(dom, h)
    if free.size:
        x[free] = fac(b[free] - AfH @ C)
    return Wn, x, _Eliminated()


def rotation_start(mesh, handles, targets, kernel=None, roi=None) -> np.ndarray:
    """(n, 3) a start for ARAP's local/global iterations: :func:`rotation_editing`'s
    positions (pass as ``init=`` to :func:`~arap_gle.arap` or :meth:`~arap_gle.Editor.solve`;
    ``init="rotations"`` also hands the first global step the propagated rotations,
    :class:`StartRotations`)."""
    return rotation_editing(mesh, handles, targets, kernel=kernel, roi=roi).U


class StartRotations:
    """The propagated rotations of a rotation start, for the first global step of ARAP
    (``init="rotations"``): ``R = R₀ exp(ω)`` at every rotation of an ARAP energy — a
    vertex's (spokes, spokes and rims; on an ROI the energy's ``R ∪ B`` order), or a tet's
    (elements: ``ω`` averaged over its corners, as the Poisson step does).

    Without them the first local step refits rotations to the start's positions, and the
    propagated rotations, which are smooth across the whole edit, are dropped. With them
    (:meth:`global_start`) ARAP starts from the global step of these rotations.

    Parameters
    ----------
    mesh : Mesh or TetMesh
    W : (n, 3) ``ω`` (``info["log_rotations"]``)
    reference : (3, 3) ``R₀`` (``info["reference"]``)
    """

    def __init__(self, mesh, W, reference):
        self.mesh, self.W, self.reference = mesh, np.asarray(W, dtype=np.float64), reference

    def for_energy(self, E):
        """(n_rot, 3, 3) the rotations of energy ``E`` (an ``ArapEnergy`` or ``RoiArapEnergy``),
        or ``None`` where they have no per-vertex / per-tet meaning (2 × 2 rotations)."""
        if getattr(E, "dim", 3) != 3:
            return None
        if getattr(E, "energy", None) == "elements":
            tets = self.mesh.T if getattr(E, "elements", None) is None else self.mesh.T[E.elements]
            W = self.W[tets].mean(axis=1)
        else:
            order = getattr(E, "order", None)
            W = self.W if order is None else self.W[order[:E.n_rot]]
        return _exp(self.reference, W) if W.shape[0] == E.n_rot else None

    def global_start(self, E, global_step, x0):
        """The iterate ARAP starts from: ``global_step(R)`` (the global step with these
        rotations), or ``x0`` where ``E`` has none of them (:meth:`for_energy`). A step before
        the loop, not the loop's first local step: the loop's start, objective and history are
        then an ordinary iterate's (with the propagated rotations as the start's "fitted"
        ones, the step reproduces the start wherever the Poisson step is the global step —
        the elements energy on tets, exactly — and an accelerated loop stopped on the unmoved
        iterate)."""
        R = self.for_energy(E)
        return x0 if R is None else global_step(R)


def rotation_start_state(mesh, handles, targets, kernel=None, roi=None):
    """``(U, StartRotations)``: :func:`rotation_start`'s positions and the propagated
    rotations for the first global step."""
    res = rotation_editing(mesh, handles, targets, kernel=kernel, roi=roi)
    return res.U, StartRotations(mesh, res.info["log_rotations"], res.info["reference"])


def harmonic_poisson_editing(mesh, handles, targets, roi=None, **kw) -> EditResult:
    """The Poisson editor with harmonically interpolated rotations (Zayer et al. 2005,
    "Harmonic guidance for surface deformation"): :func:`rotation_editing` with the exact
    gradient kernel, whose GLE with hard constraints is harmonic interpolation of ``ω``
    (``igl.harmonic(..., k=1)``) and whose position step is the exact handle-constrained
    Poisson solve of the rotated gradients."""
    from ..kernels.exact import ExactKernel
    return rotation_editing(mesh, handles, targets, ExactKernel(mesh, "gradient", roi=roi), roi=roi, **kw)


# ---------------------------------------------------------------------------- Sorkine et al. 2004
def _lse_operator(mesh):
    """(3n, 3n) sparse ``Δ − T(δ)``: row block ``i`` maps positions ``V'`` (stacked x, y, z)
    to ``L(V')_i − T_i(V') δ_i``, with ``T_i = [[s, −h₃, h₂], [h₃, s, −h₁], [−h₂, h₁, s]]`` plus a
    translation fitted to the 1-ring ``{i} ∪ N(i)`` by least squares (Sorkine et al. 2004, §4:
    ``(s, h, t) = (AᵢᵀAᵢ)⁻¹Aᵢᵀ bᵢ``, linear in ``V'``). Uniform (umbrella) Laplacian, as
    in the paper."""
    n, V = mesh.n, mesh.V
    G = edge_graph(mesh)
    Adj = sp.csr_matrix((np.ones_like(G.data), G.indices, G.indptr), shape=(n, n))
    deg = np.asarray(Adj.sum(axis=1)).ravel()
    Lu = sp.eye(n, format="csr") - sp.diags(1.0 / deg) @ Adj  # δ = Lu V
    delta = Lu @ V
    rows, cols, vals = [], [], []
    for i in range(n):
        ring = np.concatenate([[i], Adj.indices[Adj.indptr[i]:Adj.indptr[i + 1]]])
        k = ring.size
        Ai = np.zeros((3 * k, 7))
        x, y, z = V[ring, 0], V[ring, 1], V[ring, 2]
        one, zero = np.ones(k), np.zeros(k)
        Ai[0::3] = np.stack([x, zero, z, -y, one, zero, zero], 1)
        Ai[1::3] = np.stack([y, -z, zero, x, zero, one, zero], 1)
        Ai[2::3] = np.stack([z, y, -x, zero, zero, zero, one], 1)
        P = np.linalg.pinv(Ai)  # (7, 3k): (s, h1, h2, h3, tx, ty, tz) from b = (x'_0, y'_0, z'_0, ...)
        dx, dy, dz = delta[i]
        D = np.array([[dx, 0, dz, -dy], [dy, -dz, 0, dx], [dz, dy, -dx, 0]])  # T_i δ_i = D (s, h)
        TP = D @ P[:4]  # (3, 3k)
        for a in range(3):
            for c in range(3):
                rows.append(np.full(k, a * n + i))
                cols.append(c * n + ring)
                vals.append(-TP[a, c::3])
    T = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(3 * n, 3 * n))
    return (sp.block_diag([Lu] * 3, format="csr") + T).tocsr()


def laplacian_surface_editing(mesh, handles, targets, gamma: float = 0.0, weights=None) -> np.ndarray:
    """Laplacian surface editing with implicitly linearised rotations (Sorkine, Cohen-Or,
    Lipman, Alexa, Rössl, Seidel 2004): minimise ``Σ_i ‖T_i(V') δ_i − L(V')_i‖²`` (plus
    ``Σ w_i ‖v'_i − c_i‖² / γ`` when γ > 0) where ``T_i(V')`` is the similarity with linearised
    rotation fitted to the 1-ring of ``i`` in ``V'`` (:func:`_lse_operator`), over positions
    with hard handles when ``γ = 0``. One sparse 3n×3n least-squares solve.

    Parameters
    ----------
    mesh : Mesh (a few hundred thousand vertices at most: the operator is built per vertex)
    handles : (l,) array_like of int
    targets : (l, 3) array_like of float
    gamma : float ≥ 0
    weights : (l,) positive, optional

    Returns
    -------
    U : (n, 3) float64 array of deformed positions.
    """
    from ..handles import check_weights
    H, C = check_handles(mesh, handles, targets)
    gamma = check_gamma(gamma)
    w = check_weights(weights, H.size)
    mesh.require_pinned(H, "Laplacian surface editing")
    n = mesh.n
    Op = memo(mesh, ("lse_operator",), lambda: _lse_operator(mesh))
    Q = (Op.T @ Op).tocsc()
    Hs = np.concatenate([H, H + n, H + 2 * n])
    cs = C.T.ravel()
    if gamma == 0.0:
        free = np.setdiff1d(np.arange(3 * n), Hs)
        x = np.zeros(3 * n)
        x[Hs] = cs
        x[free] = cholesky(Q[free][:, free].tocsc())(-(Q[free][:, Hs] @ cs))
        U = x.reshape(3, n).T.copy()
        U[H] = C
        return U
    ww = np.tile(w, 3) / gamma
    P = sp.csc_matrix((ww, (Hs, Hs)), shape=(3 * n, 3 * n))
    x = cholesky((Q + P).tocsc())(_scatter(3 * n, Hs, ww * cs))
    return x.reshape(3, n).T.copy()


def _scatter(size, idx, vals):
    out = np.zeros(size)
    out[idx] = vals
    return out


# ---------------------------------------------------------------------------- registry
def _build_rotation_gle(mesh, p, roi=None):
    """The registry's ``rotation-gle``: :func:`rotation_editing` with ``kernel = {...}`` (a
    ``[method.kernel]`` table, as ``arap-gle`` takes it) and ``gamma``; the kernel and its
    GLE factorisations are made once per solver."""
    from ..kernels.spec import make_kernel, normalize
    from ..validate import check_number
    from .runs import DirectRun
    p["kernel"] = normalize(p["kernel"])
    p["gamma"] = check_number(p["gamma"], "method parameter 'gamma'", lo=0.0)
    roi = resolve_roi(mesh, roi)
    kernel = make_kernel(mesh, p["kernel"], roi=roi)

    def begin(handles, targets, init=None):
        H, C = check_handles(mesh, handles, targets)
        # arap.check_init's check, not imported: arap imports this module (its "rotations" start)
        U0 = mesh.V.copy() if init is None else np.array(init, dtype=np.float64)
        if getattr(mesh, "input_dim", 3) == 2 and U0.shape == (mesh.n, 2):  # a planar mesh's
            U0 = np.hstack([U0, np.zeros((mesh.n, 1))])
        if U0.shape != mesh.V.shape or not np.isfinite(U0).all():
            raise ValueError(f"init must be a finite array of shape {mesh.V.shape}")
        return DirectRun(lambda: rotation_editing(mesh, H, C, kernel, roi=roi, gamma=p["gamma"]), U0)
    begin.state = {"kernel": kernel}
    return begin


#: (build, defaults, description) of the registry entry ``rotation-gle``
ROTATION_GLE = (_build_rotation_gle, {"kernel": {"type": "exact", "penalty": "gradient"}, "gamma": 0.0},
                "handle rotations propagated by GLE, then one Poisson solve (rotation-aware, direct)")
