"""Smallest eigenpairs of the generalised problem ``A phi = lam M phi``.

``A`` is sparse symmetric positive *semi*-definite (typically the cotangent
stiffness matrix ``-L``), ``M`` sparse, diagonal and positive (lumped mass).
Nothing here knows about meshes.

Public API
----------
``smallest_eigenpairs(A, M, r, *, tol=1e-10, progress=None, method="auto")``
    -> ``(lam, Phi)``, ``lam`` ascending (shape ``(r,)``), ``Phi`` (n x r),
    ``Phi.T @ M @ Phi = I``.

Methods
-------
``"dense"``
    LAPACK ``eigh`` of the dense matrix (small ``n``, or ``r`` close to ``n``).
``"bands"``
    Spectrum slicing (Vallet & Levy 2008, "Spectral geometry processing with
    manifold harmonics") with exact eigenvalue counts.  With
    ``A~ = M^-1/2 A M^-1/2`` the spectrum is cut into consecutive bands
    ``[c_0, c_1), [c_1, c_2), ...`` (``c_0 = -inf``).  For band ``j`` a shift
    ``sigma_j`` is put inside the band (the first one by inertia so that about
    half the band lies below it, the later ones from the eigenvalue density
    seen so far), ``A~ - sigma_j I`` is factorised (sparse LDL^T, indefinite:
    CHOLMOD's simplicial LDL^T with METIS, or without scikit-sparse a
    pivot-free SuperLU with a symmetric fill-reducing ordering), and a
    thick-restarted block Lanczos iteration (Krylov-Schur, full
    reorthogonalisation, BLAS-3) on ``(A~ - sigma_j I)^-1`` converges the
    eigenvalues around the shift.  By Sylvester's law of inertia the number of
    negative pivots of an LDL^T factor of ``A~ - s I`` is *exactly* the number
    of eigenvalues below ``s``: the band waits until all of ``[c_j, sigma_j)``
    has converged, puts the cut ``c_{j+1}`` in a gap of the converged values
    above the shift, factorises ``A~ - c_{j+1} I`` and is accepted only when it
    holds exactly ``N(c_{j+1}) - N(c_j)`` converged eigenvalues.  So no
    eigenvalue is missed or counted twice, and a (numerically) repeated
    eigenvalue is never split between two bands.  A Rayleigh-Ritz step on all
    computed vectors makes them orthonormal to machine precision; every
    residual is checked.  Several connected components (of the graph of
    ``A``) are solved one by one and merged: identical components repeat every
    eigenvalue more often than a Lanczos block can be trusted with.
``"auto"``
    ``"dense"`` for ``n <= 2000``, ``r > n/3`` or a non-diagonal ``M``,
    ``"bands"`` otherwise.

Both run with single-threaded BLAS by default (``blas_threads=1``): they are
dominated by tall-skinny matrix products and small LAPACK calls, for which
multithreaded OpenBLAS is several times slower as soon as the cores are
shared (limited through threadpoolctl, :func:`solvers.threads.blas_threads`).

Modules
-------
- :mod:`.smallest`: :func:`smallest_eigenpairs`, validation, choice of method, final checks.
- :mod:`.checks`: input validation, zero snapping, residuals.
- :mod:`.pencil`: the standard form ``A~ = M^-1/2 A M^-1/2`` of a lumped pencil.
- :mod:`.dense`: the dense LAPACK path and the size it refuses.
- :mod:`.slicing`: spectrum slicing: shifts, bands, cuts, inertia counts.
- :mod:`.lanczos`: thick-restarted block Lanczos (Krylov-Schur).
- :mod:`.components`: several connected components, one at a time.

The sparse LDL^T with inertia is :class:`solvers.ldlt.ShiftedLDLT`.
"""
from .checks import ZERO_TOL
from .dense import DENSE_LIMIT_N, DENSE_MAX_N
from .smallest import smallest_eigenpairs

__all__ = ["smallest_eigenpairs", "DENSE_MAX_N", "DENSE_LIMIT_N", "ZERO_TOL"]
