"""A loaded scene: the rest mesh, its handle groups with their motions, the method."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import HandleError, SceneError
from ..mesh.mesh import Mesh
from ..validate import is_number
from .transforms import Key, interpolate_keys

__all__ = ["Scene", "HandleGroup"]


@dataclass
class HandleGroup:
    """A ``[[handle]]`` table: a named set of vertices and the motion of its targets.

    ``keys`` is sorted by ``t``; empty means the group stays fixed. A transform given
    without keys is stored as one key at ``t = 1``. Before the first key the motion
    starts from the identity at ``t = 0`` (unless that key is at ``t = 0``); after the
    last key it holds.
    """

    name: str
    index: int                       # 1-based position among the [[handle]] tables
    ids: np.ndarray                  # int64 vertex ids
    center: np.ndarray               # rotation / scale center (resolved point)
    keys: list = field(default_factory=list)
    selection: str = ""              # human description of the selection, for reports

    @property
    def moving(self) -> bool:
        return any(not k.is_identity for k in self.keys)

    @property
    def label(self) -> str:
        return f"[[handle]] '{self.name}' (#{self.index})"

    def transform(self, t: float) -> np.ndarray:
        """The 4×4 affine target transform at time ``t`` ∈ [0, 1]."""
        keys = self.keys
        if not keys or not self.moving:
            return np.eye(4)
        if keys[0].t > 0:
            keys = [Key(0.0)] + keys
        if t <= keys[0].t:  # keys[0].t == 0 now
            return keys[0].as_matrix(self.center)
        for a, b in zip(keys[:-1], keys[1:]):
            if t <= b.t:
                s = (t - a.t) / (b.t - a.t)
                return interpolate_keys(a, b, s, self.center)
        return keys[-1].as_matrix(self.center)

    def targets(self, rest: np.ndarray, t: float) -> np.ndarray:
        """Target positions (len(ids)×3) at time ``t`` given the group's rest positions."""
        T = self.transform(t)
        return rest @ T[:3, :3].T + T[:3, 3]


@dataclass
class Scene:
    """A loaded scene (see ``scenes/README.md``).

    Attributes
    ----------
    path : Path          the scene file, as given
    mesh : Mesh          rest mesh
    mesh_source : dict   ``{"path": resolved path}`` or ``{"generate": name, ...params}``
    groups : list of HandleGroup
    method : dict        the ``[method]`` table (with ``name``), parameter values unchecked
    frames : int         ``[frames] count``
    camera : dict|None   the ``[view]`` table (eye, target, up, width, height) if given
    input_paths : list of Path   every file the scene reads (resolved), never overwritten
    roi : ROI|None       the region of interest (the complement of the unmoving groups, and
                         the ``[roi]`` table), or None (:mod:`arap_gle.scene.roi`)
    roi_source : str|None  how the ROI was made, for reports
    fixed_groups : str   "boundary" (unmoving groups fix their vertices through the ROI)
                         or "handles" (they stay handles; ``[roi] fixed_groups``)
    roi_spec : dict      the ``[roi]`` region (select / grow / distance), possibly empty
    dynamics : dict|None  the ``[dynamics]`` table (h, gravity, stiffness, mass): ARAP dynamics,
                         the frames being time steps (also in ``method["dynamics"]``)
    """

    path: Path
    mesh: Mesh
    mesh_source: dict
    groups: list
    method: dict
    frames: int = 1
    camera: dict | None = None
    input_paths: list = field(default_factory=list)
    description: str = ""
    roi: object = None
    roi_source: str | None = None
    fixed_groups: str = "boundary"
    roi_spec: dict = field(default_factory=dict)
    dynamics: dict | None = None

    def handles(self) -> np.ndarray:
        """All handle vertex ids, group after group (int64)."""
        return np.concatenate([g.ids for g in self.groups]).astype(np.int64)

    @property
    def group_of(self) -> np.ndarray:
        """(l,) index into :attr:`groups` of every entry of :meth:`handles`."""
        return np.concatenate([np.full(g.ids.size, i, dtype=np.int64)
                               for i, g in enumerate(self.groups)])

    def targets(self, t: float) -> np.ndarray:
        """(l×3) handle targets at time ``t`` ∈ [0, 1], in the order of :meth:`handles`."""
        if not is_number(t) or not 0.0 <= t <= 1.0:
            raise HandleError(f"{self.path}: time t must be in [0, 1], got {t!r}")
        V = self.mesh.V
        return np.vstack([g.targets(V[g.ids], float(t)) for g in self.groups])

    @property
    def solver_groups(self) -> list:
        """The groups that are the solver's handles: the moving ones when the scene has an
        ROI (the unmoving ones are its boundary), else all."""
        if self.roi is None or self.fixed_groups == "handles":
            return list(self.groups)
        return [g for g in self.groups if g.moving]

    def solver_handles(self) -> np.ndarray:
        """The handles the solver gets (:attr:`solver_groups`), group after group."""
        return np.concatenate([g.ids for g in self.solver_groups]).astype(np.int64)

    def solver_targets(self, t: float) -> np.ndarray:
        """Targets of :meth:`solver_handles` at time ``t``."""
        if not is_number(t) or not 0.0 <= t <= 1.0:
            raise HandleError(f"{self.path}: time t must be in [0, 1], got {t!r}")
        V = self.mesh.V
        return np.vstack([g.targets(V[g.ids], float(t)) for g in self.solver_groups])

    def frame_times(self, count: int | None = None) -> list:
        """Times of the frames: ``[1.0]`` for one frame, else ``k / (count − 1)``."""
        n = self.frames if count is None else int(count)
        if n < 1:
            raise SceneError(f"{self.path}: the number of frames must be at least 1, got {n}")
        if n == 1:
            return [1.0]
        return [k / (n - 1) for k in range(n)]

    @property
    def method_name(self) -> str:
        return self.method["name"]

    def __repr__(self):
        return (f"Scene({str(self.path)!r}, mesh={self.mesh!r}, groups={[g.name for g in self.groups]},"
                f" method={self.method_name!r}, frames={self.frames})")
