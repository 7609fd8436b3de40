"""Package data: the scenes the commands use without being given one, so that they work
after any kind of install, from any folder: the default scene of ``arap-gle run``
(libigl tutorial 405's knight, with its mesh), the paper's figures and the butterfly-effect
figure (``arap-gle figure``) and the bars of the Anderson benchmark. The files are byte-for-byte copies of the
repository's ``scenes/`` (a test keeps them equal); ``scenes/`` stays the place of all
scenes."""
from __future__ import annotations

from importlib import resources
from pathlib import Path

__all__ = ["default_scene_path", "shipped_scene", "shipped_mesh", "is_packaged", "SHIPPED", "DEFAULT_SCENE"]

DEFAULT_SCENE = "knight.toml"
#: the scenes shipped inside the package (stems)
SHIPPED = ("knight", "paper_fig1", "paper_fig2", "paper_fig3a", "paper_fig3b", "bar_twist", "bar_bend",
           "butterfly_global", "butterfly_roi", "butterfly_wavelets")


def _root() -> Path:
    return Path(str(resources.files(__name__)))


def default_scene_path() -> Path:
    """The default scene shipped with the package (the knight of libigl's tutorial 405)."""
    return _root() / DEFAULT_SCENE


def shipped_scene(stem: str) -> Path:
    """The packaged copy of ``scenes/<stem>.toml`` (one of :data:`SHIPPED`)."""
    if stem not in SHIPPED:
        raise ValueError(f"no scene {stem!r} ships with the package; shipped: {', '.join(SHIPPED)}")
    return _root() / f"{stem}.toml"


def shipped_mesh(name: str = "decimated-knight.off") -> Path:
    """The packaged mesh file ``meshes/<name>`` (the README's and the tutorials' examples
    use it, so they run from any folder).

    >>> shipped_mesh().name
    'decimated-knight.off'
    """
    p = _root() / "meshes" / name
    if not p.is_file():
        have = sorted(q.name for q in (_root() / "meshes").iterdir())
        raise ValueError(f"no mesh {name!r} ships with the package; shipped: {', '.join(have)}")
    return p


def is_packaged(path) -> bool:
    """Whether ``path`` lies inside this package's data folder."""
    try:
        Path(path).resolve().relative_to(_root().resolve())
        return True
    except ValueError:
        return False
