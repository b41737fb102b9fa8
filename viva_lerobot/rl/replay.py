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
# is frozen, so this gives the same rewards as computing it on every batch (the method's own code
# computes it per batch in antmaze and stores it at the env step in COG) at the cost of one forward
# pass per env step.
VALUES, NEXT_VALUES = "values", "next_values"
ACTION_CLIP = 1.0 - 1e-5  # RLPD's code (antmaze): prior-data actions are clipped to +-(1 - 1e-5)


def _to_torch(arrays: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
    return {k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in arrays.items()}


class ReplayBuffer:
    """A preallocated ring buffer of online transitions.

    States are float32 rows. Images (obs_shape (H, W, 3)) are uint8 and stored once per frame: a
    transition keeps the indices of its observation's and its successor's frames, and the next
    transition of the same episode reuses its predecessor's successor frame, so an episode of T steps
    stores T + 1 frames instead of 2T. The frame ring holds 2 * capacity + 1 frames, so a frame is
    never overwritten while a live transition refers to it (each transition adds at most two).
    """

    def __init__(self, obs_shape: int | tuple[int, ...], action_dim: int, capacity: int, seed: int = 0,
                 with_values: bool = False):
        shape = (obs_shape,) if isinstance(obs_shape, int) else tuple(obs_shape)
        self.capacity = capacity
        self.with_values = with_values
        self.is_image = len(shape) == 3
        self.values = np.zeros(capacity if with_values else 0, np.float32)
        self.next_values = np.zeros(capacity if with_values else 0, np.float32)
        if self.is_image:
            self.frames = np.zeros((2 * capacity + 1, *shape), np.uint8)
            self.obs_index = np.zeros(capacity, np.int64)
            self.next_index = np.zeros(capacity, np.int64)
            self.frames_written = 0  # frames ever written (the ring position is this mod len(frames))
            self._last_next: tuple[object, int] | None = None  # (the successor object, its frame index)
        else:
            self.observations = np.zeros((capacity, *shape), np.float32)
            self.next_observations = np.zeros((capacity, *shape), np.float32)
        self.actions = np.zeros((capacity, action_dim), np.float32)
        self.rewards = np.zeros(capacity, np.float32)
        self.masks = np.zeros(capacity, np.float32)
        self.size = 0
        self._next = 0
        self.rng = np.random.default_rng(seed)

    def __len__(self) -> int:
        return self.size

    @property
    def arrays(self) -> tuple[str, ...]:
        """The names of the per-transition columns (what a checkpoint must save, with `frames`)."""
        obs = ("obs_index", "next_index") if self.is_image else (OBSERVATIONS, NEXT_OBSERVATIONS)
        return obs + (ACTIONS, REWARDS, MASKS) + ((VALUES, NEXT_VALUES) if self.with_values else ())

    def _store_frame(self, frame) -> int:
        i = self.frames_written % len(self.frames)
        self.frames[i] = frame
        self.frames_written += 1
        return i

    def insert(self, obs, action, reward: float, next_obs, terminated: bool, value: float | None = None,
               next_value: float | None = None) -> None:
        """Store one env step. Pass gymnasium's `terminated`, never `truncated`: a time limit is
        not the end of the task, so the target still bootstraps through it (mask 1)."""
        i = self._next
        if self.with_values:
            if value is None or next_value is None:
                raise ValueError("this buffer stores values: pass value and next_value")
            self.values[i], self.next_values[i] = value, next_value
        if self.is_image:
            if self._last_next is not None and self._last_next[0] is obs:  # the episode goes on: share the frame
                self.obs_index[i] = self._last_next[1]
            else:
                self.obs_index[i] = self._store_frame(obs)
            self.next_index[i] = self._store_frame(next_obs)
            self._last_next = (next_obs, int(self.next_index[i]))
        else:
            self.observations[i] = obs
            self.next_observations[i] = next_obs
        self.actions[i] = action
        self.rewards[i] = reward
        self.masks[i] = 0.0 if terminated else 1.0  # online mask: 0 only on a true terminal
        self._next = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, n: int) -> dict[str, torch.Tensor]:
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        idx = self.rng.integers(0, self.size, size=n)
        cols = {k: getattr(self, k)[idx] for k in self.arrays if k not in ("obs_index", "next_index")}
        if self.is_image:
            cols[OBSERVATIONS] = self.frames[self.obs_index[idx]]
            cols[NEXT_OBSERVATIONS] = self.frames[self.next_index[idx]]
        return _to_torch(cols)

    # --- checkpoints ---
    def state_arrays(self) -> dict[str, np.ndarray]:
        out = {k: getattr(self, k)[:self.size] for k in self.arrays}
        out |= {"size": np.asarray(self.size), "next": np.asarray(self._next)}
        if self.is_image:
            out |= {"frames": self.frames[:min(self.frames_written, len(self.frames))],
                    "frames_written": np.asarray(self.frames_written)}
        return out

    def load_state_arrays(self, z) -> None:
        self.size, self._next = int(z["size"]), int(z["next"])
        for k in self.arrays:
            getattr(self, k)[:self.size] = z[k]
        if self.is_image:
            frames = z["frames"]
            self.frames[:len(frames)] = frames
            self.frames_written = int(z["frames_written"])
            self._last_next = None  # a resumed run restarts its episode


class OfflineData:
    """The prior data as transitions; masks are 1 - terminals.

    Observations are float rows (`observations`, `next_observations`), or uint8 frames referred to by
    index (`OfflineData.from_frames`: the frame cache of the dataset, memory-mapped, is not copied)."""

    def __init__(self, observations, actions, rewards, next_observations, terminals,
                 action_clip: float | None = ACTION_CLIP, seed: int = 0):
        self.frames = None
        self.observations = np.asarray(observations, np.float32)
        self.next_observations = np.asarray(next_observations, np.float32)
        self._init(actions, rewards, terminals, action_clip, seed, len(self.observations))
        if len(self.next_observations) != self.size:
            raise ValueError("offline arrays must all have the same number of transitions")

    @classmethod
    def from_frames(cls, frames, obs_index, next_index, actions, rewards, terminals,
                    action_clip: float | None = ACTION_CLIP, seed: int = 0) -> OfflineData:
        """Image prior data: transition i is (frames[obs_index[i]], frames[next_index[i]])."""
        self = cls.__new__(cls)
        self.frames = frames
        self.obs_index = np.asarray(obs_index, np.int64)
        self.next_index = np.asarray(next_index, np.int64)
        self.observations = self.next_observations = None
        self._init(actions, rewards, terminals, action_clip, seed, len(self.obs_index))
        if len(self.next_index) != self.size:
            raise ValueError("offline arrays must all have the same number of transitions")
        return self

    def _init(self, actions, rewards, terminals, action_clip, seed, n) -> None:
        self.actions = np.asarray(actions, np.float32)
        if action_clip is not None:  # as RLPD's code: into the open interval of the tanh-squashed policy
            self.actions = np.clip(self.actions, -action_clip, action_clip)
        self.rewards = np.asarray(rewards, np.float32).reshape(-1)
        self.masks = 1.0 - np.asarray(terminals, np.float32).reshape(-1)  # offline mask: 1 - terminal
        if not (len(self.actions) == len(self.rewards) == len(self.masks) == n):
            raise ValueError("offline arrays must all have the same number of transitions")
        self.size = n
        self.rng = np.random.default_rng(seed)
        self.values = self.next_values = None

    @property
    def is_image(self) -> bool:
        return self.frames is not None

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
        keys = (ACTIONS, REWARDS, MASKS) + ((VALUES, NEXT_VALUES) if self.values is not None else ())
        cols = {k: getattr(self, k)[idx] for k in keys}
        if self.is_image:
            order = np.argsort(self.obs_index[idx])  # memory-mapped frames: read in file order
            cols[OBSERVATIONS] = _gather(self.frames, self.obs_index[idx], order)
            cols[NEXT_OBSERVATIONS] = _gather(self.frames, self.next_index[idx], order)
        else:
            cols[OBSERVATIONS] = self.observations[idx]
            cols[NEXT_OBSERVATIONS] = self.next_observations[idx]
        return _to_torch(cols)


def _gather(frames, rows: np.ndarray, order: np.ndarray) -> np.ndarray:
    out = np.empty((len(rows), *frames.shape[1:]), np.uint8)
    out[order] = frames[rows[order]]
    return out


def sample_symmetric(online, offline, batch_size: int, num_slices: int = 1) -> dict[str, torch.Tensor]:
    """A batch of batch_size * num_slices rows in which EVERY batch_size slice is half offline,
    half online (RLPD's symmetric sampling, Ball et al. 2023): the two halves are interleaved row by row
    (offline rows even, online rows odd), so any even-length contiguous slice is 50/50."""
    if batch_size % 2:
        raise ValueError(f"symmetric sampling needs an even batch_size, got {batch_size}")
    half = batch_size // 2 * num_slices
    off, on = offline.sample(half), online.sample(half)
    if off.keys() != on.keys():
        raise ValueError(f"offline and online batches have different columns: {sorted(off)} vs {sorted(on)}")
    return {k: torch.stack([off[k], on[k]], dim=1).reshape(2 * half, *off[k].shape[1:]) for k in off}
