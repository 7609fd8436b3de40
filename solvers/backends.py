"""Which sparse factorisation libraries this process can use, decided in one place.

CHOLMOD (scikit-sparse) is optional: every module that could use it asks
:func:`has_cholmod` before importing ``sksparse``, and takes its fallback otherwise
(SuperLU, cholespy, or no sparse forward solves at all). Setting the environment variable
``ARAP_GLE_NO_CHOLMOD=1`` makes :func:`has_cholmod` return ``False`` although CHOLMOD is
installed, so that tests and users can run the fallbacks.
"""
from __future__ import annotations

import functools
import os

__all__ = ["NO_CHOLMOD_ENV", "has_cholmod", "available_backends"]

#: environment variable that hides CHOLMOD (any value but "" and "0")
NO_CHOLMOD_ENV = "ARAP_GLE_NO_CHOLMOD"


@functools.lru_cache(maxsize=None)
def _cholmod_importable() -> bool:
    # cached: a failed import is retried by Python every time, and costs a path search
    try:
        import sksparse.cholmod  # noqa: F401
    except Exception:
        return False
    return True


def has_cholmod() -> bool:
    """``True`` when scikit-sparse's CHOLMOD imports and ``ARAP_GLE_NO_CHOLMOD`` is unset.

    The import is tried once per process; the environment variable is read at every call
    (so a test can set it with ``monkeypatch.setenv``).
    """
    if os.environ.get(NO_CHOLMOD_ENV, "") not in ("", "0"):
        return False
    return _cholmod_importable()


def available_backends() -> list[str]:
    """Names of the Cholesky backends usable here (:class:`solvers.cholesky.Factor`),
    fastest first."""
    out = []
    try:
        import cholespy  # noqa: F401
        out.append("cholespy")
    except Exception:
        pass
    if has_cholmod():
        out.append("cholmod")
    out.append("superlu")
    return out
