"""Transition storage for SAC-RLPD: the online replay buffer, the prior data, and the 50/50 sampler.

Every sampler returns a batch dict of torch tensors with the keys in `BATCH_KEYS`; `masks` is
the bootstrap mask of the critic target (0 where the episode truly ended, 1 elsewhere).
"""

from __future__ import annotations

import numpy as np
import torch

OBSERVATIONS, ACTIONS, REWARDS, NEXT_OBSERVATIONS, MASKS = (
    "observations", "actions", "rewards", "next_observations", "masks")
BATCH_KEYS = (OBSERVATIONS, ACTIONS, REWARDS, NEXT_OBSERVATIONS, MASKS)
ACTION_CLIP = 1.0 - 1e-5  # rlpd.md: prior-data actions are clipped to +-(1 - 1e-5)


def _to_torch(arrays: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
    return {k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in arrays.items()}


class ReplayBuffer:
    """A preallocated ring buffer of online transitions (float32 numpy arrays)."""

    def __init__(self, obs_dim: int, action_dim: int, capacity: int, seed: int = 0):
        self.capacity = capacity
        self.observations = np.zeros((capacity, obs_dim), np.float32)
        self.actions = np.zeros((capacity, action_dim), np.float32)
        self.rewards = np.zeros(capacity, np.float32)
        self.next_observations = np.zeros((capacity, obs_dim), np.float32)
        self.masks = np.zeros(capacity, np.float32)
        self.size = 0
        self._next = 0
        self.rng = np.random.default_rng(seed)

    def __len__(self) -> int:
        return self.size

    def insert(self, obs, action, reward: float, next_obs, terminated: bool) -> None:
        """Store one env step. Pass gymnasium's `terminated`, never `truncated`: a time limit is
        not the end of the task, so the target still bootstraps through it (mask 1)."""
        i = self._next
        self.observations[i] = obs
        self.actions[i] = action
        self.rewards[i] = reward
        self.next_observations[i] = next_obs
        self.masks[i] = 0.0 if terminated else 1.0  # online mask: 0 only on a true terminal
        self._next = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, n: int) -> dict[str, torch.Tensor]:
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        idx = self.rng.integers(0, self.size, size=n)
        return _to_torch({OBSERVATIONS: self.observations[idx], ACTIONS: self.actions[idx],
                          REWARDS: self.rewards[idx], NEXT_OBSERVATIONS: self.next_observations[idx],
                          MASKS: self.masks[idx]})


class OfflineData:
    """The prior data as flat transition arrays; masks are 1 - terminals."""

    def __init__(self, observations, actions, rewards, next_observations, terminals,
                 action_clip: float | None = ACTION_CLIP, seed: int = 0):
        self.observations = np.asarray(observations, np.float32)
        self.actions = np.asarray(actions, np.float32)
        if action_clip is not None:  # rlpd.md: into the open interval of the tanh-squashed policy
            self.actions = np.clip(self.actions, -action_clip, action_clip)
        self.rewards = np.asarray(rewards, np.float32).reshape(-1)
        self.next_observations = np.asarray(next_observations, np.float32)
        self.masks = 1.0 - np.asarray(terminals, np.float32).reshape(-1)  # offline mask: 1 - terminal
        n = len(self.observations)
        if not (len(self.actions) == len(self.rewards) == len(self.next_observations) == len(self.masks) == n):
            raise ValueError("offline arrays must all have the same number of transitions")
        self.size = n
        self.rng = np.random.default_rng(seed)

    def __len__(self) -> int:
        return self.size

    def sample(self, n: int) -> dict[str, torch.Tensor]:
        idx = self.rng.integers(0, self.size, size=n)
        return _to_torch({OBSERVATIONS: self.observations[idx], ACTIONS: self.actions[idx],
                          REWARDS: self.rewards[idx], NEXT_OBSERVATIONS: self.next_observations[idx],
                          MASKS: self.masks[idx]})


def sample_symmetric(online, offline, batch_size: int, num_slices: int = 1) -> dict[str, torch.Tensor]:
    """A batch of batch_size * num_slices rows in which EVERY batch_size slice is half offline,
    half online (rlpd.md's symmetric sampling): the two halves are interleaved row by row
    (offline rows even, online rows odd), so any even-length contiguous slice is 50/50."""
    if batch_size % 2:
        raise ValueError(f"symmetric sampling needs an even batch_size, got {batch_size}")
    half = batch_size // 2 * num_slices
    off, on = offline.sample(half), online.sample(half)
    return {k: torch.stack([off[k], on[k]], dim=1).reshape(2 * half, *off[k].shape[1:]) for k in off}
