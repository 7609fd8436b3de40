"""The benchmark harness: median timer, machine and backend description, peak memory,
the result every benchmark returns, and the one table builder (:mod:`arap_gle.tables`).

Machines are noisy: every number is the median of several runs, and a ratio ours/peer is
taken between medians of the same run. No test asserts a timing.
"""
from __future__ import annotations

import os
import platform
import resource
import statistics
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from ..tables import markdown_table

__all__ = ["median_time", "log", "machine", "backends", "peak_rss_mb", "BenchResult",
           "markdown_table"]


def median_time(fn, repeats: int) -> float:
    """Median wall time of ``repeats`` calls of ``fn()`` (seconds)."""
    ts = []
    for _ in range(max(1, int(repeats))):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts)


def log(msg: str) -> None:
    """A progress line of a benchmark on stderr."""
    sys.stderr.write(f"[bench] {msg}\n")
    sys.stderr.flush()


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far (MB; ``getrusage``)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def backends() -> str:
    """Which numerical backends ran: the sparse Cholesky used for solves, and whether
    CHOLMOD (scikit-sparse) is there for the LDLᵀ inertia and elimination-tree paths."""
    from solvers.cholesky import available_backends
    have = available_backends()
    cholmod = "cholmod" in have
    return (f"sparse Cholesky: {have[0]}; CHOLMOD: {'yes' if cholmod else 'no (SuperLU / back-substitution fallbacks)'}")


def machine() -> str:
    """CPU, cores, Python and numpy versions, the load average and the backends."""
    try:
        with open("/proc/cpuinfo") as fh:
            cpu = next(l.split(":", 1)[1].strip() for l in fh if l.startswith("model name"))
    except Exception:
        cpu = platform.processor() or "unknown CPU"
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return (f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, numpy "
            f"{np.__version__}, load {load:.2f}; {backends()}")


@dataclass
class BenchResult:
    """What a benchmark returns: a title, its rows (dicts) and the table's columns
    (``(key, header[, fmt])``, see :func:`arap_gle.tables.markdown_table`); ``extra`` is
    more markdown printed after the table."""

    title: str
    rows: list
    columns: list | None = None
    extra: str = ""
    notes: list = field(default_factory=list)

    def markdown(self) -> str:
        parts = [f"{self.title}", "", f"Machine: {machine()}", "", markdown_table(self.rows, self.columns)]
        if self.extra:
            parts += ["", self.extra]
        parts += [f"- {n}" for n in self.notes]
        return "\n".join(parts)
