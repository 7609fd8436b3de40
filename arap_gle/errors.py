"""Exception types of arap-gle.

Every error a user can provoke with bad input is one of these (all are ``ValueError``
subclasses, so ``except ValueError`` catches them), and its message names the
offending element: the vertex, the face, the handle, the scene file and table.
"""


class MeshError(ValueError):
    """A mesh is unusable: an empty or unreadable file, non-finite coordinates, bad or
    degenerate faces, non-manifold edges or vertices, unreferenced vertices, operators that
    overflow, or a connected component that a method needs pinned but that has no handle."""


class HandleError(ValueError):
    """Handles or targets are malformed (empty, out of range, conflicting, wrong
    shape, non-finite)."""


class SceneError(ValueError):
    """A scene file is malformed; the message names the file and the table or handle."""


class RoiError(ValueError):
    """A region of interest is malformed: empty, ids out of range or repeated, made for
    another mesh, or a kernel made for another ROI."""


class OutputError(ValueError):
    """An output path the user gave cannot be written (a file where a folder is needed, a
    folder that does not accept new files, an unsupported image format, a folder holding
    files arap-gle did not write); found before the work starts. ``path`` is the path."""

    def __init__(self, message, path=None):
        super().__init__(message)
        self.path = None if path is None else str(path)
