"""Success labels of a LeRobot dataset, read one way by every command (viva-progress's task goal, the report
card's labels, `--goal.at_success`).

A step succeeded where `next.success` is set (this toolkit's converters, gym-hil) or, in a dataset without that
flag, where `next.reward` > 0 (what LeRobot's `gym_manipulator` records for its sparse tasks; `lerobot-record`
writes neither, so its episodes need `--success_episodes`). Both are per step: the flag at frame i belongs to
the step from frame i to i + 1, so the observation the successful step reached is frame i + 1, or frame i itself
where i is the episode's last (a LeRobot dataset keeps no frame after it).
"""

from __future__ import annotations

import numpy as np

from viva_lerobot import features as F
from viva_lerobot.errors import VivaError

LABEL_KEYS = (F.SUCCESS, F.REWARD)  # in order of preference


def label_key(features) -> str | None:
    """The feature that labels success in a dataset with these features, None when it has neither."""
    return next((k for k in LABEL_KEYS if k in features), None)


def describe(key: str | None) -> str:
    return {F.SUCCESS: f"{F.SUCCESS} set", F.REWARD: f"{F.REWARD} > 0"}.get(key, "no success label")


def success_steps(index, key: str | None = None) -> tuple[np.ndarray, str] | tuple[None, None]:
    """(per frame: the step from it succeeded, the label's name) of an EpisodeIndex holding `key` (default: the
    first of LABEL_KEYS it holds); (None, None) when it holds neither."""
    key = key or label_key(index.keys)
    if key is None:
        return None, None
    x = np.asarray(index.get(key, np.arange(index.num_frames))).reshape(index.num_frames, -1)
    if not np.all(np.isfinite(x.astype(np.float64))):
        raise VivaError(f"{key}: holds NaN or inf; success labels must be finite")
    return (x > 0).any(axis=1), describe(key)


def episode_successes(index, key: str | None = None) -> tuple[np.ndarray, str] | tuple[None, None]:
    """(per episode: it succeeded at some step, the label's name), or (None, None) without labels."""
    steps, name = success_steps(index, key)
    if steps is None:
        return None, None
    return np.array([steps[s:t].any() for s, t in zip(index.ep_start, index.ep_end)]), name


def success_frame(index, episode: int, key: str | None = None) -> int:
    """The global frame the first successful step of `episode` reached (episode -1: of the first episode that
    succeeded); one line naming what is missing otherwise."""
    steps, name = success_steps(index, key)
    if steps is None:
        raise VivaError(f"no success label to find a success frame ({' or '.join(LABEL_KEYS)}); give the goal frame "
                        "itself (--goal.frame) or the successful episodes (--success_episodes)")
    if episode == -1:
        ok = [e for e, (s, t) in enumerate(zip(index.ep_start, index.ep_end)) if steps[s:t].any()]
        if not ok:
            raise VivaError(f"no episode succeeds ({name} at no step)")
        episode = ok[0]
    if not 0 <= episode < index.num_episodes:
        raise VivaError(f"episode {episode}: the dataset has episodes 0..{index.num_episodes - 1}")
    s, t = int(index.ep_start[episode]), int(index.ep_end[episode])
    hits = np.flatnonzero(steps[s:t])
    if len(hits) == 0:
        raise VivaError(f"episode {episode} never succeeds ({name} at no step)")
    return min(s + int(hits[0]) + 1, t - 1)


def success_goal(root, repo_id: str | None, episode: int) -> tuple[int, int]:
    """(episode, frame inside it) of the frame the first successful step of `episode` (-1: of the first episode
    that succeeds) of the dataset at `root` reached: `--goal.at_success` for a command that hands a goal on as
    an episode and a frame (the report card's reward model)."""
    from viva_lerobot.data.index import EpisodeIndex
    from viva_lerobot.data.local import open_local_metadata

    key = label_key(open_local_metadata(root, repo_id).features)
    index = EpisodeIndex([root], repo_ids=[repo_id] if repo_id else None, keys=[key] if key else [], progress=False)
    try:
        row = success_frame(index, episode, key)
    except VivaError as e:
        raise VivaError(f"--goal.at_success=true: {root}: {e}") from None
    e = int(np.searchsorted(index.ep_end, row, side="right"))
    return e, row - int(index.ep_start[e])
