"""Prior data for RL from a LeRobot dataset, relabelled for the online task, and the value's goal.

Transitions (s_t, a_t, s_{t+1}) come from consecutive frames of one episode (the last frame of
each episode has no successor and is left out). Reward and terminal are the online task's
(`EnvConfig.prior_transitions`): for mazes 1 and terminal where s_{t+1} is within the success
radius of the task's goal, so the offline and online halves of a batch speak about the same goal;
for COG none (the prior data carry no task reward). The agent's observations are states (float
rows) or images (uint8 frames of the dataset's frame cache, referred to by index, not copied).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from viva_lerobot import features as F
from viva_lerobot.data.index import EpisodeIndex
from viva_lerobot.errors import VivaError
from viva_lerobot.refs import DatasetRef
from viva_lerobot.rl.envs import EnvConfig, MazeEnvConfig, dataset_key
from viva_lerobot.rl.replay import ACTION_CLIP, OfflineData


def open_prior(root: Path | str, env: EnvConfig, repo_id: str | None = None) -> EpisodeIndex:
    index = EpisodeIndex([root], repo_ids=[repo_id] if repo_id else None, progress=False)
    if F.ACTION not in index.keys:
        raise VivaError(f"{root}: prior data for RL needs actions ({F.ACTION}); it has {sorted(index.keys)}")
    if isinstance(env, MazeEnvConfig):
        for meta in index.metas:
            if meta.get("extra", {}).get("coordinates") == "d4rl":
                # The online env runs in gymnasium-robotics' frame (y flipped against D4RL's), and an
                # ant's body state has no exact mirror image, so the two halves of a batch would disagree.
                raise VivaError(f"{root}: prior data in D4RL's coordinate frame (converted from a D4RL hdf5 file); "
                                "online RL runs in gymnasium-robotics' frame: convert the Minari version of the "
                                "dataset instead (viva-convert --source.type=minari)")
    return index


def transition_rows(index: EpisodeIndex) -> np.ndarray:
    """Every frame that has a successor in its episode: transition i goes from frame i to i + 1."""
    return np.flatnonzero(~index.dones)


def load_prior(root: Path | str, env: EnvConfig, policy_key: str | list[str] | None = None,
               action_clip: float = ACTION_CLIP, seed: int = 0,
               index: EpisodeIndex | None = None) -> tuple[OfflineData, EpisodeIndex]:
    """The prior transitions for `env`; the agent reads `policy_key` (default: the dataset features of
    the env's policy keys; several state features are concatenated in order)."""
    index = index or open_prior(root, env)
    keys = [policy_key] if isinstance(policy_key, str) else (policy_key or [dataset_key(k) for k in env.policy_keys()])
    missing = [k for k in keys if k not in index.keys]
    if missing:
        raise VivaError(f"{root}: the agent reads {keys} (--env.policy_obs={env.policy_obs}) but the dataset has "
                        f"no {missing}; it has {sorted(index.keys)}")
    idx = transition_rows(index)
    nxt = idx + 1
    next_states = index.get(F.OBS_STATE, nxt) if F.OBS_STATE in index.keys else None
    # next.reward and next.success at frame i belong to the step from frame i to i + 1.
    rewards = index.get(F.REWARD, idx) if F.REWARD in index.keys else None
    success = index.get(F.SUCCESS, idx) if F.SUCCESS in index.keys else None
    rewards, terminals = env.prior_transitions(next_states, rewards, success)
    actions = index.get(F.ACTION, idx)
    if len(keys) == 1 and F.is_image_key(keys[0]):
        data = OfflineData.from_frames(index.frames(keys[0]), idx, nxt, actions, rewards, terminals,
                                       action_clip=action_clip, seed=seed)
    else:
        def states(rows):
            return np.concatenate([index.get(k, rows).reshape(len(rows), -1) for k in keys], axis=1)

        data = OfflineData(states(idx), actions, rewards, states(nxt), terminals, action_clip=action_clip, seed=seed)
    return data, index


def goal_state(states: np.ndarray, goal_xy: np.ndarray, seed: int = 0) -> np.ndarray:
    """The value's goal for state mazes: a dataset state with its xy replaced by the goal's (the method's
    own code used the goal's xy followed by zeros, a state the value never saw in training).

    The state is the dataset's state closest to the goal, so its other dimensions are plausible
    for a robot near there (for the point mass: a typical velocity; for the ant: its body pose).
    """
    d = np.linalg.norm(states[:, :2] - np.asarray(goal_xy, np.float32), axis=1)
    g = np.array(states[int(np.argmin(d))], dtype=np.float32, copy=True)
    g[:2] = goal_xy
    return g


# ----------------------------------------------------------------------------- the goal of V(s, g)
@dataclass
class GoalConfig:
    """The goal observation g of V(s, g) (`--goal.*`). Mazes default to the task's goal cell (a dataset
    state with the goal's xy); image tasks need one of: a frame of a LeRobot dataset that neither the
    value nor the agent trains on (`dataset.root`, `episode`, `frame`), or an image file (`file`: png, jpg,
    or a .npy array)."""

    dataset: DatasetRef = field(default_factory=DatasetRef)  # the goal frame's dataset (`--goal.dataset.root`)
    episode: int = 0
    frame: int = -1  # negative: from the end of the episode
    # Instead of --goal.frame: the frame the episode's first successful step reached (next.success, else next.reward
    # > 0: viva_lerobot/data/labels.py); with --goal.episode=-1, of the first episode that succeeds.
    at_success: bool = False
    file: Path | None = None
    state: list[float] | None = None  # a goal state given as numbers

    def __post_init__(self):
        given = [flag for flag, on in (("--goal.dataset.root", self.dataset.is_set()), ("--goal.file", self.file is not None),
                                       ("--goal.state", self.state is not None)) if on]
        if len(given) > 1:  # one would be used and the others silently ignored
            raise VivaError(f"the goal is given {len(given)} ways ({', '.join(given)}); give one of them")

    def describe(self) -> str:
        if self.file is not None:
            return f"file {self.file}"
        if self.dataset.is_set():
            where = "the first successful episode" if self.episode == -1 else f"episode {self.episode}"
            return (f"dataset {self.dataset.root}, {where}, " +
                    ("the frame its first successful step reached" if self.at_success else f"frame {self.frame}"))
        if self.state is not None:
            return f"state {self.state}"
        return "default"

    def is_given(self) -> bool:
        """Whether any goal is given (a dataset frame, a file or a state)."""
        return self.dataset.is_set() or self.file is not None or self.state is not None


def goal_observation(goal: GoalConfig, value_key: str, shape: tuple[int, ...], *, trained_on: list[Path]) -> np.ndarray:
    """The goal observation for a value reading `value_key` of `shape`, from `goal` (see GoalConfig).

    `trained_on`: the datasets the value or the agent trains on; a goal frame from one of them is refused."""
    if goal.state is not None:
        g = np.asarray(goal.state, np.float32)
        if g.shape != tuple(shape):
            raise VivaError(f"--goal.state has shape {g.shape}, the value reads {tuple(shape)}")
        if not np.all(np.isfinite(g)):  # a NaN goal makes every reward NaN: the run would learn nothing
            raise VivaError(f"--goal.state holds NaN or inf ({goal.state}); give finite numbers")
        return g
    if goal.file is not None:
        return _goal_from_file(Path(goal.file), shape)
    if goal.dataset.is_set():
        if goal.dataset.root is None:
            raise VivaError(f"--goal.dataset.repo_id={goal.dataset.repo_id}: give the goal dataset's folder, "
                            "--goal.dataset.root=<LeRobot dataset>")
        root = Path(goal.dataset.root).expanduser().resolve()
        used = {Path(p).expanduser().resolve() for p in trained_on}
        if root in used:
            raise VivaError(f"--goal.dataset.root={goal.dataset.root}: that dataset is training data of the value or the agent; "
                            "take the goal frame from data kept out of training")
        from viva_lerobot.data import labels

        keys = [value_key]
        if goal.at_success:
            from viva_lerobot.data.local import open_local_metadata

            label = labels.label_key(open_local_metadata(root, goal.dataset.repo_id).features)
            keys += [label] if label else []
        index = EpisodeIndex([root], repo_ids=[goal.dataset.repo_id] if goal.dataset.repo_id else None,
                             keys=keys, progress=False)
        if goal.at_success:
            try:
                row = labels.success_frame(index, goal.episode)
            except VivaError as e:
                raise VivaError(f"--goal.at_success=true: {root}: {e}") from None
        else:
            if not 0 <= goal.episode < index.num_episodes:
                raise VivaError(f"--goal.episode={goal.episode}: {root} has {index.num_episodes} episodes")
            start, end = int(index.ep_start[goal.episode]), int(index.ep_end[goal.episode])
            frame = goal.frame if goal.frame >= 0 else end - start + goal.frame
            if not 0 <= frame < end - start:
                raise VivaError(f"--goal.frame={goal.frame}: episode {goal.episode} of {root} has {end - start} frames")
            row = start + frame
        g = np.asarray(index.get(value_key, np.array([row]))[0])
        if g.shape != tuple(shape):
            raise VivaError(f"goal frame from {root} has shape {g.shape}, the value reads {tuple(shape)}")
        return g
    raise VivaError("this task needs a goal observation for the value: --goal.dataset.root=<LeRobot dataset kept out of "
                    "training> --goal.episode=E --goal.frame=F, or --goal.file=<image>")


def _goal_from_file(path: Path, shape: tuple[int, ...]) -> np.ndarray:
    if not path.is_file():
        raise VivaError(f"{path}: goal file not found")
    if path.suffix.lower() == ".npy":
        try:
            g = np.load(path, allow_pickle=False)  # never unpickle a file we were handed
        except (ValueError, OSError) as e:
            raise VivaError(f"{path}: not a readable .npy array ({e})") from e
    else:
        import cv2

        bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if bgr is None:
            raise VivaError(f"{path}: not a readable image")
        g = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    if len(shape) == 3:
        g = np.asarray(g)
        if g.dtype != np.uint8:
            raise VivaError(f"{path}: a goal image must be uint8, got {g.dtype}")
    else:
        g = np.asarray(g, np.float32)
    if g.shape != tuple(shape):
        raise VivaError(f"{path}: goal has shape {g.shape}, the value reads {tuple(shape)} (no resizing is done)")
    if not np.all(np.isfinite(g)):
        raise VivaError(f"{path}: the goal holds NaN or inf")
    return g
