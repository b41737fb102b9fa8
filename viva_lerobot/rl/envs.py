"""The online tasks of `viva-rl`, chosen by config (`--env.type=maze|gym|roboverse|franka_kitchen`).

Every task is a registered `EnvConfig` with one small job each (style.md: a registered config, not a
branch in the runner):
- `make()`: a gymnasium env whose observations are dicts with `state` (float32 vector) and/or
  `image` (uint8 H x W x 3), and whose `info["success"]` says whether the task is solved;
- `policy_obs`: what the agent reads (`state` or `image`; the value reads what it was trained on);
- `metric`: what the tables report (`success` for goal-reaching tasks that end at the goal,
  `return` for tasks scored by the summed reward over a fixed horizon, as COG and Franka are);
- `prior_transitions(...)`: the reward and terminal of each prior-data transition for this task.

Mazes: start and goal are the paper's (D4RL's reset and goal cells, `mazes.D4RL_RESET_CELL`;
configurable), sparse reward (1 within 0.45 of the goal), the episode ends at success (a true
terminal) or at the time limit (a truncation, which must not zero the bootstrap mask).
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field

import draccus
import gymnasium as gym
import numpy as np

from viva_lerobot import features as F
from viva_lerobot.errors import VivaError
from viva_lerobot.mazes import SUCCESS_RADIUS, MazeGrid, env_id, forget_maze_xml, make_maze_env, maze_state

OBS_KINDS = ("state", "image")
DATASET_KEY = {"state": F.OBS_STATE, "image": F.OBS_IMAGE}  # env observation key -> dataset feature
METRICS = ("success", "return")


def dataset_key(env_key: str) -> str:
    """The dataset feature that holds an env observation key: state and image as above, any other
    key `k` as `observation.k` (e.g. `object_position` -> `observation.object_position`)."""
    return DATASET_KEY.get(env_key, f"observation.{env_key}")


def obs_kind_of(dataset_key: str) -> str:
    """'state' or 'image' for a dataset feature key a value reads."""
    return "state" if dataset_key == F.OBS_STATE else "image"


@dataclass
class EnvConfig(draccus.ChoiceRegistry, abc.ABC):
    episode_length: int = 300
    policy_obs: str = "state"  # what the agent reads: state | image
    # With policy_obs=state: the env observation keys whose concatenation the agent reads (None: [state]).
    state_keys: list[str] | None = None

    @classmethod
    def default_choice_name(cls) -> str:
        return "maze"  # recipes written before other tasks existed name no type

    @property
    def type(self) -> str:
        return self.get_choice_name(self.__class__)

    @property
    def metric(self) -> str:
        return "success"

    def policy_keys(self) -> list[str]:
        """The env observation keys the agent reads (concatenated when several)."""
        if self.policy_obs == "image":
            return ["image"]
        return list(self.state_keys or ["state"])

    def check(self) -> None:
        if self.policy_obs not in OBS_KINDS:
            raise VivaError(f"--env.policy_obs must be one of {OBS_KINDS}, got {self.policy_obs!r}")
        if self.episode_length < 1:
            raise VivaError(f"--env.episode_length must be positive, got {self.episode_length}")

    @abc.abstractmethod
    def make(self) -> gym.Env:
        """A gymnasium env with dict observations (`state` / `image`) and `info["success"]`."""

    def prior_transitions(self, next_states: np.ndarray | None, dataset_rewards: np.ndarray | None,
                          dataset_success: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """(rewards, terminals) of prior transitions for this task; default: the dataset's own reward
        and success flag (zeros where the dataset has none)."""
        n = len(next(x for x in (next_states, dataset_rewards, dataset_success) if x is not None))
        rewards = np.zeros(n, np.float32) if dataset_rewards is None else dataset_rewards.reshape(-1).astype(np.float32)
        terminals = np.zeros(n, bool) if dataset_success is None else dataset_success.reshape(-1).astype(bool)
        return rewards, terminals & self.terminates_at_success

    @property
    def terminates_at_success(self) -> bool:
        return True


# ----------------------------------------------------------------------------- mazes
@EnvConfig.register_subclass("maze")
@dataclass
class MazeEnvConfig(EnvConfig):
    robot: str = "point"  # "point" (PointMaze) or "ant" (AntMaze)
    maze: str = "large"
    start_cell: list[int] | None = None  # (row, col); default: the paper's (D4RL's reset cell (1, 1))
    goal_cell: list[int] | None = None  # default: the paper's (mazes.D4RL_GOAL_CELL)

    def grid(self) -> MazeGrid:
        return MazeGrid.from_name(self.maze, self.robot)

    def cells(self) -> tuple[np.ndarray, np.ndarray]:
        g = self.grid()
        start = np.asarray(self.start_cell) if self.start_cell is not None else g.eval_start_cell
        goal = np.asarray(self.goal_cell) if self.goal_cell is not None else g.eval_goal_cell
        return start, goal

    def goal_xy(self) -> np.ndarray:
        return self.grid().cell_to_xy(self.cells()[1])

    def check(self) -> None:
        super().check()
        if self.policy_obs != "state":
            raise VivaError("maze tasks have state observations only (--env.policy_obs=state)")

    def make(self) -> gym.Env:
        return DictObs(FlatMazeEnv(self))

    def prior_transitions(self, next_states, dataset_rewards, dataset_success):
        """Relabelled for the online task: 1 and terminal where s' is within the success radius of
        the task's goal, so the offline and online halves of a batch speak about the same goal."""
        success = np.linalg.norm(next_states[:, :2] - np.asarray(self.goal_xy(), np.float32), axis=1) <= SUCCESS_RADIUS
        return success.astype(np.float32), success


class FlatMazeEnv(gym.Wrapper):
    """A maze env with flat float32 states (mazes.maze_state) and a fixed start and goal."""

    def __init__(self, cfg: MazeEnvConfig):
        kwargs = {"continuing_task": False, "reset_target": False, "max_episode_steps": cfg.episode_length}
        if cfg.robot == "ant":
            kwargs["include_cfrc_ext_in_observation"] = False  # 27-dim observation, as in D4RL
        super().__init__(make_maze_env(env_id(cfg.maze, cfg.robot), **kwargs))
        self.cfg = cfg
        self.start_cell, self.goal_cell = cfg.cells()
        obs_dim = maze_state(self.env.observation_space.sample(), cfg.robot).shape[0]
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options={"reset_cell": self.start_cell, "goal_cell": self.goal_cell})
        return maze_state(obs, self.cfg.robot), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        info = dict(info, success=bool(info.get("success", terminated)))
        return maze_state(obs, self.cfg.robot), float(reward), bool(terminated), bool(truncated), info


class DictObs(gym.ObservationWrapper):
    """Flat observations as {"state": ...}: the form every task gives the runner."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.observation_space = gym.spaces.Dict({"state": env.observation_space})

    def observation(self, observation):
        return {"state": np.asarray(observation, np.float32)}


# ----------------------------------------------------------------------------- any gymnasium task
@EnvConfig.register_subclass("gym")
@dataclass
class GymEnvConfig(EnvConfig):
    """Any registered gymnasium env whose observations are dicts with `state` and/or `image`."""

    id: str = "viva/PixelReach-v0"
    kwargs: dict = field(default_factory=dict)
    success_key: str = "success"  # the info flag of a solved task
    score: str = "success"  # what the tables report: success | return
    import_module: str | None = None  # a module to import first (it registers the env id)

    @property
    def metric(self) -> str:
        return self.score

    def check(self) -> None:
        super().check()
        if self.score not in METRICS:
            raise VivaError(f"--env.score must be one of {METRICS}, got {self.score!r}")

    def make(self) -> gym.Env:
        import importlib

        import viva_lerobot.envs  # noqa: F401  (registers the toolkit's own env ids)

        if self.import_module:
            importlib.import_module(self.import_module)
        try:
            env = gym.make(self.id, max_episode_steps=self.episode_length, **self.kwargs)
        except gym.error.Error as e:
            raise VivaError(f"--env.id={self.id}: {e}") from e
        forget_maze_xml(env)  # a gymnasium-robotics maze given by its id
        env = SuccessFlag(env, self.success_key)
        space = env.observation_space
        if not isinstance(space, gym.spaces.Dict) or self.policy_obs not in space.spaces:
            raise VivaError(f"--env.id={self.id}: observations must be a dict with {self.policy_obs!r} "
                            f"(--env.policy_obs), got {space}")
        return env


class SuccessFlag(gym.Wrapper):
    """info["success"] from the env's own flag (`success_key`)."""

    def __init__(self, env: gym.Env, key: str):
        super().__init__(env)
        self.key = key

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, dict(info, success=bool(info.get(self.key, False)))


@EnvConfig.register_subclass("roboverse")
@dataclass
class RoboverseEnvConfig(GymEnvConfig):
    """COG pick-and-place (and the drawer tasks) in the toolkit's RoboVerse port (`viva_lerobot.envs.roboverse`).

    Scored by return over a fixed 40-step horizon (the ViVa paper's); the episode does not end at success.
    The prior data carry no task reward (the paper: none of the prior datasets has it), so prior
    transitions get reward 0 and no terminal."""

    id: str = "viva/Widow250PickTray-v0"
    episode_length: int = 40
    # A state policy needs to know where the object is: the arm's state and the object's position.
    state_keys: list[str] | None = field(default_factory=lambda: ["state", "object_position"])
    success_key: str = "place_success"
    score: str = "return"
    import_module: str | None = "viva_lerobot.envs.roboverse"
    prior_reward: str = "zero"  # zero (the paper) | dataset (the dataset's own next.reward)

    @property
    def terminates_at_success(self) -> bool:
        return False

    def prior_transitions(self, next_states, dataset_rewards, dataset_success):
        if self.prior_reward == "zero":
            n = len(next(x for x in (next_states, dataset_rewards, dataset_success) if x is not None))
            return np.zeros(n, np.float32), np.zeros(n, bool)
        return super().prior_transitions(next_states, dataset_rewards, dataset_success)


@EnvConfig.register_subclass("franka_kitchen")
@dataclass
class FrankaKitchenEnvConfig(EnvConfig):
    """Franka Kitchen hinge / slide cabinet (`viva_lerobot.envs.kitchen.KitchenCabinetEnv`): 50 steps,
    reward 1 at every step the cabinet is open, scored by return (the ViVa paper's horizon: 50); the episode
    does not end at success. Images from the kitchen package's fast CPU renderer, the same that made
    the failure datasets (`--source.type=franka_kitchen`): keep `image_size` equal to the data's."""

    task: str = "hinge"  # hinge | slide
    episode_length: int = 50
    image_size: int = 64  # the CPU data recipes' size (the method: 128)

    @property
    def metric(self) -> str:
        return "return"

    @property
    def terminates_at_success(self) -> bool:
        return False

    def make(self) -> gym.Env:
        from viva_lerobot.envs.kitchen import KitchenCabinetEnv

        return KitchenCabinetEnv(self.task, image_size=self.image_size, horizon=self.episode_length,
                                 terminate_on_success=False)
