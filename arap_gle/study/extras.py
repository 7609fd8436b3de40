"""The optional dependencies of sweeps and sweep reports (the ``sweep`` extra: dask with
distributed, pandas, pyarrow). Only the sweep modules import them, through :func:`need`,
when they are used: the rest of the package works without them.

Examples
--------
>>> need("math").sqrt(4.0)
2.0
>>> need("no_such_module_xyz")
Traceback (most recent call last):
...
RuntimeError: sweeps need no_such_module_xyz, which is not installed: pip install -e ".[sweep]" (or pip install "arap-gle[sweep]")
"""
from __future__ import annotations

import importlib

__all__ = ["need", "SWEEP_EXTRA"]

#: what ``pip install -e ".[sweep]"`` brings (pyproject.toml's ``sweep`` extra)
SWEEP_EXTRA = ("dask[distributed]", "pandas", "pyarrow")


def need(module: str):
    """Import ``module`` or raise :class:`RuntimeError` saying how to install the extra
    (the command line prints it as one error line, exit status 1)."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        top = module.split(".")[0]
        raise RuntimeError(f"sweeps need {top}, which is not installed: pip install -e \".[sweep]\" "
                           f"(or pip install \"arap-gle[sweep]\")") from exc
