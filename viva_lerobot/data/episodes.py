"""What a converter hands the dataset writer: episodes (`Episode`), their provenance (`Provenance`), the
shards of a large source (`ShardedEpisodes`, `Shard`), and the checks every episode passes before it is written."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from viva_lerobot.errors import VivaError
from viva_lerobot.invocation import command_line

DEFAULT_TASK = "navigate"


@dataclass
class Episode:
    """One trajectory: `frames[key]` is an array with one row per step; `task` its instruction."""

    frames: dict[str, np.ndarray]
    task: str = DEFAULT_TASK
    source: str = ""  # the file (and position in it) that this episode came from

    def __len__(self) -> int:
        return len(next(iter(self.frames.values()))) if self.frames else 0


@dataclass
class Provenance:
    converter: str
    source_files: list[str] = field(default_factory=list)
    command: str = field(default_factory=command_line)
    dropped: dict[str, int] = field(default_factory=dict)  # reason -> count
    skipped: list[dict[str, str]] = field(default_factory=list)  # per-file reasons (video clips)
    extra: dict[str, Any] = field(default_factory=dict)  # source-specific metadata
    config: dict[str, Any] = field(default_factory=dict)  # the command's fully resolved config
    source_sha256: dict[str, str] = field(default_factory=dict)  # file -> sha256 (filled in by the writer)


class NoEpisodes(VivaError):
    """Every episode of the source was dropped or skipped: there is nothing to write."""


@dataclass
class Shard:
    """One part of a large conversion, written by one worker process as a dataset of its own.

    `read(provenance)` yields the shard's episodes and records what it skips in `provenance`
    (`skipped`, `dropped`, and numbers under `extra["counts"]`, which are summed over shards);
    lists under `extra["per_episode"]` (one entry per written episode) are joined in shard order.
    It must be picklable: a dataclass instance with `__call__`, or a module-level function.
    `name` must change whenever the shard's contents would: a rerun reuses a finished shard
    of the same name.
    """

    name: str
    read: Callable[[Provenance], Iterable[Episode]]


@dataclass
class ShardedEpisodes:
    """Episodes that `write_dataset` writes shard by shard and then aggregates.

    Finished shards wait in `.<output name>.shards/` beside the output; once every shard is
    there, lerobot's `aggregate_datasets` joins them (in this order) into the output, which
    appears atomically, and the work folder is removed.
    """

    shards: list[Shard]
    num_workers: int = 1  # worker processes; 1 writes the shards in this process
    max_shards_per_run: int | None = None  # write at most this many new shards, then stop (rerun to go on)


def shard_name(index: int, identity: Any) -> str:
    """`shard-00012-<hash>`: the position in the plan and a hash of what decides its contents."""
    digest = hashlib.sha256(json.dumps(identity, sort_keys=True, default=str).encode()).hexdigest()[:12]
    return f"shard-{index:05d}-{digest}"


def check_episode(ep: Episode, features: Mapping[str, dict], number: int) -> None:
    where = ep.source or f"episode {number}"
    if len(ep) == 0:
        raise VivaError(f"{where}: episode has no frames")
    missing = [k for k in features if k not in ep.frames]
    if missing:
        raise VivaError(f"{where}: missing feature(s) {missing}")
    n = len(ep)
    for key, spec in features.items():
        arr = ep.frames[key]
        if len(arr) != n:
            raise VivaError(f"{where}: feature {key!r} has {len(arr)} steps, expected {n}")
        shape = tuple(spec["shape"])
        if tuple(arr.shape[1:]) != shape:
            raise VivaError(f"{where}: feature {key!r} has shape {tuple(arr.shape[1:])} per step, expected {shape}")
        if spec["dtype"] in ("image", "video") and arr.dtype != np.uint8:
            raise VivaError(f"{where}: image feature {key!r} has dtype {arr.dtype}, expected uint8")
        if spec["dtype"] not in ("image", "video", "string") and not np.all(np.isfinite(arr.astype(np.float64))):
            raise VivaError(f"{where}: feature {key!r} contains NaN or inf")


