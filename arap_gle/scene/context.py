"""Error context of the scene loader: which file, which table, which key; and the value
checks of :mod:`arap_gle.validate` re-raised as :class:`~arap_gle.errors.SceneError`
with that context in front."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10 (pyproject: tomli there)
    import tomli as tomllib

from ..errors import SceneError
from ..validate import check_number, check_vec3, suggest

__all__ = ["Where", "known", "read_toml"]


def known(choices) -> str:
    """The choices as a list for an error message, each once, in their order."""
    return ", ".join(dict.fromkeys(choices))


class Where:
    """Error context: the file and the location inside it."""

    def __init__(self, path, where=""):
        self.path = str(path)
        self.where = where

    def sub(self, part, sep=": ") -> "Where":
        return Where(self.path, f"{self.where}{sep if self.where else ''}{part}")

    def error(self, message) -> SceneError:
        loc = f"{self.where}: " if self.where else ""
        return SceneError(f"{self.path}: {loc}{message}")

    def check_keys(self, table: dict, allowed, what):
        for k in table:
            if k not in allowed:
                raise self.error(f"unknown key '{k}' in {what}{suggest(k, allowed)} "
                                 f"(known: {known(allowed)})")

    # value checks (arap_gle.validate) with this context in the message
    def number(self, v, what, positive=False) -> float:
        return float(check_number(v, what, lo=0.0 if positive else None, lo_open=positive,
                                  error=self.error))

    def integer(self, v, what, lo=None, hi=None) -> int:
        return check_number(v, what, lo=lo, hi=hi, integer=True, error=self.error)

    def vec3(self, v, what) -> np.ndarray:
        return check_vec3(v, what, error=self.error)

    def table(self, v, what) -> dict:
        if not isinstance(v, dict):
            raise self.error(f"{what} must be a table, got {type(v).__name__} {v!r}")
        return v

    def string(self, v, what) -> str:
        if not isinstance(v, str):
            raise self.error(f"{what} must be a string, got {v!r}")
        return v


def read_toml(path, what="file", error=SceneError) -> dict:
    """Parse a TOML file; ``error`` names the file and, for syntax errors, the line."""
    path = Path(path)
    if not path.is_file():
        raise error(f"{path}: no such {what} (resolved: {path.resolve()})")
    try:
        with open(path, "rb") as fh:
            doc = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path}: TOML syntax error: {exc}") from None
    except UnicodeDecodeError as exc:
        raise error(f"{path}: not UTF-8 text: {exc}") from None
    except RecursionError:
        # tomllib parses nested arrays and inline tables recursively
        raise error(f"{path}: TOML nested too deeply (arrays or inline tables inside one another "
                    f"beyond what the parser can hold; no {what} needs more than a few levels)") from None
    depth = _depth(doc)
    if depth > MAX_DEPTH:
        raise error(f"{path}: TOML nested more than {MAX_DEPTH} levels deep (tables and arrays inside "
                    f"one another); a {what} needs a few")
    return doc


#: the deepest nesting of tables and arrays a TOML input may have (the formats need < 10)
MAX_DEPTH = 64


def _depth(doc) -> int:
    """The nesting depth of tables and arrays in ``doc``, without recursion."""
    deepest, todo = 0, [(doc, 1)]
    while todo:
        v, d = todo.pop()
        deepest = max(deepest, d)
        if d > MAX_DEPTH:
            break
        items = v.values() if isinstance(v, dict) else v
        todo.extend((x, d + 1) for x in items if isinstance(x, (dict, list)))
    return deepest
