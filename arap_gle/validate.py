"""Validation of user input: numbers, whole numbers, choices, booleans, 3-vectors.

One module so that every check words its error the same way wherever the value came
from (a Python argument, a ``[method]`` table, a scene key, a generator parameter).
Each check takes ``what`` (the name shown to the user) and ``error`` (the exception type
to raise: :class:`ValueError` or one of its subclasses in :mod:`arap_gle.errors`) and
returns the normalised value.

Examples
--------
>>> from arap_gle.validate import check_number, check_choice, suggest
>>> check_number(3, "r", lo=1, integer=True)
3
>>> suggest("bilaplacain", ["gradient", "bilaplacian"])
" (did you mean 'bilaplacian'?)"
>>> check_choice("anderson", ("none", "anderson"), "accelerate")
'anderson'
>>> check_choice("fast", ("none", "anderson"), "accelerate")
Traceback (most recent call last):
...
ValueError: accelerate must be 'none' or 'anderson', got 'fast'
"""
from __future__ import annotations

import difflib
import math
import numbers

import numpy as np

__all__ = ["suggest", "check_choice", "check_number", "check_bool", "check_vec3", "check_gamma",
           "check_accelerate", "ACCELERATIONS", "is_number"]

#: the accepted values of ``accelerate`` (``None`` in Python, ``"none"`` in scenes = off)
ACCELERATIONS = ("none", "anderson")


def suggest(word, choices) -> str:
    """``" (did you mean 'x'?)"`` for the closest of ``choices`` to ``word``, else ``""``."""
    close = difflib.get_close_matches(str(word), [str(c) for c in choices], n=1, cutoff=0.5)
    return f" (did you mean '{close[0]}'?)" if close else ""


def check_choice(value, choices, what, error=ValueError):
    """``value`` if it is one of ``choices``; otherwise ``error`` naming them (and the
    nearest one)."""
    choices = tuple(choices)
    try:
        ok = value in choices
    except TypeError:  # unhashable values in a tuple test still work; be safe
        ok = False
    if not ok:
        listed = (" or ".join(map(repr, choices)) if len(choices) == 2
                  else "one of " + ", ".join(map(repr, choices)))
        hint = suggest(value, [c for c in choices if isinstance(c, str)]) if isinstance(value, str) else ""
        raise error(f"{what} must be {listed}, got {value!r}{hint}")
    return value


def is_number(v) -> bool:
    """A real number that is not a bool (``True`` is an ``int`` in Python)."""
    return isinstance(v, (numbers.Real, np.floating, np.integer)) and not isinstance(v, (bool, np.bool_))


def check_number(value, what, *, lo=None, hi=None, lo_open=False, integer=False, error=ValueError):
    """A finite real number (``int`` when ``integer``) within ``[lo, hi]`` (``(lo, hi]``
    when ``lo_open``)."""
    if not is_number(value):
        raise error(f"{what} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise error(f"{what} must be a finite number, got {value!r}")
    if integer:
        if v != int(v):
            raise error(f"{what} must be an integer, got {value!r}")
        v = int(value)
    below = lo is not None and (v <= lo if lo_open else v < lo)
    above = hi is not None and v > hi
    if below or above:
        if lo is not None and hi is not None:
            rng = f"between {lo:g} and {hi:g}" if not lo_open else f"in ({lo:g}, {hi:g}]"
        elif lo is not None:
            rng = f"> {lo:g}" if lo_open else f">= {lo:g}"
        else:
            rng = f"<= {hi:g}"
        raise error(f"{what} must be {rng}, got {value!r}")
    return v


def check_bool(value, what, error=ValueError) -> bool:
    """``True`` or ``False`` (no truthy numbers or strings)."""
    if not isinstance(value, (bool, np.bool_)):
        raise error(f"{what} must be true or false, got {value!r}")
    return bool(value)


def check_vec3(value, what, error=ValueError) -> np.ndarray:
    """Three finite numbers ``[x, y, z]`` as a float64 array (inf and nan refused)."""
    try:
        items = list(value)
    except TypeError:
        items = None
    if items is None or len(items) != 3 or not all(is_number(c) and math.isfinite(float(c)) for c in items):
        raise error(f"{what} must be three numbers [x, y, z], got {value!r}")
    return np.array(items, dtype=np.float64)


def check_gamma(gamma, error=ValueError) -> float:
    """The GLE soft-constraint weight γ: a finite number >= 0 (0 = hard constraints)."""
    return float(check_number(gamma, "gamma", lo=0.0, error=error))


def check_accelerate(accelerate, what="accelerate", error=ValueError):
    """``None`` (off; also spelled ``"none"``) or ``"anderson"``; returns ``None`` or ``"anderson"``."""
    try:
        check_choice(accelerate, (None,) + ACCELERATIONS, what)
    except ValueError as exc:
        raise error(f"unknown acceleration: {exc}") from None
    return None if accelerate in (None, "none") else accelerate
