"""Output folders of reports and sweeps: written only where arap-gle wrote before.

A folder is ours when it holds the marker file ``.arap-gle.json`` (``{"generator":
"arap-gle", "kind": "report" | "sweep"}``), which :func:`claim_output_dir` writes into a
folder that does not exist yet or is empty. Any other folder with files in it is refused,
as :mod:`arap_gle.scene.output` refuses to overwrite files a user wrote.

Examples
--------
>>> import tempfile, pathlib
>>> d = pathlib.Path(tempfile.mkdtemp()) / "rep"
>>> claim_output_dir(d, "report") == d, read_marker(d)["kind"]
(True, 'report')
>>> (d.parent / "mine").mkdir(); (d.parent / "mine" / "notes.txt").write_text("x")
1
>>> claim_output_dir(d.parent / "mine", "report")
Traceback (most recent call last):
...
arap_gle.errors.SceneError: refusing to write into .../mine: it holds files arap-gle did not write (notes.txt) and no .arap-gle.json marker; choose another --out
"""
from __future__ import annotations

import json
import os
import secrets
import threading
from pathlib import Path

from ..errors import SceneError
from ..outpaths import check_output_dir
from ..scene.output import GENERATOR

__all__ = ["MARKER", "claim_output_dir", "read_marker", "atomic_write"]

MARKER = ".arap-gle.json"


def read_marker(folder) -> dict | None:
    """The marker of ``folder`` (a dict) if arap-gle wrote it, else ``None``."""
    try:
        d = json.loads((Path(folder) / MARKER).read_text())
    except (OSError, ValueError):
        return None
    return d if isinstance(d, dict) and d.get("generator") == GENERATOR else None


def claim_output_dir(folder, kind: str, inputs=(), **info) -> Path:
    """Make ``folder`` an output folder of ``kind`` and return it as a Path.

    Parameters
    ----------
    folder : path          created if missing
    kind : str             "report" or "sweep"; a folder marked with another kind is refused
    inputs : paths         files the command reads: refused as, or as the parent of, the output
    info : extra entries of the marker (e.g. the sweep file)

    Raises
    ------
    SceneError
        The folder holds files but no marker, is another kind's folder, or contains an input.
    OSError
        The folder cannot be created or written (:func:`arap_gle.outpaths.check_output_dir`).
    """
    folder = Path(folder)
    check_output_dir(folder)  # an OSError now (a parent that is a file, no permission), before the work
    res = folder.resolve()
    for p in inputs:
        p = Path(p).resolve()
        if p == res or res in p.parents:
            raise SceneError(f"refusing to write into {folder}: it holds the input {p}; choose another --out")
    marker = read_marker(res) if res.is_dir() else None
    if res.is_dir() and marker is None:
        theirs = sorted(p.name for p in res.iterdir())
        if theirs:
            shown = ", ".join(theirs[:3]) + (", ..." if len(theirs) > 3 else "")
            raise SceneError(f"refusing to write into {folder}: it holds files arap-gle did not write "
                             f"({shown}) and no {MARKER} marker; choose another --out")
    if marker is not None and marker.get("kind") != kind:
        raise SceneError(f"refusing to write a {kind} into {folder}: it holds a {marker.get('kind')} "
                         f"written by arap-gle; choose another --out")
    res.mkdir(parents=True, exist_ok=True)
    atomic_write(res / MARKER, json.dumps({"generator": GENERATOR, "kind": kind, **(marker or {}), **info},
                                          indent=1, default=str) + "\n")
    return folder


def atomic_write(path, data) -> Path:
    """Write ``data`` (str or bytes) to ``path`` whole or not at all: a temporary file in
    the same folder, of a name no other process or thread uses, renamed over ``path`` (a
    reader, a Ctrl-C or a killed process never leaves half a file)."""
    path = Path(path)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.{threading.get_ident()}.{secrets.token_hex(4)}.tmp")
    try:
        # os.open, not mkstemp: the file gets the usual permissions (0666 less the umask)
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data.encode() if isinstance(data, str) else data)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return path
