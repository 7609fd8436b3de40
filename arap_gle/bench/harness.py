"""The benchmark harness: the timers, machine and backend description, peak memory, the
result every benchmark returns, and the one table builder (:mod:`arap_gle.tables`).

Every benchmark times through here: :func:`timed` / :func:`median_time` for a call
repeated, :class:`Stopwatch` for a section that runs once (a set-up) or for the parts of
one loop (a viewer frame), with :func:`median` over the laps. Machines are noisy: every
repeated number is the median of its runs (never the best), and a ratio ours/peer is taken
between medians of the same run. No test asserts a timing.
"""
from __future__ import annotations

import contextlib
import os
import platform
import resource
import statistics
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from ..tables import markdown_table

__all__ = ["Timing", "timed", "median_time", "median", "Stopwatch", "log", "machine",
           "backends", "cholmod_hidden", "backend_label", "peak_rss_mb", "BenchResult", "markdown_table"]

#: the clock of every timing here (a module attribute, so that a test can script it)
_clock = time.perf_counter


@dataclass
class Timing:
    """What :func:`timed` measured: the median ``seconds`` of ``runs`` calls, every call's
    time (``times``) and what the last call returned (``value``)."""

    seconds: float
    runs: int
    times: list
    value: object = None


def timed(fn, repeats: int = 1, *, budget: float | None = None) -> Timing:
    """Call ``fn()`` ``repeats`` times (at least once) and take the median wall time.

    Parameters
    ----------
    fn : callable with no arguments
    repeats : int
        Calls at most.
    budget : float, optional
        Stop repeating once the calls so far took this many seconds together (a slow peer
        then gets fewer runs; ``Timing.runs`` says how many).

    Examples
    --------
    >>> t = timed(lambda: sum(range(100)), 3)
    >>> t.runs, t.value
    (3, 4950)
    """
    times, value = [], None
    for _ in range(max(1, int(repeats))):
        sw = Stopwatch()
        value = fn()
        times.append(sw.lap())
        if budget is not None and sum(times) > budget:
            break
    return Timing(statistics.median(times), len(times), times, value)


def median_time(fn, repeats: int) -> float:
    """Median wall time of ``repeats`` calls of ``fn()`` (seconds; :func:`timed`)."""
    return timed(fn, repeats).seconds


def median(values) -> float:
    """The median of the laps of a loop (``statistics.median``), as every timing here."""
    return float(statistics.median(values))


class Stopwatch:
    """Wall time (``time.perf_counter``) of a section that runs once, or of the parts of
    a loop: started when made; :meth:`lap` gives the seconds since the start or the last
    lap; as a context manager, ``seconds`` is the time of the block.

    Examples
    --------
    >>> with Stopwatch() as sw:
    ...     _ = sum(range(1000))
    >>> sw.seconds >= 0.0
    True
    """

    def __init__(self):
        self.start = self._last = _clock()
        self.seconds = 0.0

    def lap(self) -> float:
        """Seconds since the start or the previous lap."""
        now = _clock()
        dt, self._last = now - self._last, now
        return dt

    def elapsed(self) -> float:
        """Seconds since the start."""
        return _clock() - self.start

    def __enter__(self) -> "Stopwatch":  # started when made
        return self

    def __exit__(self, *exc) -> None:
        self.seconds = self.elapsed()


def log(msg: str) -> None:
    """A progress line of a benchmark on stderr."""
    sys.stderr.write(f"[bench] {msg}\n")
    sys.stderr.flush()


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far (MB; ``getrusage``)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def backends() -> str:
    """Which numerical backends ran: the sparse Cholesky used for solves, the factor of
    the elimination-tree ``K[H, H]`` and of the LDLᵀ inertia, and whether CHOLMOD
    (scikit-sparse) is there (:func:`solvers.backends.backend_summary`)."""
    from solvers.backends import backend_summary
    return backend_summary()


@contextlib.contextmanager
def cholmod_hidden(hide: bool = True):
    """Run the block as the README's set-up does (``ARAP_GLE_NO_CHOLMOD=1``: CHOLMOD hidden,
    qdldl and cholespy used), or with the environment as it is when ``hide`` is false."""
    from solvers.backends import NO_CHOLMOD_ENV
    old = os.environ.get(NO_CHOLMOD_ENV)
    if hide:
        os.environ[NO_CHOLMOD_ENV] = "1"
    try:
        yield
    finally:
        if old is None:
            os.environ.pop(NO_CHOLMOD_ENV, None)
        else:
            os.environ[NO_CHOLMOD_ENV] = old


def backend_label() -> str:
    """Short name of the factor backend of this process's fast paths, for a table's
    ``backend`` column: ``"CHOLMOD"``, ``"qdldl (no CHOLMOD)"`` or ``"SuperLU (neither)"``."""
    from solvers.backends import factor_backend
    return {"cholmod": "CHOLMOD", "qdldl": "qdldl (no CHOLMOD)"}.get(factor_backend(),
                                                                      "SuperLU (neither)")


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
