"""Writing a session's state as a TOML scene (``Session.save_scene``).

The saved scene reproduces what the session solves for:

- ``[mesh]``: the same file (its path relative to the saved file when it lies in the
  saved file's folder or below, absolute otherwise), or the same generator;
- one ``[[handle]]`` per group with its exact vertex ids (``select = { ids = [...] }``)
  and its resolved ``center``;
- the motion: a group with an override gets the override as its **final keyframe, at the
  session's time t**: its keys before ``t`` are kept and a ``matrix`` key at ``t``
  follows, which holds until ``t = 1`` (after the last key a motion holds). A group
  without override whose motion goes on after ``t`` is cut the same way, with its
  transform at ``t`` as the final key. So at ``t = 1`` (``run_scene(saved, frames=1)``)
  every group's targets are the session's, and an animation of the saved scene replays
  the scene's motion up to ``t`` and then moves (matrices interpolated linearly) to the
  edited pose;
- the ROI as an ``[roi]`` table (:func:`arap_gle.viewer.roi.roi_scene_tables`);
- ``[method]`` with the resolved parameters, ``[frames]``, ``[view]``.

Beside the scene, the current shape (the session's positions ``U``) is written as
``<stem>_shape.<ext>`` (:func:`shape_path`; the mesh file's format, PLY for a generated
mesh) by :func:`arap_gle.mesh.write_mesh`, keeping the input's texture coordinates,
materials and (recomputed) normals, so the edit can be taken to another tool.

Nothing the user wrote is overwritten: the file is refused if it is one of the scene's
inputs (the scene file itself, its mesh, its selections), and an existing file is replaced
only when arap-gle wrote it (:func:`written_by_viewer`: a scene that begins with this
writer's header; a shape file whose header says ``written by arap-gle``, or that the
replaced scene names as its shape). Both checks run before anything is written.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import OutputError
from ..outpaths import atomic_write, check_not_input
from ..scene.transforms import Key
from .roi import roi_scene_tables

__all__ = ["scene_document", "write_scene", "saved_keys", "shape_path", "written_by_viewer", "HEADER"]

#: the first words of every scene this module writes (how a later save knows the file is ours)
HEADER = "# Saved by arap-gle view"


def _plain(v):
    """TOML-writable values: tuples to lists, numpy to Python; ``None`` entries dropped."""
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items() if x is not None}
    if isinstance(v, (list, tuple, np.ndarray)):
        return [_plain(x) for x in (v.tolist() if isinstance(v, np.ndarray) else v)]
    if isinstance(v, (np.bool_, bool)):
        return bool(v)
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.floating):
        return float(v)
    return v


def saved_keys(group, t: float, override) -> list:
    """The keys of ``group`` in the saved scene (module docstring): unchanged when there is
    no override and no key after ``t``; else the keys before ``t`` and a matrix key at ``t``."""
    if override is None and not any(k.t > t for k in group.keys):
        return list(group.keys)
    M = np.array(override if override is not None else group.transform(t), dtype=np.float64)
    return [k for k in group.keys if k.t < t] + [Key(t, matrix=M)]


def _key_table(k: Key) -> dict:
    d = {"t": float(k.t)}
    if k.matrix is not None:
        d["matrix"] = np.asarray(k.matrix, dtype=np.float64).tolist()
        return d
    if k.translate is not None:
        d["translate"] = np.asarray(k.translate, dtype=np.float64).tolist()
    if k.rotate is not None:
        axis, degrees = k.rotate
        d["rotate"] = {"axis": np.asarray(axis, dtype=np.float64).tolist(), "degrees": float(degrees)}
    if k.scale is not None:
        d["scale"] = np.asarray(k.scale, dtype=np.float64).tolist()
    return d


def _mesh_table(source: dict, folder: Path) -> dict:
    if "path" not in source:
        return _plain(dict(source))
    mesh = Path(source["path"]).resolve()
    options = {k: source[k] for k in ("strict", "laplacian") if k in source}
    try:
        rel = mesh.relative_to(folder.resolve())
        return {"path": rel.as_posix(), **options}
    except ValueError:
        return {"path": str(mesh), **options}


def scene_document(session, path) -> dict:
    """The saved scene of ``session`` as a dict (what :func:`write_scene` writes to ``path``)."""
    path = Path(path)
    scene = session.scene
    doc = {}
    if scene.description:
        doc["description"] = scene.description
    doc["mesh"] = _mesh_table(scene.mesh_source, path.parent)
    handles = []
    for g in session.groups:
        tab = {"name": g.name, "select": {"ids": [int(v) for v in g.ids]},
               "center": np.asarray(g.center, dtype=np.float64).tolist()}
        keys = saved_keys(g, session.t, session.overrides.get(g.name))
        if keys:
            tab["key"] = [_key_table(k) for k in keys]
        handles.append(tab)
    doc["handle"] = handles
    doc.update(roi_scene_tables(session.roi, session.fixed_groups))
    doc["method"] = _plain(dict(session.params))
    doc["frames"] = {"count": int(scene.frames)}
    if session.camera:
        doc["view"] = _plain(dict(session.camera))
    return doc


def shape_path(session, path) -> Path:
    """Where :func:`write_scene` writes the current shape for a scene saved as ``path``:
    ``<stem>_shape`` with the extension of the frames of ``arap-gle run``
    (:func:`arap_gle.scene.runner.frame_format`)."""
    from ..scene.runner import frame_format

    path = Path(path)
    return path.with_name(f"{path.stem}_shape{frame_format(session.scene)}")


def _head(path: Path, size=512) -> bytes:
    try:
        with open(path, "rb") as fh:
            return fh.read(size)
    except OSError:
        return b""


def written_by_viewer(path, scene_file=None) -> bool:
    """Whether the existing file ``path`` is arap-gle's to replace: a scene saved by
    :func:`write_scene` (its first line starts with :data:`HEADER`), a mesh whose header
    says ``written by arap-gle`` (OBJ, PLY), or, for a shape file, one that the saved
    scene ``scene_file`` (itself arap-gle's) names as its shape (OFF has no comments)."""
    path = Path(path)
    head = _head(path)
    if head.startswith(HEADER.encode()) or b"written by arap-gle" in head:
        return True
    if scene_file is not None and Path(scene_file).is_file():
        text = _head(Path(scene_file), 4096)
        return text.startswith(HEADER.encode()) and f" is in {path.name}.".encode() in text
    return False


def _check_ours(path: Path, what: str, scene_file=None):
    if path.exists() and not written_by_viewer(path, scene_file):
        raise OutputError(f"{path}: refusing to overwrite the {what}: the file is there and "
                          f"arap-gle did not write it; choose another path", path)


def write_scene(session, path, shape=True) -> Path:
    """Write the scene of ``session`` to ``path`` (TOML; folders made as needed) and, with
    ``shape``, the current positions beside it (:func:`shape_path`). Refuses an input file
    of the session's scene (:class:`~arap_gle.errors.SceneError`) and an existing file
    arap-gle did not write (:class:`~arap_gle.errors.OutputError`, :func:`written_by_viewer`);
    nothing is written when either file is refused."""
    import tomli_w

    from ..mesh.writers import write_mesh

    path = check_not_input(session.scene, path, "saved scene")
    mesh_file = check_not_input(session.scene, shape_path(session, path), "current shape") \
        if shape else None
    _check_ours(path, "saved scene")
    if mesh_file is not None:
        _check_ours(mesh_file, "current shape", scene_file=path)
    doc = scene_document(session, path)
    header = (f"{HEADER} from {session.scene.path} at t = {session.t:g}"
              f"{' with overrides of ' + ', '.join(sorted(session.overrides)) if session.overrides else ''}.\n"
              "# Overrides are the final keyframe at that t (they hold until t = 1).\n")
    path.parent.mkdir(parents=True, exist_ok=True)
    if mesh_file is not None:
        write_mesh(mesh_file, session.mesh, session.U)
        header += f"# The shape at t = {session.t:g} is in {mesh_file.name}.\n"
    atomic_write(path, header + tomli_w.dumps(doc))
    return path
