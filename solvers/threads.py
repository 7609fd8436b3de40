"""BLAS threads around many small dense solves, through threadpoolctl only.

OpenBLAS runs small triangular solves (an l×l GLE system with 3 right-hand sides)
multi-threaded, and on a loaded 2-core machine that is many times slower than one thread.
The editor's iteration is full of such solves, so it limits BLAS to one thread for its
duration (:func:`single_threaded_blas`); the eigen-solver, dominated by tall-skinny
products, runs with :func:`blas_threads` ``(1)`` by default. The measurements:
``docs/results/editor.md``, "Thresholds in the code".
"""
from __future__ import annotations

import contextlib
import os

# numba's parallel loops run on libgomp (its "omp" threading layer). One solver step makes
# several parallel passes with Python code between them, and with this machine's default the
# workers went to sleep in between, so that every pass paid a wake-up (a viewer frame lost
# its gain from the second core). The spin count below is the value libgomp documents as
# its default. libgomp reads it once, when numba first runs a parallel loop, so it is set
# on import, unless the user set it.
os.environ.setdefault("GOMP_SPINCOUNT", "300000")

# numpy and scipy.linalg each bring their own OpenBLAS (numpy's scipy_openblas64_,
# SciPy's scipy_openblas): import both before the controller looks for the loaded
# libraries, or the one loaded later would not be limited.
import numpy  # noqa: F401
import scipy.linalg  # noqa: F401

try:
    from threadpoolctl import ThreadpoolController
    _CTL = ThreadpoolController()
except Exception:  # threadpoolctl is a dependency; without it nothing is limited
    ThreadpoolController = None
    _CTL = None

__all__ = ["single_threaded_blas", "blas_threads"]


def single_threaded_blas():
    """Context manager limiting BLAS to one thread (a no-op without threadpoolctl).

    Uses the controller made at import (the editor enters this at every iteration; a new
    controller scans the loaded libraries)."""
    if _CTL is None:
        return contextlib.nullcontext()
    return _CTL.limit(limits=1, user_api="blas")


def blas_threads(k):
    """Context manager limiting BLAS to ``k`` threads; ``None`` leaves them as they are.

    Looks up the loaded BLAS libraries at every call (slower than
    :func:`single_threaded_blas`), so a library loaded after this module is limited too.

    Examples
    --------
    >>> import numpy as np
    >>> with blas_threads(1):
    ...     float(np.ones((2, 2)) @ np.ones(2) @ np.ones(2))
    4.0
    """
    if k is None or ThreadpoolController is None:
        return contextlib.nullcontext()
    return ThreadpoolController().limit(limits=int(k), user_api="blas")
