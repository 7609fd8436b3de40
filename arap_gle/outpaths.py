"""Where commands write: early checks of output paths, the one output-folder marker, and
whole-file writes.

Checks (:func:`check_output_dir`, :func:`check_output_file`, :func:`check_image_file`)
run before a command's work and raise :class:`~arap_gle.errors.OutputError` (exit status 2:
the path is the user's) naming the path and the reason. They create nothing: whether a
folder accepts new entries is tried with a probe that is removed at once (``/proc`` looks
writable to ``os.access`` but takes no new files).

An output folder is arap-gle's when it holds the marker ``.arap-gle.json``
(``{"generator": "arap-gle", "kind": "run" | "report" | "sweep" | ...}``), which
:func:`claim_output_dir` (reports, sweeps, studies) and :func:`mark_run_dir` (``arap-gle run``,
``view --script --out``) write. A folder holding files but no marker is refused, as is a
folder marked for another kind. Run folders keep their older rule too: a folder may be
written into if it holds no file of a run's names (``report.json``, ``frame_NNNN.*``), or
if its ``report.json`` is arap-gle's (:func:`written_by_us`); inputs of the scene are never
overwritten.

Examples
--------
>>> import tempfile
>>> from pathlib import Path
>>> from arap_gle.errors import OutputError
>>> with tempfile.TemporaryDirectory() as d:
...     _ = (Path(d) / "notes.txt").write_text("mine")
...     ok = check_output_dir(Path(d) / "new" / "folder")
...     try:
...         check_output_dir(Path(d) / "notes.txt" / "out")
...     except OutputError as exc:
...         print(str(exc).split(": ", 1)[1])
cannot create the output folder: notes.txt is a file, not a folder
>>> d = Path(tempfile.mkdtemp()) / "rep"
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
import math
import os
import re
import secrets
import tempfile
import threading
from pathlib import Path

import numpy as np

from .errors import OutputError, SceneError

__all__ = ["GENERATOR", "MARKER", "IMAGE_FORMATS", "FRAME_RE", "check_output_dir", "check_output_file",
           "check_image_file", "claim_output_dir", "read_marker", "mark_run_dir", "atomic_write",
           "jsonable", "default_output_dir", "check_output", "check_not_input", "written_by_us",
           "remove_stale"]

#: marks a folder (and a run's report.json) as arap-gle's
GENERATOR = "arap-gle"
#: the marker file of an output folder
MARKER = ".arap-gle.json"
#: the image formats polyscope writes (checked on polyscope 2.6: other names, .tga .bmp
#: .tiff included, write nothing and raise nothing)
IMAGE_FORMATS = (".png", ".jpg", ".jpeg")
FRAME_RE = re.compile(r"^frame_(\d{4,})\.(ply|obj|off|mesh|png)$")


# --------------------------------------------------------------------------------------
# early checks
# --------------------------------------------------------------------------------------
def _existing_ancestor(path: Path) -> Path:
    p = path
    while not os.path.lexists(p) and p != p.parent:
        p = p.parent
    return p


def _probe(folder: Path, path: Path, what: str):
    """Create and remove a temporary entry in ``folder``: the only sure test that it takes
    new files (``os.access`` says yes for root, and for ``/proc``)."""
    try:
        tmp = tempfile.mkdtemp(prefix=".arap-gle-probe-", dir=folder)
    except OSError as exc:
        raise OutputError(f"{path}: cannot create the {what}: the folder {folder} does not accept "
                          f"new files ({exc.strerror or exc})", path) from None
    os.rmdir(tmp)


def _check_creatable_under(path: Path, what: str):
    """The nearest existing ancestor of ``path`` must be a folder that takes new files."""
    base = _existing_ancestor(path.parent if path != path.parent else path)
    if not base.is_dir():
        raise OutputError(f"{path}: cannot create the {what}: {base.name} is a file, not a folder", path)
    if not os.access(base, os.W_OK | os.X_OK):
        raise OutputError(f"{path}: cannot create the {what}: the folder {base} is not writable", path)
    _probe(base, path, what)


def check_output_dir(path) -> Path:
    """``path`` is an existing writable folder or can be created as one (nothing is created).

    Raises
    ------
    OutputError
        A file is in the way, a folder is not writable or takes no new files."""
    path = Path(path)
    if os.path.lexists(path):
        if not path.is_dir():
            raise OutputError(f"{path}: the output folder exists and is not a folder (Not a directory)",
                              path)
        if not os.access(path, os.W_OK | os.X_OK):
            raise OutputError(f"{path}: the output folder is not writable", path)
        _probe(path, path, "output files")
        return path
    _check_creatable_under(path, "output folder")
    return path


def check_output_file(path, create_parents=False) -> Path:
    """``path`` is a writable file or can be created in an existing folder (in a folder that
    can be created, with ``create_parents``). Nothing is created.

    Raises
    ------
    OutputError
    """
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{path}: the output file is a folder", path)
    if os.path.lexists(path):
        if not os.access(path, os.W_OK):
            raise OutputError(f"{path}: the output file is not writable", path)
        return path
    parent = path.parent
    if not parent.is_dir():
        anc = _existing_ancestor(parent)
        if os.path.lexists(parent) or anc.is_file():
            raise OutputError(f"{path}: cannot write the output file: {anc.name} is a file, not a "
                              "folder", path)
        if not create_parents:
            raise OutputError(f"{path}: cannot write the output file: the folder {parent} does not "
                              "exist (No such file or directory)", path)
        _check_creatable_under(parent, "folder of the output file")
        return path
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"{path}: cannot write the output file: the folder {parent} is not "
                          "writable", path)
    _probe(parent, path, "output file")
    return path


def check_image_file(path, create_parents=True) -> Path:
    """:func:`check_output_file` for a screenshot, whose name must end in one of
    :data:`IMAGE_FORMATS` (what polyscope writes).

    >>> check_image_file("/tmp/view.tiff")
    Traceback (most recent call last):
    ...
    arap_gle.errors.OutputError: /tmp/view.tiff: cannot write a screenshot as '.tiff': polyscope writes .png, .jpg, .jpeg
    """
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{path}: the output file is a folder", path)
    if path.suffix.lower() not in IMAGE_FORMATS:
        kind = f"as {path.suffix!r}" if path.suffix else "without an extension"
        raise OutputError(f"{path}: cannot write a screenshot {kind}: polyscope writes "
                          f"{', '.join(IMAGE_FORMATS)}", path)
    return check_output_file(path, create_parents=create_parents)


# --------------------------------------------------------------------------------------
# the marker
# --------------------------------------------------------------------------------------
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
    kind : str             "report", "sweep", ...; a folder marked with another kind is refused
    inputs : paths         files the command reads: refused as, or as the parent of, the output
    info : extra entries of the marker (e.g. the sweep file)

    Raises
    ------
    SceneError
        The folder holds files but no marker, is another kind's folder, or contains an input.
    OutputError
        The folder cannot be created or written (:func:`check_output_dir`).
    """
    folder = Path(folder)
    check_output_dir(folder)  # before the work: a parent that is a file, no permission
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


def mark_run_dir(folder) -> Path:
    """Write the marker of a run folder (kind ``"run"``) into ``folder`` (which exists)."""
    return atomic_write(Path(folder) / MARKER, json.dumps({"generator": GENERATOR, "kind": "run"}) + "\n")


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


def jsonable(v):
    """``v`` with numpy values as Python ones and non-finite floats as ``None`` (JSON)."""
    if isinstance(v, dict):
        return {str(k): jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return jsonable(v.tolist())
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        v = float(v)
        return v if math.isfinite(v) else None
    if v is None or isinstance(v, str):
        return v
    if isinstance(v, Path):
        return str(v)
    return repr(v)


# --------------------------------------------------------------------------------------
# run folders (arap-gle run, view --script --out)
# --------------------------------------------------------------------------------------
def default_output_dir(scene) -> Path:
    """``<scene dir>/<scene stem>_out/``; for a scene shipped inside the package (the default
    scene), ``./<stem>_out/`` in the current folder instead."""
    from .scene.data import is_packaged

    p = Path(scene.path)
    base = Path.cwd() if is_packaged(p) else p.parent
    return base / f"{p.stem}_out"


def check_output(scene, out, n_frames: int, screenshot: bool, ext: str = ".ply") -> Path:
    """Refuse outputs that would overwrite the scene's inputs or files arap-gle did not
    write, and outputs that cannot be written; return ``out`` as a Path. ``ext`` is the
    frames' extension (``.ply``, ``.obj`` or ``.off``)."""
    out = Path(out)
    res = out.resolve()
    scene_dir = Path(scene.path).resolve().parent
    if res == scene_dir:
        raise SceneError(
            f"{scene.path}: refusing to write the output into the scene file's own directory "
            f"{res}: choose another --out (the default is {default_output_dir(scene)})")
    if res.exists() and not res.is_dir():
        raise SceneError(f"{scene.path}: the output {res} exists and is not a directory")
    inputs = {Path(p).resolve() for p in scene.input_paths}
    names = ["report.json"] + [f"frame_{k:04d}{ext}" for k in range(n_frames)]
    if screenshot:
        names += [f"frame_{k:04d}.png" for k in range(n_frames)]
    for name in names:
        if (res / name).resolve() in inputs:
            raise SceneError(
                f"{scene.path}: refusing to write {res / name}: it would overwrite an input "
                f"file of the scene; choose another --out")
    if res in inputs:
        raise SceneError(f"{scene.path}: the output {res} is an input file of the scene")
    marker = read_marker(res) if res.is_dir() else None
    if marker is not None and marker.get("kind") != "run":
        raise SceneError(f"{scene.path}: refusing to write a run into {res}: it holds a "
                         f"{marker.get('kind')} written by arap-gle; choose another --out")
    if res.is_dir() and marker is None and not written_by_us(res):
        ours = [p for p in sorted(res.iterdir()) if p.name == "report.json" or FRAME_RE.match(p.name)]
        if ours:
            raise SceneError(
                f"{scene.path}: refusing to overwrite {ours[0]}: {res} holds files that arap-gle "
                f"did not write (its report.json is missing or not arap-gle's); choose another --out")
    check_output_dir(out)  # now rather than after the run (a parent that is a file, /proc)
    return out


def check_not_input(scene, path, what="file") -> Path:
    """Refuse to write ``path`` when it is one of the scene's input files (the scene file,
    its mesh, its ``.dmat`` selections); return it as a Path."""
    path = Path(path)
    if path.resolve() in {Path(p).resolve() for p in scene.input_paths}:
        raise SceneError(f"{scene.path}: refusing to write the {what} {path.resolve()}: it would "
                         "overwrite an input file of the scene; choose another path")
    return path


def written_by_us(folder: Path) -> bool:
    """Whether ``folder`` is a run folder of arap-gle: its marker, or (before the marker
    existed) a ``report.json`` of ``arap-gle run``."""
    m = read_marker(folder)
    if m is not None:
        return m.get("kind") == "run"
    try:
        rep = json.loads((Path(folder) / "report.json").read_text())
    except (OSError, ValueError):
        return False
    if not isinstance(rep, dict):
        return False
    # reports from before the generator key carry these three keys
    return rep.get("generator") == GENERATOR or {"scene", "frame_count", "frames"} <= rep.keys()


def remove_stale(out: Path, n_frames: int, screenshot: bool, inputs, written=None, ext=".ply"):
    """Remove the ``frame_NNNN.ply/obj/off/mesh/png`` of an earlier run that this run does not
    rewrite (a longer run's extra frames, frames in another format than this run's
    ``ext``, screenshots when this run takes none, the frames of this run that failed or
    were not solved: ``written`` the indices this run writes, default all of
    ``range(n_frames)``); never an input."""
    if not out.is_dir():
        return
    inputs = {Path(p).resolve() for p in inputs}
    keep = set(range(n_frames)) if written is None else set(written)
    for p in out.iterdir():
        m = FRAME_RE.match(p.name)
        if not m or not p.is_file() or p.resolve() in inputs:
            continue
        kind = m.group(2)
        if (int(m.group(1)) not in keep or (kind == "png" and not screenshot)
                or (kind != "png" and "." + kind != ext)):
            p.unlink()
