"""A memory budget: refuse, with an error that says what to do instead, before allocating
anything that would not fit.

A process the operating system kills for memory loses the user's whole run and says
nothing; an error loses only the step that was refused. So every allocation that scales
as n×l, l×l or n×r (kernel columns, the GLE system, the elimination-tree forward solves of
``K[H, H]``, eigenbases, dense wavelet trees, explicit bases) first estimates its size and
calls :func:`check_memory`.

The budget is, in this order: :func:`set_budget` (in this process), the environment
variable ``ARAP_GLE_MEMORY`` (``"8G"``, ``"512M"``, ``"2.5GB"``, or bytes), or half of the
machine's physical memory (``/proc/meminfo`` ``MemTotal``, else ``os.sysconf``).

Examples
--------
>>> from arap_gle.memory import check_memory, parse_size, set_budget, MemoryBudgetError
>>> parse_size("1.5G") == int(1.5 * 2**30)
True
>>> old = set_budget("1M")
>>> try:
...     check_memory(8 * 10**6, "a test array", "use a smaller one")
... except MemoryBudgetError as exc:
...     print(str(exc).split(";")[0])
a test array needs 7.6 MiB, more than the memory budget of 1.0 MiB
>>> _ = set_budget(old)
"""
from __future__ import annotations

import os
import re

__all__ = ["MemoryBudgetError", "budget_bytes", "set_budget", "check_memory", "parse_size",
           "format_size", "machine_memory", "MEMORY_ENV"]

#: environment variable with the budget ("8G", "512M", bytes)
MEMORY_ENV = "ARAP_GLE_MEMORY"

_BUDGET = None  # set_budget's value (bytes) or None


class MemoryBudgetError(MemoryError):
    """An allocation was refused because it would exceed the memory budget
    (:func:`budget_bytes`). The message names the size, the budget and what to do instead;
    the command line prints it as ``arap-gle: error: ...`` and exits with status 1."""


_UNITS = {"": 1, "B": 1, "K": 2**10, "KB": 2**10, "KIB": 2**10, "M": 2**20, "MB": 2**20,
          "MIB": 2**20, "G": 2**30, "GB": 2**30, "GIB": 2**30, "T": 2**40, "TB": 2**40,
          "TIB": 2**40}


def parse_size(text) -> int:
    """Bytes from ``"8G"``, ``"512M"``, ``"2.5GB"``, ``"1000"`` or a number (binary units)."""
    if isinstance(text, (int, float)) and not isinstance(text, bool):
        value = float(text)
        if not value > 0:
            raise ValueError(f"memory size must be positive, got {text!r}")
        return int(value)
    m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:[eE][+-]?[0-9]+)?)\s*([A-Za-z]*)\s*", str(text))
    if not m or m.group(2).upper() not in _UNITS:
        raise ValueError(f"memory size must look like 8G, 512M or a number of bytes, got {text!r}")
    value = float(m.group(1)) * _UNITS[m.group(2).upper()]
    if not value > 0:
        raise ValueError(f"memory size must be positive, got {text!r}")
    return int(value)


def format_size(nbytes) -> str:
    """``"7.6 MiB"``, ``"12.3 GiB"``: binary units, one decimal."""
    v = float(nbytes)
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if abs(v) < 1024 or unit == "TiB":
            return f"{v:.0f} {unit}" if unit == "B" else f"{v:.1f} {unit}"
        v /= 1024
    return f"{v:.1f} TiB"  # pragma: no cover


def machine_memory() -> int:
    """Physical memory of the machine in bytes (``/proc/meminfo``, else ``os.sysconf``)."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemTotal:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):  # pragma: no cover - exotic platforms
        return 8 * 2**30


def budget_bytes() -> int:
    """The memory budget in bytes (module docstring: :func:`set_budget`, then
    ``ARAP_GLE_MEMORY``, then half the machine's memory)."""
    if _BUDGET is not None:
        return _BUDGET
    env = os.environ.get(MEMORY_ENV, "").strip()
    if env:
        try:
            return parse_size(env)
        except ValueError as exc:
            raise ValueError(f"{MEMORY_ENV}: {exc}") from None
    return machine_memory() // 2


def set_budget(size):
    """Set the budget for this process (``"8G"``, bytes, or ``None`` to go back to
    ``ARAP_GLE_MEMORY`` / half the machine). Returns the previous setting (for restoring)."""
    global _BUDGET
    old = _BUDGET
    _BUDGET = None if size is None else parse_size(size)
    return old


def check_memory(nbytes, what: str, advice: str = "") -> None:
    """Raise :class:`MemoryBudgetError` when ``nbytes`` exceeds the budget.

    Parameters
    ----------
    nbytes : estimated size of what is about to be allocated (bytes)
    what : what it is, e.g. ``"K[:, H] for 8020 handles on 163842 vertices (n × l)"``
    advice : what to do instead, e.g. ``"fix the unmoving vertices through an ROI"``
    """
    nbytes = float(nbytes)
    budget = budget_bytes()
    if nbytes > budget:
        msg = (f"{what} needs {format_size(nbytes)}, more than the memory budget of "
               f"{format_size(budget)}; refused before allocating, so nothing was lost")
        if advice:
            msg += f". Instead: {advice}"
        msg += (f" (the budget is half the machine's memory by default; set {MEMORY_ENV}, "
                "e.g. 16G, or arap_gle.memory.set_budget to change it)")
        raise MemoryBudgetError(msg)
