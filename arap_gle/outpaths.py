"""Early checks of output paths, so that a command fails before its work, not after it.

Each raises the :class:`OSError` subclass that writing would raise (the command line maps
it to exit status 1), with the path and the reason. They only look: nothing is created.

Examples
--------
>>> import tempfile
>>> from pathlib import Path
>>> from arap_gle.outpaths import check_output_dir, check_output_file
>>> with tempfile.TemporaryDirectory() as d:
...     (Path(d) / "notes.txt").write_text("mine")
...     ok = check_output_dir(Path(d) / "new" / "folder")
...     try:
...         check_output_dir(Path(d) / "notes.txt" / "out")
...     except NotADirectoryError as exc:
...         print(exc.strerror)
4
cannot create the output folder: notes.txt is a file, not a folder
"""
from __future__ import annotations

import errno
import os
from pathlib import Path

__all__ = ["check_output_dir", "check_output_file"]


def _existing_ancestor(path: Path) -> Path:
    p = path
    while not os.path.lexists(p) and p != p.parent:
        p = p.parent
    return p


def _check_creatable_under(path: Path, what: str):
    """The nearest existing ancestor of ``path`` must be a writable folder."""
    base = _existing_ancestor(path.parent if path != path.parent else path)
    if not base.is_dir():
        raise NotADirectoryError(errno.ENOTDIR, f"cannot create the {what}: {base.name} is a file, "
                                                f"not a folder", str(path))
    if not os.access(base, os.W_OK | os.X_OK):
        raise PermissionError(errno.EACCES, f"cannot create the {what}: the folder {base} is not "
                                            "writable", str(path))


def check_output_dir(path) -> Path:
    """``path`` is an existing writable folder or can be created as one."""
    path = Path(path)
    if os.path.lexists(path):
        if not path.is_dir():
            raise NotADirectoryError(errno.ENOTDIR, "the output folder exists and is not a folder",
                                     str(path))
        if not os.access(path, os.W_OK | os.X_OK):
            raise PermissionError(errno.EACCES, "the output folder is not writable", str(path))
        return path
    _check_creatable_under(path, "output folder")
    return path


def check_output_file(path) -> Path:
    """``path`` is a writable file or can be created in an existing folder."""
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(errno.EISDIR, "the output file is a folder", str(path))
    if os.path.lexists(path):
        if not os.access(path, os.W_OK):
            raise PermissionError(errno.EACCES, "the output file is not writable", str(path))
        return path
    parent = path.parent
    if not parent.is_dir():
        if os.path.lexists(parent) or _existing_ancestor(parent).is_file():
            raise NotADirectoryError(errno.ENOTDIR, f"cannot write the output file: "
                                                    f"{_existing_ancestor(parent).name} is a file, "
                                                    "not a folder", str(path))
        raise FileNotFoundError(errno.ENOENT, f"cannot write the output file: the folder {parent} "
                                              "does not exist", str(path))
    if not os.access(parent, os.W_OK | os.X_OK):
        raise PermissionError(errno.EACCES, f"cannot write the output file: the folder {parent} is "
                                            "not writable", str(path))
    return path
