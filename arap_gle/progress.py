"""Progress bars for long work (eigenbases, wavelet trees, sweeps), through tqdm.

A bar is drawn only where someone can see it: on a terminal (stderr a TTY), unless the
caller passed ``enabled=False`` or the user asked for quiet (``--quiet`` on the command
line, which calls :func:`set_quiet`, or ``ARAP_GLE_QUIET=1`` in the environment).
``ARAP_GLE_PROGRESS=always`` draws them on any stderr (logs, tests).
"""
from __future__ import annotations

import os

__all__ = ["progress_bar", "set_quiet", "is_quiet", "note"]

_QUIET = False


def set_quiet(quiet: bool = True) -> None:
    """Silence (or re-enable) every progress bar and note of this process."""
    global _QUIET
    _QUIET = bool(quiet)


def is_quiet() -> bool:
    return _QUIET or os.environ.get("ARAP_GLE_QUIET", "") not in ("", "0")


def _always() -> bool:
    return os.environ.get("ARAP_GLE_PROGRESS", "") == "always"


def progress_bar(total=None, desc="", enabled=True, unit="it"):
    """A ``tqdm`` bar on stderr (``disable`` decided as in the module docstring).

    Examples
    --------
    >>> with progress_bar(3, "pairs", enabled=False) as bar:
    ...     bar.update(3)
    """
    from tqdm.auto import tqdm

    # None: tqdm's own rule, off when stderr is not a TTY
    disable = True if (not enabled or is_quiet()) else (False if _always() else None)
    return tqdm(total=total, desc=f"[arap-gle] {desc}" if desc else None, disable=disable,
                unit=unit, leave=False, dynamic_ncols=True)


def note(message: str, enabled=True) -> None:
    """One line on stderr, on a terminal only (as a progress bar would be)."""
    import sys

    if enabled and not is_quiet() and (_always() or sys.stderr.isatty()):
        print(f"[arap-gle] {message}", file=sys.stderr, flush=True)
