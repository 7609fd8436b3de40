"""The linear baselines: naive (bi-)Laplacian editing and gradient (Poisson) editing of
the displacement field (paper §4; NOTES.md §2).

Both minimise, for every coordinate of the displacement ``f = U − V`` separately,

    Σ_i w_i (f(p_i) − d_i)² + γ fᵀ Q f,     d = targets − V_H,

with ``Q = L M⁻¹ L`` (naive Laplacian editing, ∫(Δf)²) or ``Q = A = −L`` (gradient
editing, ∫|∇f|²). ``γ = 0`` means hard constraints ``f_H = d``, whose solution is libigl's
``V + igl.harmonic(V, F, b, bc − V_b, k)`` with ``k = 2`` and ``k = 1``.

With a region of interest (``roi=``, :class:`~arap_gle.mesh.roi.ROI`) the displacement is
0 on every fixed vertex and the same energy of the *whole mesh* is minimised over the ROI's
values: ``Q_RR`` = ``A_RR`` (gradient) or ``(L M⁻¹ L)_RR = A_RR M_RR⁻¹ A_RR + A_RB M_BB⁻¹ A_BR``
(bi-Laplacian; ``B`` the boundary ring), a system of the ROI's size. At γ = 0 this is
``V + igl.harmonic(V, F, b, bc − V_b, k)`` with ``b`` = handles ∪ fixed vertices.
The second term is why GLE with the exact ROI bi-Laplacian kernel ``K₁ M_RR K₁``
(``= (A_RR M_RR⁻¹ A_RR)⁻¹``, the ROI's Dirichlet eigenbasis with μ = λ²) is a different
method at k = 2: it drops the Laplacian of the boundary ring (:class:`~arap_gle.ExactKernel`).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from solvers.cholesky import cholesky

from ..cache import array_key, memo
from ..handles import check_handles, check_weights
from ..mesh.roi import resolve_roi
from ..validate import check_gamma

__all__ = ["naive_laplacian", "gradient_editing", "energy_matrix", "roi_energy_matrix"]


def energy_matrix(mesh, kind: str) -> sp.csc_matrix:
    """The (n, n) quadratic form ``Q``: ``"bilaplacian"`` → ``L M⁻¹ L``, ``"gradient"`` → ``A``."""
    if kind == "gradient":
        return mesh.A
    if kind == "bilaplacian":
        return memo(mesh, ("Q_bilaplacian",),
                    lambda: (mesh.L @ sp.diags(1.0 / mesh.mass) @ mesh.L).tocsc())
    raise ValueError(f"unknown energy {kind!r}; expected 'gradient' or 'bilaplacian'")


def roi_energy_matrix(roi, kind: str) -> sp.csc_matrix:
    """(|R|, |R|) the whole mesh's quadratic form restricted to the ROI's values (the fixed
    values being 0): ``A_RR`` (``"gradient"``) or ``(L M⁻¹ L)_RR`` (``"bilaplacian"``), from
    the ROI's columns of ``A`` only (O(ROI))."""
    dom = roi.domain
    if kind == "gradient":
        return dom.A
    if kind == "bilaplacian":
        return dom.bilaplacian_form
    raise ValueError(f"unknown energy {kind!r}; expected 'gradient' or 'bilaplacian'")


#: handle counts from which GLE with an exact kernel and hard handles is solved as the Dirichlet
#: problem it is (the handles eliminated: one factorisation of ``Q_ff`` per handle set) instead
#: of through the dense ``K[H, H]`` system: the ``gle`` method and
#: :func:`~arap_gle.methods.rotation_editing.rotation_editing` (the editor's own is
#: :attr:`~arap_gle.methods.editor.Editor.elimination_handles`, the same count). Measured on
#: the armadillo (43k, exact gradient kernel, CHOLMOD): 300 handles 0.26 s through ``K[H, H]``
#: against 0.84 s eliminated, 1,000: 2.7 / 1.2 s, 2,000: 29.7 / 2.9 s, 7,857: 243 / 1.5 s.
ELIMINATION_HANDLES = 1000


def free_factor(mesh, H):
    """``(free, factor of A_ff, A_fH)`` for handle rows ``H`` of ``mesh`` (a mesh, or an
    ROI's domain with local ids), kept on it per handle set (classic ARAP's global step,
    the editor's elimination, rotation editing with many handles)."""
    def make():
        free = np.setdiff1d(np.arange(mesh.n), H)
        A = mesh.A
        return free, cholesky(A[free][:, free]), A[free][:, H].tocsr()
    return memo(mesh, ("arap_free_factor", array_key(H)), make)


def eliminates(l: int) -> bool:
    """Whether ``l`` hard handles are eliminated (:data:`ELIMINATION_HANDLES`), also when the
    dense GLE system of ``l`` handles would not fit the memory budget."""
    from ..memory import budget_bytes
    return l >= ELIMINATION_HANDLES or 8.0 * 4 * (l + 1) ** 2 > budget_bytes()


def dirichlet_kind(kernel, roi=None):
    """``"gradient"`` or ``"bilaplacian"`` when GLE with ``kernel`` at γ = 0 (null-space
    correction on) is hard-constrained gradient editing or naive Laplacian editing
    (:func:`gradient_editing`, :func:`naive_laplacian` with ``roi``; NOTES.md §2): the exact
    gradient kernel (on the mesh or an ROI), the exact bi-Laplacian kernel on the whole mesh,
    ``"bilaplacian_mesh"`` on an ROI. None for any other kernel."""
    local = getattr(kernel, "local", kernel) if roi is not None else kernel
    if getattr(local, "gradient_inverse", False):
        return "gradient"
    kind = getattr(local, "kind", None)
    from ..kernels.exact import ExactKernel
    if not isinstance(local, ExactKernel):
        return None
    if (roi is None and kind == "bilaplacian") or (roi is not None and kind == "bilaplacian_mesh"):
        return "bilaplacian"
    return None


def dirichlet_displacement(mesh, kind, H, C, roi=None) -> np.ndarray:
    """(n, 3) the displacement of hard-constrained :func:`gradient_editing` (``kind``
    ``"gradient"``) or :func:`naive_laplacian` (``"bilaplacian"``): zero outside ``roi``."""
    return _solve(mesh, kind, H, C, 0.0, None, roi)


def _edit(mesh, kind, handles, targets, gamma, weights, roi):
    """The edited positions ``V + f``: the vertices outside an ROI are their rest positions
    bit for bit, and with hard constraints the handles are exactly their targets
    (``V_H + (C − V_H)`` can differ from ``C`` in the last bit)."""
    H, C = check_handles(mesh, handles, targets)
    gamma = check_gamma(gamma)
    roi = resolve_roi(mesh, roi)
    U = mesh.V + _solve(mesh, kind, H, C, gamma, weights, roi)
    if roi is not None:
        U[roi.fixed] = mesh.V[roi.fixed]
    if gamma == 0.0:
        U[H] = C
    return mesh.output(U)  # n x 2 on a mesh given as n x 2 (an in-plane edit keeps z = 0 exactly)


def _solve(mesh, kind, H, C, gamma, weights, roi):
    w = check_weights(weights, H.size)
    D = C - mesh.V[H]
    if roi is not None:
        h = roi.to_local(H)
        f = np.zeros((mesh.n, 3))
        f[roi.vertices] = _solve_q(roi.domain, roi_energy_matrix(roi, kind), kind, h, D, gamma, w)
        return f
    return _solve_q(mesh, energy_matrix(mesh, kind), kind, H, D, gamma, w)


def _solve_q(mesh, Q, kind, H, D, gamma, w):
    """``f`` minimising the energy of the module docstring for the form ``Q`` on ``mesh``
    (a mesh or an ROI's domain: its factorisations are kept in its own cache).

    A component with no handle (and, in an ROI, no fixed vertex) has no data: its
    displacement is 0 exactly (``mesh.free_vertices``), and the system is solved on the
    other vertices (``Q`` has no entries between components)."""
    n = mesh.n
    rest = mesh.free_vertices(H)
    if gamma == 0.0:
        if rest.size:  # held at zero displacement, like handles
            H = np.concatenate([H, rest])
            D = np.vstack([D, np.zeros((rest.size, 3))])
        free = np.setdiff1d(np.arange(n), H)
        f = np.zeros((n, 3))
        f[H] = D
        if free.size:
            def make_hard():
                # kept with the factor: slicing the rows of a large CSC form costs as much
                # as a solve, on every call with the same handles
                Qf = sp.csr_matrix(Q)[free]
                return cholesky(Qf[:, free].tocsc()), Qf[:, H].tocsr()

            fac, QfH = memo(mesh, (f"linear_hard_{kind}_coupled", array_key(H)), make_hard)
            f[free] = fac(-(QfH @ D))
        return f
    # (Sᵀ diag(w) S + γ Q) f = Sᵀ diag(w) D, on the vertices of components with a handle
    act = np.setdiff1d(np.arange(n), rest) if rest.size else None

    def make():
        P = sp.csc_matrix((w, (H, H)), shape=(n, n))
        S = (P + gamma * Q).tocsc()
        return cholesky(S if act is None else S[act][:, act].tocsc())
    fac = memo(mesh, (f"linear_soft_{kind}", gamma, array_key(H, w)), make)
    rhs = np.zeros((n, 3))
    rhs[H] = w[:, None] * D
    if act is None:
        return fac(rhs)
    f = np.zeros((n, 3))
    f[act] = fac(rhs[act])
    return f


def naive_laplacian(mesh, handles, targets, gamma: float = 0.0, weights=None, roi=None) -> np.ndarray:
    """Naive Laplacian editing: bi-Laplacian editing of the displacement (paper §4,
    ``L = Δ²``; NOTES.md §2).

    Parameters
    ----------
    mesh : Mesh
    handles : (l,) array_like of int
        Handle vertex indices.
    targets : (l, 3) array_like of float
        Handle target positions.
    gamma : float, default 0
        Regularisation weight γ ≥ 0; 0 means hard constraints.
    weights : (l,) array_like of float, optional
        Handle weights ``w_i > 0`` of the soft constraints (ignored when γ = 0).
    roi : ROI, optional
        Region of interest: every other vertex keeps its rest position exactly, and the whole
        mesh's energy is minimised over the ROI's values (module docstring). Handles must
        lie in the ROI.

    Returns
    -------
    U : (n, 3) float64 array of deformed positions ((n, 2) on a mesh given as n x 2, with
        (l, 2) targets).

    Examples
    --------
    >>> import numpy as np, arap_gle
    >>> mesh = arap_gle.shapes.icosphere(2)
    >>> south, north = mesh.V[:, 2].argmin(), mesh.V[:, 2].argmax()
    >>> U = arap_gle.naive_laplacian(mesh, [south, north], mesh.V[[south, north]] + [[0, 0, 0], [0, 0, 1]])
    >>> bool(np.allclose(U[north], mesh.V[north] + [0, 0, 1]))
    True
    """
    return _edit(mesh, "bilaplacian", handles, targets, gamma, weights, roi)


def gradient_editing(mesh, handles, targets, gamma: float = 0.0, weights=None, roi=None) -> np.ndarray:
    """Gradient (Poisson) editing of the displacement: the same as
    :func:`naive_laplacian` with the Dirichlet energy ``fᵀ A f`` (paper §4, ``L = Δ``).

    Parameters and return value as :func:`naive_laplacian`.
    """
    return _edit(mesh, "gradient", handles, targets, gamma, weights, roi)
