"""Cheap in-training diagnostics of the value, logged every `--eval.every` steps: the rank correlation of
V(s_t, g) with t along episodes, and on maze data the value against the true distance."""

from __future__ import annotations

import numpy as np

from viva_lerobot.features import OBS_STATE
from viva_lerobot.icvf.data import FrameIndex
from viva_lerobot.icvf.model import ICVFValue


def episode_value_spearman(model: ICVFValue, index: FrameIndex, obs_key: str, num_episodes: int, seed: int,
                           max_frames: int = 128) -> float:
    """Mean over episodes of the rank correlation of V(s_t, g) with t, g the episode's last frame
    (V should rise toward the goal). Same episodes every call (fixed seed)."""
    from scipy.stats import spearmanr

    ends = np.flatnonzero(index.dones)
    starts = np.concatenate([[0], ends[:-1] + 1])
    long_enough = np.flatnonzero(ends - starts >= 3)
    if len(long_enough) == 0:
        return float("nan")
    rng = np.random.default_rng(seed)
    chosen = rng.choice(long_enough, size=min(num_episodes, len(long_enough)), replace=False)
    rhos = []
    for e in chosen:
        t = np.unique(np.linspace(starts[e], ends[e], min(max_frames, ends[e] - starts[e] + 1)).astype(np.int64))
        s = index.get(obs_key, t)
        g = index.get(obs_key, np.array([ends[e]]))
        v = model.value(s, g).float().cpu().numpy()
        rhos.append(spearmanr(v, t).statistic)
    return float(np.nanmean(rhos))


def maze_spearman(model: ICVFValue, index: FrameIndex, obs_key: str, num_pairs: int, seed: int) -> dict:
    """On maze state data (meta/viva.json names the maze): Spearman of V(s, g) with minus the true
    distance over random pairs, whole maze and removed region (`diagnostics.maze_value_metrics`,
    the figures viva-eval-value reports), as eval_spearman_all / eval_spearman_removed. Else {}."""
    from viva_lerobot import diagnostics as D

    metas = getattr(index, "metas", None)
    if not num_pairs or not metas or obs_key != OBS_STATE:
        return {}
    extra = metas[0].get("extra", {})
    frame = D.MazeFrame.from_meta(extra)
    if frame is None:
        return {}
    states = index.get(obs_key, np.arange(index.num_frames))
    m = D.maze_value_metrics(lambda s, g: model.value(s, g).float().cpu().numpy(), states, frame,
                             extra.get("corruption"), num_pairs, seed)
    return {f"eval_{k}": m[k] for k in ("spearman_all", "spearman_removed", "greedy_eval_goal", "greedy_random_goals")
            if m.get(k) is not None}
