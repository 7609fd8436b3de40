"""Every docstring example in the package runs and prints what it says, and every public
module has examples."""
import doctest
import importlib
import pkgutil

import pytest

import arap_gle
import solvers

_FINDER = doctest.DocTestFinder()


def _all_modules():
    """Every module of arap_gle and solvers, subpackages included (not ``__main__``)."""
    names = []
    for pkg in (arap_gle, solvers):
        names.append(pkg.__name__)
        names += [m.name for m in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + ".")
                  if not m.name.endswith("__main__")]
    return names


def _examples(name) -> int:
    """How many docstring examples module ``name`` has (its own objects only)."""
    return sum(len(t.examples) for t in _FINDER.find(importlib.import_module(name)))


ALL_MODULES = _all_modules()
MODULES = [m for m in ALL_MODULES if _examples(m) > 0]

#: The modules of the public API (``arap_gle.__all__``, the scene and kernel entry points,
#: validation and tables): each must show how it is used.
PUBLIC = sorted({
    "arap_gle.mesh.mesh", "arap_gle.mesh.io", "arap_gle.mesh.shapes",
    "arap_gle.methods.linear", "arap_gle.methods.arap", "arap_gle.methods.libigl_arap",
    "arap_gle.methods.editor", "arap_gle.methods.arap_energy", "arap_gle.methods.registry",
    "arap_gle.gle", "arap_gle.result",
    "arap_gle.kernels.spectral", "arap_gle.kernels.exact", "arap_gle.kernels.basis",
    "arap_gle.kernels.wavelets", "arap_gle.kernels.eigenbasis",
    "arap_gle.scene.loader", "arap_gle.scene.runner", "arap_gle.scene.where",
    "arap_gle.validate", "arap_gle.tables", "arap_gle.mesh.roi", "arap_gle.memory",
    "arap_gle.viewer.session", "arap_gle.methods.rotation_editing",
    "arap_gle.kernels.segmentation", "arap_gle.mesh.writers", "arap_gle.mesh.tetmesh",
    "arap_gle.methods.dynamics", "arap_gle.kernels.localized",
})


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    mod = importlib.import_module(name)
    res = doctest.testmod(mod, optionflags=doctest.ELLIPSIS)
    assert res.attempted > 0
    assert res.failed == 0


def test_walk_finds_the_subpackages():
    assert {"arap_gle.mesh.io", "arap_gle.kernels.exact", "arap_gle.scene.runner",
            "solvers.cholesky"} <= set(ALL_MODULES)


def test_every_public_module_has_examples():
    missing = [m for m in PUBLIC if m not in MODULES]
    assert not missing, f"public modules without a docstring example: {missing}"


def test_public_list_covers_the_package_api():
    """Every function and class of ``arap_gle.__all__`` (exceptions aside) lives in a module
    of PUBLIC, so a new public entry point needs examples too."""
    homes = {getattr(arap_gle, n).__module__ for n in arap_gle.__all__
             if callable(getattr(arap_gle, n)) and not (
                 isinstance(getattr(arap_gle, n), type) and issubclass(getattr(arap_gle, n), Exception))}
    assert homes <= set(PUBLIC), sorted(homes - set(PUBLIC))


def test_readme_example_runs():
    import re
    from pathlib import Path
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    code = re.search(r"```python\n(.*?)```", readme, re.S).group(1)
    import os
    cwd = os.getcwd()
    os.chdir(Path(__file__).resolve().parents[1])
    try:
        ns = {}
        exec(compile(code, "README.md", "exec"), ns)
    finally:
        os.chdir(cwd)
    out = ns["out"]
    assert out.converged and out.handle_residual < 1e-9
