"""Every docstring example in the package runs and prints what it says."""
import doctest
import importlib
import pkgutil

import pytest

import arap_gle
import solvers

MODULES = [f"{p.__name__}.{m.name}" for p in (arap_gle, solvers) for m in pkgutil.iter_modules(p.__path__)
           if m.name != "__main__"]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    mod = importlib.import_module(name)
    res = doctest.testmod(mod, optionflags=doctest.ELLIPSIS)
    assert res.failed == 0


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
