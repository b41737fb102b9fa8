"""Prior data for RL from a LeRobot dataset, relabelled for the online task.

Transitions (s_t, a_t, s_{t+1}) come from consecutive frames of one episode (the last frame of
each episode has no successor and is left out). Reward and terminal are those of the online
task: 1 and terminal where s_{t+1} is within the success radius of the task's goal, so the
offline and online halves of a batch speak about the same goal.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from viva_lerobot import features as F
from viva_lerobot.data.index import EpisodeIndex
from viva_lerobot.errors import VivaError
from viva_lerobot.mazes import SUCCESS_RADIUS
from viva_lerobot.rl.replay import OfflineData


def load_prior(root: Path | str, goal_xy: np.ndarray, action_clip: float = 1 - 1e-5, seed: int = 0,
               index: EpisodeIndex | None = None) -> tuple[OfflineData, EpisodeIndex]:
    index = index or EpisodeIndex([root], keys=[F.OBS_STATE, F.ACTION], progress=False)
    if F.ACTION not in index.keys:
        raise VivaError(f"{root}: prior data for RL needs actions ({F.ACTION})")
    for meta in index.metas:
        if meta.get("extra", {}).get("coordinates") == "d4rl":
            # The online env runs in gymnasium-robotics' frame (y flipped against D4RL's), and an
            # ant's body state has no exact mirror image, so the two halves of a batch would disagree.
            raise VivaError(f"{root}: prior data in D4RL's coordinate frame (converted from a D4RL hdf5 file); "
                            "online RL runs in gymnasium-robotics' frame: convert the Minari version of the "
                            "dataset instead (viva-convert --source.type=minari)")
    idx = np.flatnonzero(~index.dones)  # every frame with a successor in its episode
    obs = index.get(F.OBS_STATE, idx)
    nxt = index.get(F.OBS_STATE, idx + 1)
    success = np.linalg.norm(nxt[:, :2] - np.asarray(goal_xy, np.float32), axis=1) <= SUCCESS_RADIUS
    data = OfflineData(obs, index.get(F.ACTION, idx), success.astype(np.float32), nxt, success,
                       action_clip=action_clip, seed=seed)
    return data, index


def goal_state(states: np.ndarray, goal_xy: np.ndarray, seed: int = 0) -> np.ndarray:
    """The value's goal for state mazes: a dataset state with its xy replaced by the goal's (icvf.md).

    The state is the dataset's state closest to the goal, so its other dimensions are plausible
    for a robot near there (for the point mass: a typical velocity; for the ant: its body pose).
    """
    d = np.linalg.norm(states[:, :2] - np.asarray(goal_xy, np.float32), axis=1)
    g = np.array(states[int(np.argmin(d))], dtype=np.float32, copy=True)
    g[:2] = goal_xy
    return g
