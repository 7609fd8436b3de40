"""Which sparse factorisation libraries this process can use, decided in one place.

Three libraries factor sparse matrices here:

- **cholespy** (a wheel, a core dependency): the supernodal Cholesky of every solve
  (:class:`solvers.cholesky.Factor`); it exports no factor.
- **qdldl** (a small wheel, a core dependency: QDLDL's LDLᵀ with SuiteSparse's AMD
  ordering): the exported factor ``P Q Pᵀ = L D Lᵀ`` of the paths that need one — the
  elimination-tree ``K[H, H]`` (:mod:`solvers.triangular`) and the LDLᵀ inertia of the
  eigen-solver's spectrum slicing and of the sparse wavelet levels (:mod:`solvers.ldlt`).
- **CHOLMOD** (scikit-sparse, optional: ``pip install -e ".[cholmod]"`` needs Debian's
  ``libsuitesparse-dev``): preferred to qdldl for those paths when installed.

Without qdldl and CHOLMOD those paths fall back to SuperLU and back-substitution, with the
same results, slower. Every module that could use one asks :func:`has_cholmod` /
:func:`has_qdldl` before importing it. The environment variables ``ARAP_GLE_NO_CHOLMOD=1``
and ``ARAP_GLE_NO_QDLDL=1`` make them return ``False`` although the library is installed,
so that tests and users can run the fallbacks.
"""
from __future__ import annotations

import functools
import os

__all__ = ["NO_CHOLMOD_ENV", "NO_QDLDL_ENV", "has_cholmod", "has_qdldl", "available_backends",
           "factor_backend", "backend_summary"]

#: environment variable that hides CHOLMOD (any value but "" and "0")
NO_CHOLMOD_ENV = "ARAP_GLE_NO_CHOLMOD"
#: environment variable that hides qdldl (any value but "" and "0")
NO_QDLDL_ENV = "ARAP_GLE_NO_QDLDL"


@functools.lru_cache(maxsize=None)
def _importable(module: str) -> bool:
    # cached: a failed import is retried by Python every time, and costs a path search
    try:
        __import__(module)
    except Exception:
        return False
    return True


def _hidden(env: str) -> bool:
    return os.environ.get(env, "") not in ("", "0")


def has_cholmod() -> bool:
    """``True`` when scikit-sparse's CHOLMOD imports and ``ARAP_GLE_NO_CHOLMOD`` is unset.

    The import is tried once per process; the environment variable is read at every call
    (so a test can set it with ``monkeypatch.setenv``).
    """
    return not _hidden(NO_CHOLMOD_ENV) and _importable("sksparse.cholmod")


def has_qdldl() -> bool:
    """``True`` when qdldl imports and ``ARAP_GLE_NO_QDLDL`` is unset (read at every call)."""
    return not _hidden(NO_QDLDL_ENV) and _importable("qdldl")


def factor_backend() -> str | None:
    """The library that makes the exported factors (elimination-tree ``K[H, H]``, LDLᵀ
    inertia): ``"cholmod"``, ``"qdldl"``, or ``None`` (SuperLU / back-substitution)."""
    if has_cholmod():
        return "cholmod"
    if has_qdldl():
        return "qdldl"
    return None


def available_backends() -> list[str]:
    """Names of the Cholesky backends usable here (:class:`solvers.cholesky.Factor`),
    fastest first."""
    out = []
    if _importable("cholespy"):
        out.append("cholespy")
    if has_cholmod():
        out.append("cholmod")
    out.append("superlu")
    return out


def backend_summary() -> str:
    """One line naming the backend of every path: the solves, the elimination-tree
    ``K[H, H]`` and the LDLᵀ inertia (what every benchmark prints).

    Examples
    --------
    >>> backend_summary().startswith("sparse Cholesky: ")
    True
    """
    fb = factor_backend()
    kh = {"cholmod": "CHOLMOD", "qdldl": "qdldl"}.get(fb, "none (back-substitution)")
    inertia = {"cholmod": "CHOLMOD", "qdldl": "qdldl"}.get(fb, "SuperLU")
    return (f"sparse Cholesky: {available_backends()[0]}; K[H, H] factor: {kh}; "
            f"LDLᵀ inertia: {inertia}; CHOLMOD: {'yes' if has_cholmod() else 'no'}")
