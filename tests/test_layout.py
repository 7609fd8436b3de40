"""The code base's structure: imports go one way, no cycles, no private names across
modules, the packaged scenes equal the repository's, and a non-editable install runs."""
from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import REPO, SCENES

PACKAGES = ("arap_gle", "solvers")


def _modules():
    """{module name: path} of every module of the project's packages."""
    out = {}
    for pkg in PACKAGES:
        for p in sorted((REPO / pkg).rglob("*.py")):
            rel = p.relative_to(REPO).with_suffix("")
            parts = list(rel.parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = p
    return out


MODULES = _modules()


def _resolve(mod, node):
    """The absolute module named by an ``import`` / ``from ... import`` node in ``mod``."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    base = node.module or ""
    if node.level:
        pkg = mod.split(".")
        is_pkg = MODULES[mod].name == "__init__.py"
        anchor = pkg if is_pkg else pkg[:-1]
        anchor = anchor[:len(anchor) - (node.level - 1)]
        base = ".".join(anchor + ([base] if base else []))
    names = []
    for a in node.names:
        sub = f"{base}.{a.name}" if base else a.name
        names.append(sub if sub in MODULES else base)
    return names


def _imports(mod, source=None):
    """(target module, imported name or None, line) of every import in ``mod``, at any
    depth (function-level imports count: a lazy import is still a dependency)."""
    tree = ast.parse(MODULES[mod].read_text() if source is None else source, filename=str(MODULES[mod]))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            targets = _resolve(mod, node)
            if isinstance(node, ast.ImportFrom):
                for t, a in zip(targets, node.names):
                    out.append((t, None if t.endswith("." + a.name) else a.name, node.lineno))
            else:
                out.extend((t, None, node.lineno) for t in targets)
    return out


def _project(name):
    return name.split(".")[0] in PACKAGES


def test_solvers_never_import_arap_gle_statically():
    bad = [(m, t, line) for m in MODULES if m.startswith("solvers")
           for t, _, line in _imports(m) if t.split(".")[0] == "arap_gle"]
    assert not bad, f"solvers must not import arap_gle: {bad}"


def test_importing_any_solvers_module_loads_no_arap_gle():
    mods = [m for m in MODULES if m.startswith("solvers")]
    code = ("import importlib, sys\n"
            f"for m in {mods!r}:\n"
            "    importlib.import_module(m)\n"
            "bad = sorted(k for k in sys.modules if k == 'arap_gle' or k.startswith('arap_gle.'))\n"
            "print(bad)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]", f"importing solvers loaded {r.stdout.strip()}"


def _private_imports(m, source=None):
    bad = []
    for t, name, line in _imports(m, source):
        if not _project(t) or t == m:
            continue
        private_module = any(p.startswith("_") and not p.startswith("__") for p in t.split("."))
        private_name = name is not None and name.startswith("_") and not name.startswith("__")
        if private_module or private_name:
            bad.append(f"{MODULES[m].relative_to(REPO)}:{line} imports {t}{'.' + name if name else ''}")
    return bad


def test_no_module_imports_another_modules_private_names():
    bad = [b for m in MODULES for b in _private_imports(m)]
    assert not bad, "\n".join(bad)


def test_the_checks_see_subpackages_and_catch_private_imports():
    assert "solvers.eigen.lanczos" in MODULES and "arap_gle.kernels.exact" in MODULES
    src = ("from .diffusion_wavelets import _LEVEL_CAP\n"
           "def f():\n    from solvers.threads import _CTL\n    import solvers._hidden\n")
    bad = _private_imports("solvers.diffusion_wavelets_sparse", src)
    assert len(bad) == 3, bad
    assert not _private_imports("solvers.diffusion_wavelets_sparse", "from .diffusion_wavelets import LEVEL_CAP\n")


def test_no_import_cycles():
    graph = {m: sorted({t for t, _, _ in _imports(m) if _project(t) and t in MODULES and t != m})
             for m in MODULES}
    # a package's __init__ re-exporting its submodules is an edge package -> submodule; a
    # submodule that imports its own package's __init__ back would close a cycle
    state, stack, cycles = {}, [], []

    def visit(u):
        state[u] = 1
        stack.append(u)
        for v in graph[u]:
            if state.get(v) == 1:
                cycles.append(stack[stack.index(v):] + [v])
            elif v not in state:
                visit(v)
        stack.pop()
        state[u] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)
    assert not cycles, "import cycles:\n" + "\n".join(" -> ".join(c) for c in cycles[:10])


@pytest.mark.parametrize("stem", ["knight", "paper_fig1", "paper_fig2", "paper_fig3a", "paper_fig3b",
                                  "bar_twist", "bar_bend", "butterfly_global", "butterfly_roi",
                                  "butterfly_wavelets"])
def test_packaged_scenes_equal_the_repository_ones(stem):
    from arap_gle.scene.data import SHIPPED, shipped_scene
    assert stem in SHIPPED
    assert shipped_scene(stem).read_bytes() == (SCENES / f"{stem}.toml").read_bytes()


def test_packaged_knight_mesh_equals_the_repository_one():
    from arap_gle.scene.data import default_scene_path
    data = default_scene_path().parent / "meshes"
    for name in ("decimated-knight.off", "decimated-knight-selection.dmat"):
        assert (data / name).read_bytes() == (SCENES / "meshes" / name).read_bytes()


@pytest.mark.slow
def test_non_editable_install_runs_the_default_scene_from_another_folder(tmp_path):
    """``pip install --no-deps --target`` builds a wheel from the repository (no editable
    links), then ``python -m arap_gle run`` from an unrelated folder finds the packaged
    default scene and writes its frames there. (.ci/run also does this in a fresh venv.)"""
    target = tmp_path / "site"
    r = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps",
                        "--target", str(target), str(REPO)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {**os.environ, "PYTHONPATH": str(target)}
    probe = subprocess.run([sys.executable, "-c", "import arap_gle; print(arap_gle.__file__)"],
                           capture_output=True, text=True, cwd=work, env=env, timeout=120)
    assert probe.stdout.strip().startswith(str(target)), probe.stdout + probe.stderr
    r = subprocess.run([sys.executable, "-m", "arap_gle", "run", "--frames", "2", "--quiet"],
                       capture_output=True, text=True, cwd=work, env=env, timeout=600)
    assert r.returncode == 0, r.stderr
    out = work / "knight_out"
    # frames in the format of the knight's mesh file, OFF (issue 23)
    assert sorted(p.name for p in out.iterdir()) == [".arap-gle.json", "frame_0000.off", "frame_0001.off",
                                                    "report.json"]


def test_no_code_decides_from_the_reason_text():
    """Outcomes are decided from ``EditResult.stop`` / ``.failed`` / ``.converged``; ``reason``
    is for people (issue 19): no comparison or membership test reads it anywhere in the
    package (the runner and the CLI once tested ``'tol = 0' in reason``)."""
    bad = []
    for path in sorted((REPO / "arap_gle").rglob("*.py")) + sorted((REPO / "solvers").rglob("*.py")):
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if not isinstance(node, ast.Compare):
                continue
            for side in [node.left, *node.comparators]:
                reads = (isinstance(side, ast.Attribute) and side.attr == "reason") or (
                    isinstance(side, ast.Subscript) and isinstance(side.slice, ast.Constant)
                    and side.slice.value == "reason") or (
                    isinstance(side, ast.Call) and isinstance(side.func, ast.Attribute)
                    and side.func.attr == "get" and side.args
                    and isinstance(side.args[0], ast.Constant) and side.args[0].value == "reason")
                if reads:
                    bad.append(f"{path.relative_to(REPO)}:{node.lineno}")
    assert not bad, f"decided from the reason text: {bad}"
