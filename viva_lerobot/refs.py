"""The two artefacts every command names the same way, as LeRobot names them.

- A LeRobot dataset: `--dataset.root` (its folder) and `--dataset.repo_id` (`DatasetRef`), as
  `lerobot-train --dataset.repo_id=... --dataset.root=...`; a goal frame's dataset is
  `--goal.dataset.root` / `--goal.dataset.repo_id`.
- A value saved by viva-train: `--value.path` (`ValueRef`), as `lerobot-train --policy.path=...`
  loads a saved policy. viva-train's `--value.path` is the value it starts from (fine-tuning),
  the way `--policy.path` is for lerobot-train; every other command reads the value it is given.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


@dataclass
class DatasetRef:
    root: Path | None = None  # the dataset's folder
    repo_id: str | None = None  # default: the dataset's own (meta/viva.json) or local/<folder name>

    def is_set(self) -> bool:
        return self.root is not None or self.repo_id is not None


@dataclass
class ValueRef:
    path: str | None = None  # a value written by viva-train (<output_dir>/final; the run folder means its final/)

    def __post_init__(self):
        self.path = run_folder_child(self.path, "final", "config.json", "--value.path")


def run_folder_child(path, child: str, marker: str, flag: str):
    """A run folder given where its saved result is meant (viva-train's `<output_dir>` for its `final/`, viva-rl's
    for its `agent_final/`): the child folder, with a line saying so; any other path as it was."""
    if path is None:
        return path
    p = Path(str(path)).expanduser()
    if p.is_dir() and not (p / marker).exists() and (p / child / marker).is_file():
        import logging

        logging.getLogger(__name__).info("%s=%s is a run folder: reading its %s/", flag, path, child)
        return str(p / child)
    return path
