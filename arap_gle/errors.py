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
