"""The source registry of `viva-convert`: one config class per data source.

Each converter module registers a `SourceConfig` subclass under its `--source.type` name and
implements `read(self) -> Conversion`. The command then hands the conversion to the one
dataset writer (`viva_lerobot.data.writer.write_dataset`).
"""

from __future__ import annotations

import abc
from collections.abc import Iterable
from dataclasses import dataclass

from pathlib import Path

import draccus

from viva_lerobot.data.episodes import Episode, Provenance
from viva_lerobot.errors import SourceError


@dataclass
class Conversion:
    episodes: Iterable[Episode]
    features: dict[str, dict]
    fps: int
    provenance: Provenance
    robot_type: str | None = None
    total: int | None = None  # number of episodes, when known up front (for the progress bar)


@dataclass
class SourceConfig(draccus.ChoiceRegistry, abc.ABC):
    @property
    def type(self) -> str:
        return self.get_choice_name(self.__class__)

    @abc.abstractmethod
    def read(self) -> Conversion:
        """Validate the source and return its episodes (lazily where the source is large)."""


@dataclass
class MazeSourceFields:
    """Fields that every maze source shares (`--source.corrupt=true` and friends).

    The paper's corruption drops every trajectory that comes within `corrupt_radius` of the
    evaluation goal `goal` (default: the maze's top-right free cell, as in the paper).
    """

    maze: str = "medium"
    corrupt: bool = False
    corrupt_radius: float | None = None  # default: one maze cell
    goal: list[float] | None = None  # xy; default: the evaluation goal of the maze


def require_folder(path: Path, what: str) -> Path:
    """`path` if it is a folder; else one clear SourceError: it does not exist, or it is a file."""
    if path.is_dir():
        return path
    if path.exists():
        raise SourceError(path, f"is a file, not a folder ({what} must be a folder)")
    raise SourceError(path, f"{what} does not exist")


def require_file(path: Path, what: str) -> Path:
    """`path` if it is a non-empty file; else one clear SourceError naming what is wrong."""
    if path.is_dir():
        raise SourceError(path, f"is a folder, not a file ({what} must be a file)")
    if not path.exists():
        raise SourceError(path, f"{what} not found")
    if path.stat().st_size == 0:
        raise SourceError(path, f"empty file (0 bytes): not a {what}")
    return path
