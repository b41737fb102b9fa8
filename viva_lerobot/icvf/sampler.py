"""The ICVF training-tuple sampler (Ghosh et al. 2023; as the reference code `icvf_release` samples).

Works on frame indices only: trajectories are concatenated into one index space with
`dones[i] = True` at the last frame of every episode; fetching the observations of the drawn
indices is the data index's job. Every draw is vectorised over the batch.

- i: uniform over all indices except the final one (or, with several datasets and `weights`,
  a dataset is drawn by weight and then a frame uniformly inside it).
- s' = i + 1, except at the last frame of an episode, where s' = s: the next frame belongs to
  another episode, so the episode end is treated as absorbing.
- sample_goal(i): a trajectory goal uniform in [i, end] (end = first done at or after i), a
  random goal (uniform over the data; by weight when datasets are mixed) or the current
  state i, with probabilities p_trajgoal / p_randomgoal / p_currgoal. With `traj_goal=geometric`
  (OGBench's `value_geom_sample`, not the reference's) the trajectory goal is i + G value steps,
  G ~ Geometric(p = 1 - discount) on 1, 2, ..., clipped at the episode's end: near goals are likelier,
  in proportion to how much the discount weighs them.
- intent z = sample_goal(i) (never a random goal with intent_sametraj: its share goes to the
  trajectory goals); outcome s+ = z with probability p_samegoal, else an independent sample.
- success = (i == goal index); reward = success * scale + shift; mask = 1 - success.

`frame_stride` k > 1 (not in the reference; off by default) makes one value step k frames:
s' = min(i + k, end) and trajectory goals uniform on i, i + k, ... <= end, so every trajectory
goal is reached exactly by the k-frame chain from i. For high-rate data (PointMaze records at
100 Hz: crossing the Large maze takes ~500 frames) it lets the discount's horizon, 1 / (1 - gamma)
value steps, span the maze without the slower propagation of a discount close to 1.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from viva_lerobot.errors import VivaError
from viva_lerobot.icvf.config import ICVFConfig


@dataclass
class ICVFIndices:
    """One batch of ICVF tuples as frame indices (B,) plus rewards and masks (float32, (B,))."""

    obs: np.ndarray
    next_obs: np.ndarray
    outcome: np.ndarray  # s+
    intent: np.ndarray  # z
    reward_outcome: np.ndarray  # r(s, s+)
    mask_outcome: np.ndarray
    reward_intent: np.ndarray  # r(s, z)
    mask_intent: np.ndarray


class ICVFSampler:
    def __init__(self, dones: np.ndarray, cfg: ICVFConfig, segments: np.ndarray | None = None,
                 weights: Sequence[float] | None = None):
        """dones: (N,) bool, True at the last frame of every episode (and at index N - 1).
        segments: (N,) dataset id of every frame (contiguous, sorted); weights: one per dataset."""
        dones = np.asarray(dones).astype(bool)
        if dones.ndim != 1 or len(dones) < 2:
            raise VivaError(f"the sampler needs a 1-D dones array with at least 2 frames, got shape {dones.shape}")
        if not dones[-1]:
            raise VivaError("dones[-1] must be True: the last frame of the data must end an episode")
        self.cfg = cfg
        self.num_frames = n = len(dones)
        self.dones = dones
        done_idx = np.flatnonzero(dones)
        # end[i]: the first index >= i with a done, i.e. the last frame of i's episode.
        self.episode_end = done_idx[np.searchsorted(done_idx, np.arange(n))]
        self.stride = k = int(cfg.frame_stride)
        if k < 1:
            raise VivaError(f"icvf.frame_stride must be >= 1, got {cfg.frame_stride}")
        # s' = i + k inside an episode (clamped to its last frame), s' = s at its last frame.
        self.next_index = np.minimum(np.arange(n) + k, self.episode_end)

        self.seg_start = self.seg_len = self.seg_p = None
        if weights is not None:
            if segments is None:
                raise VivaError("dataset weights need the dataset id of every frame (segments)")
            self._set_segments(np.asarray(segments), np.asarray(weights, dtype=np.float64))

    def _set_segments(self, segments: np.ndarray, weights: np.ndarray) -> None:
        if segments.shape != (self.num_frames,):
            raise VivaError(f"segments must have shape ({self.num_frames},), got {segments.shape}")
        if np.any(np.diff(segments) < 0):
            raise VivaError("frames of each dataset must be contiguous and in dataset order")
        num = int(segments.max()) + 1
        if len(weights) != num:
            raise VivaError(f"got {len(weights)} dataset weights for {num} datasets")
        if np.any(weights < 0) or weights.sum() <= 0:
            raise VivaError(f"dataset weights must be non-negative with a positive sum, got {weights.tolist()}")
        counts = np.bincount(segments, minlength=num)
        if np.any((counts == 0) & (weights > 0)):
            raise VivaError(f"a dataset with positive weight has no frames (frame counts {counts.tolist()})")
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        ends = starts + counts - 1
        if not np.all(self.dones[ends[counts > 0]]):
            raise VivaError("every dataset must end with a done")
        self.seg_start, self.seg_len, self.seg_p = starts, counts, weights / weights.sum()

    # --- draws ------------------------------------------------------------------------------

    def _uniform_frames(self, size: int, rng: np.random.Generator, exclude_last: bool) -> np.ndarray:
        """Frames uniform over the data (or by dataset weight); optionally never index N - 1."""
        if self.seg_p is None:
            return rng.integers(0, self.num_frames - (1 if exclude_last else 0), size=size)
        seg = rng.choice(len(self.seg_p), size=size, p=self.seg_p)
        length = self.seg_len[seg]
        if exclude_last:  # only the dataset holding the final frame loses one frame
            length = length - (self.seg_start[seg] + length == self.num_frames)
        return self.seg_start[seg] + (rng.random(size) * length).astype(np.int64)

    def sample_goals(self, i: np.ndarray, rng: np.random.Generator, p_trajgoal: float, p_randomgoal: float,
                     p_currgoal: float) -> np.ndarray:
        """sample_goal(i) for every row: trajectory / random / current goal by the given mixture."""
        size = len(i)
        end = self.episode_end[i]
        k = self.stride  # on the chain i, i + k, ... <= end (k = 1: every frame in [i, end])
        steps_left = (end - i) // k
        if self.cfg.traj_goal == "geometric":
            traj = i + k * np.minimum(rng.geometric(1.0 - self.cfg.discount, size), steps_left)
        else:
            traj = i + k * (rng.random(size) * (steps_left + 1)).astype(np.int64)
        random = self._uniform_frames(size, rng, exclude_last=False)
        u = rng.random(size)
        return np.where(u < p_trajgoal, traj, np.where(u < p_trajgoal + p_randomgoal, random, i))

    def sample(self, batch_size: int, rng: np.random.Generator) -> ICVFIndices:
        c = self.cfg
        i = self._uniform_frames(batch_size, rng, exclude_last=True)
        if c.intent_sametraj:
            intent = self.sample_goals(i, rng, c.p_trajgoal + c.p_randomgoal, 0.0, c.p_currgoal)
        else:
            intent = self.sample_goals(i, rng, c.p_trajgoal, c.p_randomgoal, c.p_currgoal)
        other = self.sample_goals(i, rng, c.p_trajgoal, c.p_randomgoal, c.p_currgoal)
        outcome = np.where(rng.random(batch_size) < c.p_samegoal, intent, other)

        success_outcome = (i == outcome).astype(np.float32)  # success is on the current state
        success_intent = (i == intent).astype(np.float32)
        return ICVFIndices(
            obs=i,
            next_obs=self.next_index[i],
            outcome=outcome,
            intent=intent,
            reward_outcome=success_outcome * np.float32(c.reward_scale) + np.float32(c.reward_shift),
            mask_outcome=1.0 - success_outcome,
            reward_intent=success_intent * np.float32(c.reward_scale) + np.float32(c.reward_shift),
            mask_intent=1.0 - success_intent,
        )
