"""Keep BLAS single-threaded around many small dense solves.

OpenBLAS runs small triangular solves (an l×l GLE system with 3 right-hand sides)
multi-threaded, and on a loaded 2-core machine that took 8 ms instead of 0.1 ms (measured:
339×339 ``lu_solve``). The editor's iteration is full of such solves, so it limits BLAS to
one thread for its duration.
"""
from __future__ import annotations

import contextlib

try:
    from threadpoolctl import ThreadpoolController
    _CTL = ThreadpoolController()
except Exception:  # threadpoolctl is a dependency; without it nothing is limited
    _CTL = None

__all__ = ["single_threaded_blas", "blas_threads"]


def single_threaded_blas():
    """Context manager limiting BLAS to one thread (a no-op without threadpoolctl)."""
    if _CTL is None:
        return contextlib.nullcontext()
    return _CTL.limit(limits=1, user_api="blas")


def blas_threads(k):
    """Context manager limiting BLAS to ``k`` threads (``None``: leave as is)."""
    if _CTL is None or k is None:
        return contextlib.nullcontext()
    return _CTL.limit(limits=int(k), user_api="blas")
