"""Where the packaged files live: the URDF, the hydraulic parameters, scenarios and gait data.

In a source checkout (or an editable install) they are the repository's ``models/`` and
``scenarios/`` folders; in a wheel they are copied into ``exo_pin/_share/`` (see
``pyproject.toml``). Either way the functions below return a path that exists.
"""

from __future__ import annotations

from pathlib import Path

from .exceptions import FileMissingError

__all__ = ["data_path", "default_hydraulics_path", "default_urdf_path", "scenarios_dir", "share_dir"]

_PACKAGE = Path(__file__).resolve().parent


def share_dir() -> Path:
    """The folder holding ``models/`` and ``scenarios/``: the wheel's copy or the repository's."""
    for candidate in (_PACKAGE / "_share", _PACKAGE.parent):
        if (candidate / "models" / "urdf" / "exo_sagittal.urdf").is_file():
            return candidate
    raise FileMissingError("exo_pin's packaged models folder", _PACKAGE / "_share" / "models")


def default_urdf_path() -> Path:
    """Path of the packaged sagittal exoskeleton URDF, ``models/urdf/exo_sagittal.urdf``."""
    return share_dir() / "models" / "urdf" / "exo_sagittal.urdf"


def default_hydraulics_path() -> Path:
    """Path of the packaged cylinder parameters, ``models/hydraulics.toml``."""
    return share_dir() / "models" / "hydraulics.toml"


def scenarios_dir() -> Path:
    """Folder of the packaged scenario files (``scenarios/*.toml``)."""
    return share_dir() / "scenarios"


def data_path(name: str) -> Path:
    """Path of a data file shipped inside the package (``exo_pin/data/NAME``)."""
    path = _PACKAGE / "data" / name
    if not path.is_file():
        raise FileMissingError("exo_pin data file", path)
    return path
