"""The entry point: validation, the choice of method, the final checks."""
from __future__ import annotations

from typing import Callable, Optional

import numpy as np

from ..threads import blas_threads as limit_blas_threads
from .checks import check_inputs, residuals_scaled, snap_and_check
from .components import by_components
from .dense import DENSE_MAX_N, check_dense_memory, dense_eigenpairs
from .pencil import diag_of, scaled
from .slicing import bands

__all__ = ["smallest_eigenpairs"]


def smallest_eigenpairs(A, M, r, *, tol: float = 1e-10,
                        progress: Optional[Callable[[int, int], None]] = None,
                        method: str = "auto", band_size: Optional[int] = None,
                        block_size: Optional[int] = None, blas_threads: Optional[int] = 1,
                        info: Optional[dict] = None):
    """The ``r`` smallest eigenpairs of ``A phi = lam M phi``.

    Parameters
    ----------
    A : (n, n) sparse symmetric positive semidefinite (e.g. ``-igl.cotmatrix``).
    M : (n, n) sparse symmetric positive definite; diagonal (lumped mass) for
        the iterative method.
    r : number of eigenpairs, ``1 <= r <= n``.
    tol : every returned pair satisfies ``||A~ psi - lam psi|| <= tol ||A~|| ||psi||``
        with ``A~ = M^-1/2 A M^-1/2``, ``psi = M^1/2 phi`` (i.e. the residual
        ``A phi - lam M phi`` measured in the ``M^-1`` norm); ``||A~||`` is its
        Gershgorin bound (>= lam_max).  Checked on the result.  Eigenvalues
        are far more accurate than that (they agree with ARPACK's to ~1e-13).
    progress : optional ``callable(done, total)``, called after every band
        (after every connected component when they are solved one by one;
        once at the end for the dense method).
    method : ``"auto"`` (dense for ``n <= 2000``, ``r > n/3`` or a
        non-diagonal ``M``, else ``"bands"``), ``"dense"`` or ``"bands"``
        (spectrum slicing, see :mod:`solvers.eigen`; a pencil with several
        connected components is solved component by component).
    band_size, block_size : tuning knobs of ``"bands"`` (target eigenvalues per
        band, Lanczos block size); by default chosen from ``r``.
    blas_threads : BLAS threads during the computation (``None``: leave as
        is).  Default 1: on shared cores multithreaded BLAS is several times
        slower for these (tall-skinny / small) products.
    info : optional dict, filled with statistics of ``"bands"`` (bands,
        factorizations, solves, krylov_dims, band_sizes, backend,
        orthonormality, max_residual; components/component_info).

    Returns
    -------
    lam : (r,) float64, ascending.  Zero eigenvalues (one per connected
        component of a Laplacian; their number is exact) are returned as
        exactly ``0.0`` (``|lam| <= 1e-12 ||A~||``).
    Phi : (n, r) float64, ``Phi.T @ M @ Phi = I``.  Within a repeated
        eigenvalue any orthonormal basis of the eigenspace may be returned.

    Raises
    ------
    ValueError : bad shapes or types, ``r < 1`` or ``r > n``, non-symmetric
        input, ``A`` not positive semidefinite, ``M`` not positive, a
        non-diagonal ``M`` with ``method="bands"`` (or with ``n > 8000``),
        unknown ``method``.
    RuntimeError : the iteration did not converge, or the result failed its
        residual, orthonormality or eigenvalue-count checks.
    """
    A, M, n, r = check_inputs(A, M, r)
    if not (tol > 0):
        raise ValueError(f"tol must be > 0, got {tol}")
    d = diag_of(M)
    if d is not None and not np.all(d > 0):
        raise ValueError("M must be positive definite (its diagonal has entries <= 0)")
    if method not in ("auto", "dense", "bands"):
        raise ValueError(f"unknown method {method!r}; use 'auto', 'dense' or 'bands'")
    if method == "auto":
        if d is None and n > 4 * DENSE_MAX_N:
            raise ValueError(
                f"M is not diagonal: only the dense method handles a consistent mass matrix, "
                f"and n={n} is too large for it (lump M, e.g. igl.MASSMATRIX_TYPE_VORONOI)")
        method = "dense" if (n <= DENSE_MAX_N or 3 * r > n or d is None) else "bands"
    if method == "bands" and d is None:
        raise ValueError("method='bands' needs a diagonal (lumped) mass matrix M")
    if method == "dense":
        check_dense_memory(n, r)
    if method == "bands":
        # several connected components: solve them one by one.  (Identical
        # components repeat every eigenvalue, a multiplicity a block Krylov
        # method cannot be trusted with; the cost is the same to leading order.)
        from scipy.sparse.csgraph import connected_components

        ncomp, labels = connected_components(A, directed=False)
        if ncomp > 1:
            return by_components(smallest_eigenpairs, A, M, r, ncomp, labels, tol, progress,
                                 band_size, block_size, blas_threads, info)
    orth_err = None
    if method == "dense":
        with limit_blas_threads(blas_threads):
            lam, Phi = dense_eigenpairs(A, M, d, r, tol)
    else:
        At, s = scaled(A, d)
        stats = {}
        with limit_blas_threads(blas_threads):
            lam, Psi, normA = bands(At, r, tol, progress, band_size=band_size,
                                    block=block_size, info=stats, mass_total=float(np.sum(d)))
            res = residuals_scaled(At, lam, Psi, normA)
        orth_err = stats["orthonormality"]
        stats["max_residual"] = float(np.max(res))
        if info is not None:
            info.update(stats)
        if not np.all(np.isfinite(lam)) or np.max(res) > tol:
            raise RuntimeError(
                f"spectrum slicing: max relative residual {np.max(res):.3e} above tol={tol:.1e}")
        lam = snap_and_check(lam, normA, "spectrum slicing")
        Phi = Psi * s[:, None]
    lam = np.ascontiguousarray(lam, dtype=np.float64)
    Phi = np.ascontiguousarray(Phi, dtype=np.float64)
    # final M-orthonormality check (for "bands" from the r x r Gram identity)
    if orth_err is None:
        MPhi = (M @ Phi) if d is None else Phi * d[:, None]
        orth_err = float(np.max(np.abs(Phi.T @ MPhi - np.eye(r))))
    if not orth_err <= 1e-10:
        raise RuntimeError(f"eigenvectors are not M-orthonormal: max |Phi^T M Phi - I| = {orth_err:.3e}")
    if np.any(np.diff(lam) < 0):
        raise RuntimeError("eigenvalues are not in ascending order")
    if progress is not None and method == "dense":
        progress(r, r)
    return lam, Phi
