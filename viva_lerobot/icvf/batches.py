"""The value trainer's batch stream: sampled transitions, their frames fetched (and cropped), run by
DataLoader workers. Every batch is a pure function of (seed, process rank, step): the stream seeds a
fresh numpy Generator per step, so workers, kills and resumes do not change what is sampled."""

from __future__ import annotations

import numpy as np
import torch
from torch.utils.data import DataLoader, IterableDataset, get_worker_info

from viva_lerobot.features import is_image_key
from viva_lerobot.icvf.augment import random_crop
from viva_lerobot.icvf.data import FrameIndex
from viva_lerobot.icvf.sampler import ICVFSampler


class BatchStream(IterableDataset):
    """Yields whole sampled batches, forever; the batch for `step` depends only on (seed, rank, step).

    A batch is {"frames": (4B, *obs) = [s; s'; s+; z], "reward_outcome", ..., "step"}. With W
    workers, worker w produces steps start+1+w, start+1+w+W, ...; the DataLoader returns them
    in step order.
    """

    def __init__(self, index: FrameIndex, sampler: ICVFSampler, obs_key: str, batch_size: int, seed: int,
                 rank: int = 0, start_step: int = 0, crop_padding: int = 0):
        self.index, self.sampler, self.obs_key = index, sampler, obs_key
        self.batch_size, self.seed, self.rank, self.start_step = batch_size, seed, rank, start_step
        self.crop_padding = crop_padding if is_image_key(obs_key) else 0

    def batch_at(self, step: int) -> dict[str, torch.Tensor | int]:
        rng = np.random.default_rng([self.seed, self.rank, step])
        ids = self.sampler.sample(self.batch_size, rng)
        idx = np.concatenate([ids.obs, ids.next_obs, ids.outcome, ids.intent])
        frames = self.index.get(self.obs_key, idx)  # one fetch for the four observations
        if self.crop_padding:
            frames = random_crop(frames, self.crop_padding, rng)
        batch: dict[str, torch.Tensor | int] = {"frames": torch.from_numpy(np.ascontiguousarray(frames)), "step": step}
        for name in ("reward_outcome", "mask_outcome", "reward_intent", "mask_intent"):
            batch[name] = torch.from_numpy(getattr(ids, name))
        return batch

    def __iter__(self):
        info = get_worker_info()
        worker, num_workers = (info.id, info.num_workers) if info is not None else (0, 1)
        step = self.start_step + 1 + worker
        while True:
            yield self.batch_at(step)
            step += num_workers


def batch_to_device(batch: dict, device: torch.device) -> dict[str, torch.Tensor]:
    frames = batch["frames"].to(device, non_blocking=True)
    out = dict(zip(("obs", "next_obs", "outcome", "intent"), frames.chunk(4)))
    for name in ("reward_outcome", "mask_outcome", "reward_intent", "mask_intent"):
        out[name] = batch[name].to(device, non_blocking=True)
    return out


def make_loader(stream: BatchStream, num_workers: int, pin_memory: bool) -> DataLoader:
    return DataLoader(stream, batch_size=None, num_workers=num_workers, pin_memory=pin_memory,
                      prefetch_factor=4 if num_workers > 0 else None)
