"""Errors of the bag subpackage; each names the path it is about."""

from __future__ import annotations

from pathlib import Path


class BagError(Exception):
    """Base class: anything that makes a bag unreadable or unwritable."""

    def __init__(self, path: str | Path, message: str) -> None:
        self.path = Path(path)
        super().__init__(f"{self.path}: {message}")


class BagExistsError(BagError):
    """The output already exists; a recording never overwrites data."""

    def __init__(self, path: str | Path) -> None:
        super().__init__(path, "already exists, refusing to overwrite an existing bag "
                               "(choose another output directory or remove it)")


class BagFormatError(BagError):
    """The input is not a rosbag2 MCAP bag we can read (or is damaged beyond use)."""
