"""The ``where`` predicate language of scene files.

A predicate selects rest vertices by their coordinates, e.g. ``abs(z) < 0.1`` or
``x > 1.5 and not (y < 0)``. It is parsed with :mod:`ast` and checked against a
whitelist; it is never handed to ``eval`` or compiled to code. Evaluation is
vectorised: ``x``, ``y`` and ``z`` are the columns of the rest positions.

Grammar (Python's expression syntax, restricted):

- variables ``x``, ``y``, ``z``; numbers (``1``, ``0.5``, ``1e-3``);
- arithmetic ``+ - * / **`` and unary ``-``/``+``;
- comparisons ``< <= > >= == !=``, chained too (``-0.1 < z < 0.1``);
- ``and``, ``or``, ``not`` on booleans; parentheses;
- functions ``abs(e)``, ``sqrt(e)``, ``min(a, b, ...)``, ``max(a, b, ...)`` (element-wise);
  ``min(e)`` / ``max(e)`` with one argument is the minimum / maximum over all vertices
  (so ``x > max(x) - 0.1`` selects the end of a shape).

Types are checked before evaluation: arithmetic and functions take numbers, ``and``/
``or``/``not`` take booleans, and the whole predicate must be a boolean. Every number
must stay finite: a sub-expression that overflows or is undefined at some vertex
(``x**1e308``, ``1/(x-x)``, ``sqrt(-1)``) is an error naming it, the first such vertex and its
coordinates, rather than a comparison with inf or NaN that silently selects the wrong set.

Examples
--------
>>> import numpy as np
>>> from arap_gle.scene.where import evaluate_predicate
>>> V = np.array([[0.0, 0, -1], [0.5, 0, 0.05], [1.0, 0, 1]])
>>> evaluate_predicate("abs(z) < 0.1", V).tolist()
[False, True, False]
>>> evaluate_predicate("x > max(x) - 0.1", V).tolist()
[False, False, True]
"""
from __future__ import annotations

import ast

import numpy as np

from ..errors import SceneError

__all__ = ["ALLOWED", "Predicate", "parse_predicate", "evaluate_predicate"]

#: The summary shown in every error message.
ALLOWED = "allowed: x, y, z, numbers, + - * / **, comparisons, and/or/not, abs min max sqrt"

_VARIABLES = {"x": 0, "y": 1, "z": 2}
_FUNCTIONS = {"abs", "min", "max", "sqrt"}
_BINOPS = {ast.Add: np.add, ast.Sub: np.subtract, ast.Mult: np.multiply,
           ast.Div: np.true_divide, ast.Pow: np.power}
_CMPOPS = {ast.Lt: np.less, ast.LtE: np.less_equal, ast.Gt: np.greater,
           ast.GtE: np.greater_equal, ast.Eq: np.equal, ast.NotEq: np.not_equal}
_MAX_LENGTH = 2000

_NUM, _BOOL = "number", "boolean"


class _Invalid(Exception):
    def __init__(self, message):
        self.message = message


class _NotFinite(Exception):
    def __init__(self, node, value):
        self.node, self.value = node, value


def _describe(node) -> str:
    """A short human name for a disallowed AST node."""
    names = {
        ast.Attribute: "attribute access", ast.Subscript: "indexing", ast.Lambda: "lambda",
        ast.IfExp: "if/else", ast.List: "a list", ast.Tuple: "a tuple", ast.Dict: "a dict",
        ast.Set: "a set", ast.ListComp: "a comprehension", ast.GeneratorExp: "a generator",
        ast.SetComp: "a comprehension", ast.DictComp: "a comprehension",
        ast.JoinedStr: "an f-string", ast.NamedExpr: "':='", ast.Starred: "'*'",
        ast.Await: "await", ast.Yield: "yield", ast.YieldFrom: "yield", ast.Slice: "a slice",
    }
    return names.get(type(node), type(node).__name__)


class Predicate:
    """A parsed, type-checked predicate; call :meth:`evaluate` on rest positions."""

    def __init__(self, text: str):
        self.text = text
        if not isinstance(text, str):
            raise SceneError(f"where must be a string, got {type(text).__name__}")
        if len(text) > _MAX_LENGTH:
            raise SceneError(f"where = {text[:40]!r}...: longer than {_MAX_LENGTH} characters")
        src = text.strip()
        if not src:
            raise SceneError(f'where = "{text}": empty predicate; e.g. "abs(z) < 0.1"')
        try:
            tree = ast.parse(src, mode="eval")
        except SyntaxError as exc:
            hint = ""
            if "=" in src and "==" not in src and not any(op in src for op in ("<=", ">=", "!=")):
                hint = " (use '==' to compare)"
            col = f" at column {exc.offset}" if exc.offset else ""
            raise SceneError(f'where = "{text}": syntax error{col}{hint}; {ALLOWED}') from None
        self._src = src
        self._tree = tree.body
        try:
            kind = self._check(self._tree)
        except _Invalid as exc:
            raise SceneError(f'where = "{text}": {exc.message}') from None
        except RecursionError:
            raise SceneError(f'where = "{text}": nested too deeply') from None
        if kind != _BOOL:
            raise SceneError(
                f'where = "{text}": is a number, not a true/false condition; '
                f'compare it, e.g. "{src} > 0"')

    # ----------------------------------------------------------------- checking
    def _seg(self, node) -> str:
        seg = ast.get_source_segment(self._src, node)
        return seg if seg is not None else _describe(node)

    def _bad(self, node, what=None):
        what = what or f"'{self._seg(node)}'"
        return _Invalid(f"{what} is not allowed; {ALLOWED}")

    def _expect(self, node, kind, context):
        got = self._check(node)
        if got != kind:
            raise _Invalid(f"{context} needs a {kind}, but '{self._seg(node)}' is a {got}")
        return got

    def _check(self, node) -> str:
        if isinstance(node, ast.Constant):
            v = node.value
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise self._bad(node)
            if not np.isfinite(float(v)):
                raise _Invalid(f"the number '{self._seg(node)}' is not finite")
            return _NUM
        if isinstance(node, ast.Name):
            if node.id in _VARIABLES:
                return _NUM
            if node.id in _FUNCTIONS:
                raise _Invalid(f"'{node.id}' is a function; call it, e.g. '{node.id}(x)'; {ALLOWED}")
            raise self._bad(node)
        if isinstance(node, ast.UnaryOp):
            if isinstance(node.op, (ast.USub, ast.UAdd)):
                return self._expect(node.operand, _NUM, f"unary '{'-' if isinstance(node.op, ast.USub) else '+'}'")
            if isinstance(node.op, ast.Not):
                return self._expect(node.operand, _BOOL, "'not'")
            raise self._bad(node, "'~'")
        if isinstance(node, ast.BinOp):
            if type(node.op) not in _BINOPS:
                sym = {ast.Mod: "%", ast.FloorDiv: "//", ast.BitAnd: "&", ast.BitOr: "|",
                       ast.BitXor: "^", ast.LShift: "<<", ast.RShift: ">>",
                       ast.MatMult: "@"}.get(type(node.op), type(node.op).__name__)
                hint = {"&": " (use 'and')", "|": " (use 'or')"}.get(sym, "")
                raise _Invalid(f"operator '{sym}' is not allowed{hint}; {ALLOWED}")
            self._expect(node.left, _NUM, "arithmetic")
            self._expect(node.right, _NUM, "arithmetic")
            return _NUM
        if isinstance(node, ast.BoolOp):
            word = "and" if isinstance(node.op, ast.And) else "or"
            for v in node.values:
                self._expect(v, _BOOL, f"'{word}'")
            return _BOOL
        if isinstance(node, ast.Compare):
            for op in node.ops:
                if type(op) not in _CMPOPS:
                    sym = {ast.Is: "is", ast.IsNot: "is not", ast.In: "in",
                           ast.NotIn: "not in"}.get(type(op), type(op).__name__)
                    raise _Invalid(f"comparison '{sym}' is not allowed; {ALLOWED}")
            for v in [node.left, *node.comparators]:
                self._expect(v, _NUM, "a comparison")
            return _BOOL
        if isinstance(node, ast.Call):
            f = node.func
            if not isinstance(f, ast.Name) or f.id not in _FUNCTIONS:
                raise self._bad(f)
            if node.keywords:
                raise _Invalid(f"keyword arguments in '{self._seg(node)}' are not allowed; {ALLOWED}")
            nargs = len(node.args)
            if f.id in ("abs", "sqrt") and nargs != 1:
                raise _Invalid(f"'{f.id}' takes one argument, '{self._seg(node)}' has {nargs}")
            if nargs == 0:
                raise _Invalid(f"'{self._seg(node)}' needs at least one argument")
            for a in node.args:
                if isinstance(a, ast.Starred):
                    raise self._bad(a)
                self._expect(a, _NUM, f"'{f.id}'")
            return _NUM
        raise self._bad(node, f"{_describe(node)} '{self._seg(node)}'")

    # --------------------------------------------------------------- evaluation
    def evaluate(self, V) -> np.ndarray:
        """Evaluate on rest positions ``V`` (n×3); returns an (n,) boolean array."""
        V = np.asarray(V, dtype=np.float64)
        cols = (V[:, 0], V[:, 1], V[:, 2])
        try:
            with np.errstate(all="ignore"):
                out = self._eval(self._tree, cols)
        except _NotFinite as exc:
            raise SceneError(self._not_finite_message(exc, V)) from None
        return np.broadcast_to(np.asarray(out, dtype=bool), (V.shape[0],)).copy()

    def _not_finite_message(self, exc, V) -> str:
        value = np.asarray(exc.value)
        head = f'where = "{self.text}": \'{self._seg(exc.node)}\' is not finite'
        if value.ndim == 0:
            return f"{head} ({float(value)}): it does not depend on the vertex"
        bad = np.flatnonzero(~np.isfinite(value))
        v = int(bad[0])
        x, y, z = (float(c) for c in V[v])
        return (f"{head} at vertex {v} (x = {x:.6g}, y = {y:.6g}, z = {z:.6g}): {float(value[v])}"
                + (f"; {bad.size} vertices in all" if bad.size > 1 else "")
                + "; keep every value finite (overflow or an undefined operation)")

    def _number(self, node, value):
        """``value`` of numeric ``node``, which must be finite at every vertex."""
        if not np.all(np.isfinite(value)):
            raise _NotFinite(node, value)
        return value

    def _eval(self, node, cols):
        if isinstance(node, ast.Constant):
            return np.float64(node.value)
        if isinstance(node, ast.Name):
            return cols[_VARIABLES[node.id]]
        if isinstance(node, ast.UnaryOp):
            v = self._eval(node.operand, cols)
            if isinstance(node.op, ast.USub):
                return np.negative(v)
            if isinstance(node.op, ast.UAdd):
                return v
            return np.logical_not(v)
        if isinstance(node, ast.BinOp):
            return self._number(node, _BINOPS[type(node.op)](self._eval(node.left, cols),
                                                             self._eval(node.right, cols)))
        if isinstance(node, ast.BoolOp):
            fn = np.logical_and if isinstance(node.op, ast.And) else np.logical_or
            vals = [self._eval(v, cols) for v in node.values]
            out = vals[0]
            for v in vals[1:]:
                out = fn(out, v)
            return out
        if isinstance(node, ast.Compare):
            out = None
            left = self._eval(node.left, cols)
            for op, comp in zip(node.ops, node.comparators):
                right = self._eval(comp, cols)
                r = _CMPOPS[type(op)](left, right)
                out = r if out is None else np.logical_and(out, r)
                left = right
            return out
        if isinstance(node, ast.Call):
            args = [self._eval(a, cols) for a in node.args]
            name = node.func.id
            if name == "abs":
                return np.abs(args[0])
            if name == "sqrt":
                return self._number(node, np.sqrt(args[0]))
            if len(args) == 1:  # reduction over all vertices (of finite values)
                return (np.min if name == "min" else np.max)(args[0])
            fn = np.minimum if name == "min" else np.maximum
            out = args[0]
            for a in args[1:]:
                out = fn(out, a)
            return out
        raise AssertionError(f"unchecked node {node!r}")  # pragma: no cover

    def __repr__(self):
        return f"Predicate({self.text!r})"


def parse_predicate(text: str) -> Predicate:
    """Parse and check ``text``; raises :class:`SceneError` naming the offending part."""
    return Predicate(text)


def evaluate_predicate(text: str, V) -> np.ndarray:
    """Parse ``text`` and evaluate it on rest positions ``V`` (n×3): an (n,) bool mask."""
    return Predicate(text).evaluate(V)
