"""The layout of ``solvers/``: it imports nothing of ``arap_gle``, and no module of the
project imports another module's private (``_``-prefixed) names."""
from __future__ import annotations

import ast
import pkgutil
import subprocess
import sys
from pathlib import Path

import solvers

REPO = Path(__file__).resolve().parents[1]
SOLVERS = Path(solvers.__file__).resolve().parent
PROJECT = ("solvers", "arap_gle")


def _solvers_modules() -> list[str]:
    mods = ["solvers"]
    mods += [m.name for m in pkgutil.walk_packages(solvers.__path__, "solvers.")]
    return sorted(mods)


def test_walk_finds_the_eigen_package():
    mods = _solvers_modules()
    assert {"solvers.eigen", "solvers.eigen.lanczos", "solvers.ldlt", "solvers.backends"} <= set(mods)


def test_importing_solvers_loads_no_arap_gle():
    # One fresh interpreter imports every module in turn: sys.modules only grows, so a
    # module that loaded arap_gle (directly or through another) is caught at its import.
    code = (
        "import importlib, sys\n"
        f"for name in {_solvers_modules()!r}:\n"
        "    importlib.import_module(name)\n"
        "    bad = sorted(m for m in sys.modules if m == 'arap_gle' or m.startswith('arap_gle.'))\n"
        "    assert not bad, f'importing {name} loaded {bad}'\n"
    )
    res = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True,
                         timeout=300, env={**__import__("os").environ, "PYTHONPATH": str(REPO)})
    assert res.returncode == 0, res.stderr[-2000:]


def _module_name(path: Path) -> tuple[str, bool]:
    """Dotted name of a project file, and whether it is a package ``__init__``."""
    rel = path.relative_to(REPO).with_suffix("")
    parts = list(rel.parts)
    is_pkg = parts[-1] == "__init__"
    if is_pkg:
        parts = parts[:-1]
    return ".".join(parts), is_pkg


def _resolve(node: ast.ImportFrom, name: str, is_pkg: bool) -> str:
    if not node.level:
        return node.module or ""
    base = name.split(".") if is_pkg else name.split(".")[:-1]
    base = base[:len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _private(part: str) -> bool:
    return part.startswith("_") and not (part.startswith("__") and part.endswith("__"))


def _in_project(module: str) -> bool:
    return module.split(".")[0] in PROJECT


def private_imports(path: Path, source: str | None = None) -> list[str]:
    """``from X import _y`` / ``import X._y`` / ``from X._y import z`` with ``X`` another
    module of the project, in one file (``source``: its text, read from ``path`` if None)."""
    name, is_pkg = _module_name(path)
    out = []
    src = path.read_text() if source is None else source
    for node in ast.walk(ast.parse(src, str(path))):
        if isinstance(node, ast.ImportFrom):
            mod = _resolve(node, name, is_pkg)
            if not _in_project(mod):
                continue
            if any(_private(p) for p in mod.split(".")):
                out.append(f"{path.name}:{node.lineno}: from {mod} import ...")
            if mod == name:
                continue  # a module may name its own privates
            for a in node.names:
                # ``from package import _module`` names a private submodule: also private
                if _private(a.name):
                    out.append(f"{path.name}:{node.lineno}: from {mod} import {a.name}")
        elif isinstance(node, ast.Import):
            for a in node.names:
                if _in_project(a.name) and any(_private(p) for p in a.name.split(".")):
                    out.append(f"{path.name}:{node.lineno}: import {a.name}")
    return out


def test_no_module_imports_another_modules_private_names():
    bad = [hit for path in sorted(SOLVERS.rglob("*.py")) for hit in private_imports(path)]
    assert not bad, "private names imported across modules:\n" + "\n".join(bad)


def test_the_private_import_check_catches_them():
    src = ("from .pencil import _secret\nfrom solvers.eigen import lanczos\nimport solvers._x\n"
           "from ..cholesky import __all__\nfrom . import _other\n")
    hits = private_imports(SOLVERS / "eigen" / "slicing.py", src)
    assert hits == ["slicing.py:1: from solvers.eigen.pencil import _secret",
                    "slicing.py:3: import solvers._x",
                    "slicing.py:5: from solvers.eigen import _other"]
