"""The online environments: gymnasium-robotics mazes with the paper's fixed evaluation task.

Start and goal are the paper's (D4RL's reset and goal cells, `mazes.D4RL_RESET_CELL`;
configurable), sparse reward (1 within 0.45 of the goal), the episode ends at success (a true
terminal) or at the time limit (a truncation, which must not zero the bootstrap mask).
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from viva_lerobot.mazes import MazeGrid, env_id, maze_state


@dataclass
class MazeEnvConfig:
    robot: str = "point"  # "point" (PointMaze) or "ant" (AntMaze)
    maze: str = "large"
    episode_length: int = 300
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


class FlatMazeEnv(gym.Wrapper):
    """A maze env with flat float32 states (mazes.maze_state) and a fixed start and goal."""

    def __init__(self, cfg: MazeEnvConfig):
        import gymnasium_robotics

        gym.register_envs(gymnasium_robotics)
        kwargs = {"continuing_task": False, "reset_target": False, "max_episode_steps": cfg.episode_length}
        if cfg.robot == "ant":
            kwargs["include_cfrc_ext_in_observation"] = False  # 27-dim observation, as in D4RL
        super().__init__(gym.make(env_id(cfg.maze, cfg.robot), **kwargs))
        self.cfg = cfg
        self.start_cell, self.goal_cell = cfg.cells()
        obs_dim = maze_state(self.env.observation_space.sample(), cfg.robot).shape[0]
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options={"reset_cell": self.start_cell, "goal_cell": self.goal_cell})
        return maze_state(obs, self.cfg.robot), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return maze_state(obs, self.cfg.robot), float(reward), bool(terminated), bool(truncated), info
