"""The frames the value trainer reads: a `FrameIndex` (the datasets' episode index, `open_index`, or
arrays in memory, `ArrayIndex`), which observation it reads (`resolve_obs_key`) and a state's
normalisation (`state_stats`)."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Protocol

import numpy as np
import torch

from viva_lerobot.errors import VivaError
from viva_lerobot.features import OBS_STATE, is_image_key
from viva_lerobot.icvf.config import TrainConfig

log = logging.getLogger(__name__)


class FrameIndex(Protocol):
    """What the trainer reads: viva_lerobot.data.index.EpisodeIndex, or ArrayIndex below."""

    num_frames: int
    dones: np.ndarray  # (N,) bool, True at every episode's last frame
    dataset_of_frame: np.ndarray  # (N,) int
    keys: Sequence[str]
    image_keys: Sequence[str]

    def get(self, key: str, idx: np.ndarray) -> np.ndarray: ...


class ArrayIndex:
    """A FrameIndex over in-memory arrays (synthetic data, tests and benchmarks)."""

    def __init__(self, frames: dict[str, np.ndarray], dones: np.ndarray, dataset_of_frame: np.ndarray | None = None,
                 name: str = "<in-memory>"):
        self.frames = frames
        self.dones = np.asarray(dones, dtype=bool)
        self.num_frames = len(self.dones)
        for key, arr in frames.items():
            if len(arr) != self.num_frames:
                raise VivaError(f"{name}: {key!r} has {len(arr)} frames, dones has {self.num_frames}")
        self.dataset_of_frame = (np.zeros(self.num_frames, dtype=np.int64) if dataset_of_frame is None
                                 else np.asarray(dataset_of_frame))
        self.keys = list(frames)
        self.image_keys = [k for k in self.keys if is_image_key(k)]
        self.roots = [name]

    def get(self, key: str, idx: np.ndarray) -> np.ndarray:
        return self.frames[key][idx]


def open_index(cfg: TrainConfig, share: tuple[int, int] | None = None) -> FrameIndex:
    """The episode index and frame cache of the configured dataset(s); with `share` (rank, world)
    only that process's share of the episodes."""
    from viva_lerobot.data.index import EpisodeIndex  # the dataset layer (foundation issue)

    roots = dataset_roots(cfg)
    repo_ids = [cfg.dataset.repo_id] if isinstance(cfg.dataset.repo_id, str) else cfg.dataset.repo_id
    if repo_ids is not None and len(repo_ids) != len(roots):
        raise VivaError(f"got {len(repo_ids)} dataset.repo_id for {len(roots)} dataset.root")
    # With the observation named, only it is read: datasets with other extra features mix (COG
    # datasets of different tasks carry different `next.info.*` flags).
    from viva_lerobot import cameras

    key = cameras.join(cfg.dataset.obs_key) if isinstance(cfg.dataset.obs_key, list) else cfg.dataset.obs_key
    keys = [key] if key else None
    return EpisodeIndex(roots, repo_ids=repo_ids, cache_dir=cfg.dataset.cache_dir, keys=keys, share=share)


def dataset_roots(cfg: TrainConfig) -> list[Path]:
    d = cfg.dataset
    if d.root is not None:
        roots = [Path(r) for r in ([d.root] if isinstance(d.root, str) else d.root)]
        missing = [str(r) for r in roots if not r.is_dir()]
        if missing:
            raise VivaError(f"dataset root(s) not found: {', '.join(missing)}")
        return roots
    if d.repo_id is not None:
        from huggingface_hub import snapshot_download
        from lerobot.utils.constants import HF_LEROBOT_HOME

        ids = [d.repo_id] if isinstance(d.repo_id, str) else d.repo_id
        # A local dataset in lerobot's own location first (where viva-convert writes by default).
        roots = []
        for r in ids:
            local = Path(HF_LEROBOT_HOME) / r
            if (local / "meta" / "info.json").is_file():
                roots.append(local)
                continue
            try:
                roots.append(Path(snapshot_download(r, repo_type="dataset", local_dir=local)))
            except Exception as e:  # offline, no such repo, no access
                raise VivaError(f"dataset {r!r} is not in {local} and the hub download failed ({type(e).__name__}: "
                                f"{str(e).splitlines()[0][:200] if str(e) else ''}); set --dataset.root to a local copy") from e
        return roots
    raise VivaError("no dataset: set --dataset.root=<folder> (or a list) or --dataset.repo_id=<hub id>")


def _where(index: FrameIndex) -> str:
    """The dataset root(s) behind an index, for error messages."""
    roots = getattr(index, "roots", None) or [p.root for p in getattr(index, "parts", [])] or ["<dataset>"]
    return ", ".join(str(r) for r in roots)


def resolve_obs_key(index: FrameIndex, requested: str | list[str] | None) -> str:
    from viva_lerobot import cameras

    where = _where(index)
    if isinstance(requested, list):
        requested = cameras.join(requested)
    if requested is not None:
        missing = [k for k in cameras.split(requested) if k not in index.keys]
        if missing:
            raise VivaError(f"dataset {where} has no feature {missing[0]!r}; it has {sorted(index.keys)}")
        return requested
    if OBS_STATE in index.keys:
        cameras = list(getattr(index, "image_keys", []) or [])
        if cameras:  # never silently: a robot dataset with cameras most likely wants an image value
            log.warning("dataset %s: no --dataset.obs_key, so the value reads %s (a state value); it also has the "
                        "camera(s) %s: --dataset.obs_key=<camera> trains an image value on one of them",
                        where, OBS_STATE, ", ".join(cameras))
        return OBS_STATE
    if len(index.image_keys) == 1:
        return index.image_keys[0]
    raise VivaError(
        f"dataset {where}: cannot choose the observation (no {OBS_STATE!r}, image keys {list(index.image_keys)}); "
        "set --dataset.obs_key"
    )


def state_stats(index: FrameIndex, key: str, accelerator=None, chunk: int = 1 << 16) -> tuple[np.ndarray, np.ndarray]:
    """Per-dimension mean and std of a state feature over every frame (float64 sums); with an
    `accelerator` whose processes hold shares of the data, over all the shares together."""
    total = total_sq = None
    for start in range(0, index.num_frames, chunk):
        x = index.get(key, np.arange(start, min(start + chunk, index.num_frames))).astype(np.float64)
        total = x.sum(0) if total is None else total + x.sum(0)
        total_sq = (x * x).sum(0) if total_sq is None else total_sq + (x * x).sum(0)
    count = float(index.num_frames)
    if accelerator is not None and accelerator.num_processes > 1:
        packed = torch.tensor(np.concatenate([total, total_sq, [count]]), dtype=torch.float64, device=accelerator.device)
        packed = accelerator.reduce(packed, "sum")
        total, total_sq, count = (packed[:len(total)].cpu().numpy(), packed[len(total):-1].cpu().numpy(),
                                  float(packed[-1]))
    mean = total / count
    std = np.sqrt(np.maximum(total_sq / count - mean * mean, 0.0))
    if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(std))):
        raise VivaError(f"dataset {_where(index)}: feature {key!r} contains NaN or inf: cannot normalise it")
    return mean.astype(np.float32), std.astype(np.float32)
