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
# Optional columns: a frozen value V(s, g) and V(s', g) of each transition, stored once (at the env
# step online, at load time for the prior data) instead of recomputed at every update. The value
# is frozen, so this gives the same rewards as computing it on every batch (rlpd.md: the method
# does the former in antmaze and the latter in COG) at the cost of one forward pass per env step.
VALUES, NEXT_VALUES = "values", "next_values"
ACTION_CLIP = 1.0 - 1e-5  # rlpd.md: prior-data actions are clipped to +-(1 - 1e-5)


def _to_torch(arrays: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
    return {k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in arrays.items()}


class ReplayBuffer:
    """A preallocated ring buffer of online transitions (float32 numpy arrays)."""

    def __init__(self, obs_dim: int, action_dim: int, capacity: int, seed: int = 0, with_values: bool = False):
        self.capacity = capacity
        self.with_values = with_values
        self.values = np.zeros(capacity if with_values else 0, np.float32)
        self.next_values = np.zeros(capacity if with_values else 0, np.float32)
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

    @property
    def arrays(self) -> tuple[str, ...]:
        """The names of the stored columns (what a checkpoint must save)."""
        return BATCH_KEYS + ((VALUES, NEXT_VALUES) if self.with_values else ())

    def insert(self, obs, action, reward: float, next_obs, terminated: bool, value: float | None = None,
               next_value: float | None = None) -> None:
        """Store one env step. Pass gymnasium's `terminated`, never `truncated`: a time limit is
        not the end of the task, so the target still bootstraps through it (mask 1)."""
        i = self._next
        if self.with_values:
            if value is None or next_value is None:
                raise ValueError("this buffer stores values: pass value and next_value")
            self.values[i], self.next_values[i] = value, next_value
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
        return _to_torch({k: getattr(self, k)[idx] for k in self.arrays})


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
        self.values = self.next_values = None

    def set_values(self, values: np.ndarray, next_values: np.ndarray) -> None:
        """Attach V(s, g) and V(s', g) of every transition (then sampled as `values`, `next_values`)."""
        values, next_values = (np.asarray(v, np.float32).reshape(-1) for v in (values, next_values))
        if len(values) != self.size or len(next_values) != self.size:
            raise ValueError(f"expected {self.size} values, got {len(values)} and {len(next_values)}")
        self.values, self.next_values = values, next_values

    def __len__(self) -> int:
        return self.size

    def sample(self, n: int) -> dict[str, torch.Tensor]:
        idx = self.rng.integers(0, self.size, size=n)
        keys = BATCH_KEYS + ((VALUES, NEXT_VALUES) if self.values is not None else ())
        return _to_torch({k: getattr(self, k)[idx] for k in keys})


def sample_symmetric(online, offline, batch_size: int, num_slices: int = 1) -> dict[str, torch.Tensor]:
    """A batch of batch_size * num_slices rows in which EVERY batch_size slice is half offline,
    half online (rlpd.md's symmetric sampling): the two halves are interleaved row by row
    (offline rows even, online rows odd), so any even-length contiguous slice is 50/50."""
    if batch_size % 2:
        raise ValueError(f"symmetric sampling needs an even batch_size, got {batch_size}")
    half = batch_size // 2 * num_slices
    off, on = offline.sample(half), online.sample(half)
    if off.keys() != on.keys():
        raise ValueError(f"offline and online batches have different columns: {sorted(off)} vs {sorted(on)}")
    return {k: torch.stack([off[k], on[k]], dim=1).reshape(2 * half, *off[k].shape[1:]) for k in off}
