"""Files that ship inside the fgcal package: the robot files and simulation configs of ``configs/``.

They are package data (``fgcal/configs``, found with :mod:`importlib.resources`), so ``fgcal demo``,
``fgcal paper-sim`` and the importers' default robots work from a wheel installed anywhere, not only from a
checkout. In a checkout ``fgcal/configs`` is a link to the repository's ``configs/`` folder (one copy of each
file); the wheel holds the files themselves.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from fgcal.errors import InputError

#: the bundled folders and what they hold
BUNDLED_FOLDERS = {"robots": "robot files", "sim": "simulation configs"}


def bundled_root() -> Path:
    """The folder of the bundled configs (``.../fgcal/configs``), with ``robots/`` and ``sim/`` in it."""
    root = resources.files("fgcal") / "configs"
    if not isinstance(root, Path):
        raise InputError(f"fgcal's bundled configs are not on the file system ({root}); install fgcal from a "
                         "wheel or a folder, not from a zip archive")
    return root


def bundled_config(folder: str, name: str) -> Path:
    """Path of a bundled file, e.g. ``bundled_config("robots", "ur5.yaml")``; a one-line error if missing."""
    if folder not in BUNDLED_FOLDERS:
        raise InputError(f"bundled config folder {folder!r}: expected one of {', '.join(BUNDLED_FOLDERS)}")
    path = bundled_root() / folder / name
    if not path.is_file():
        have = ", ".join(bundled_names(folder)) or "none"
        raise InputError(f"bundled {BUNDLED_FOLDERS[folder]}: no {folder}/{name} in {path.parent} (has: {have}); "
                         "the fgcal install is incomplete or the name is wrong")
    return path


def bundled_names(folder: str) -> list[str]:
    """File names of one bundled folder (``"robots"`` or ``"sim"``), sorted."""
    path = bundled_root() / folder
    return sorted(p.name for p in path.glob("*.yaml")) if path.is_dir() else []
