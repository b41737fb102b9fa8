"""`--source.type=pointmaze`: a D4RL-"diverse"-style dataset generated on gymnasium-robotics PointMaze.

No download: each episode starts in a random free cell with a random goal cell; a BFS
waypoint planner on the maze grid steers a PD controller toward the next cell on the
shortest path, with Gaussian action noise (as D4RL's collectors did with a waypoint planner).
On reaching its goal the collector picks a new random goal, so every episode has the same
fixed length. Everything is seeded: the same config gives the same dataset.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from viva_lerobot import features as F
from viva_lerobot.converters.base import Conversion, MazeSourceFields, SourceConfig
from viva_lerobot.data.episodes import Episode, Provenance
from viva_lerobot.errors import VivaError
from viva_lerobot.mazes import SUCCESS_RADIUS, Corruption, MazeGrid, env_id, eval_goal_xy, make_maze_env

# gymnasium-robotics PointEnv: one action per MuJoCo step of 0.01 s (frame_skip 1), so 100 Hz.
POINTMAZE_FPS = 100


def make_pointmaze_env(maze: str, max_episode_steps: int = 1_000_000, continuing_task: bool = True):
    return make_maze_env(env_id(maze, "point"), continuing_task=continuing_task, max_episode_steps=max_episode_steps)


def maze_features(state_dim: int, action_dim: int, state_names: list[str] | None = None) -> dict[str, dict]:
    """The schema of every maze dataset (generated, D4RL or Minari)."""
    return {
        F.OBS_STATE: F.state_feature(state_dim, state_names),
        F.ACTION: F.vector_feature(action_dim),
        F.REWARD: F.scalar_feature("float32"),
        F.DONE: F.scalar_feature("bool"),
        F.GOAL: F.vector_feature(2, ["x", "y"]),
        F.SUCCESS: F.scalar_feature("bool"),
    }


def corruption_for(grid: MazeGrid, corrupt: bool, radius: float | None, goal: list[float] | None) -> Corruption | None:
    if not corrupt:
        return None
    goal_xy = eval_goal_xy(grid) if goal is None else np.asarray(goal, dtype=np.float64)
    if goal_xy.shape != (2,):
        raise VivaError(f"--source.goal must be two numbers (x, y), got {goal}")
    r = grid.cell_size if radius is None else float(radius)
    if r <= 0:
        raise VivaError(f"--source.corrupt_radius must be positive, got {r}")
    return Corruption(goal=[float(goal_xy[0]), float(goal_xy[1])], radius=r)


def maze_extra(grid: MazeGrid, robot: str, corruption: Corruption | None) -> dict:
    """The metadata every maze dataset records, so later tools need not be told."""
    extra = {"maze": grid.name, "robot": robot, "cell_size": grid.cell_size, "coordinates": "gymnasium-robotics",
             "eval_goal": eval_goal_xy(grid).tolist()}
    if corruption is not None:
        extra["corruption"] = {"goal": corruption.goal, "radius": corruption.radius,
                               "dropped_episodes": corruption.dropped, "kept_episodes": corruption.kept}
    return extra


@SourceConfig.register_subclass("pointmaze")
@dataclass
class PointMazeSource(SourceConfig, MazeSourceFields):
    episodes: int = 400
    episode_length: int = 150
    action_noise: float = 0.3  # std of the Gaussian noise added to the controller's action
    kp: float = 10.0  # PD gains of the waypoint controller (force per unit of position/velocity error)
    kd: float = 1.0
    seed: int = 0

    def read(self) -> Conversion:
        grid = MazeGrid.from_name(self.maze, "point")
        if self.episodes <= 0 or self.episode_length <= 1:
            raise VivaError(f"pointmaze: episodes ({self.episodes}) and episode_length ({self.episode_length}) must be positive")
        corruption = corruption_for(grid, self.corrupt, self.corrupt_radius, self.goal)
        prov = Provenance(converter="pointmaze", source_files=[f"generated:{env_id(self.maze, 'point')}"])

        def episodes():
            kept = 0
            for ep in generate_pointmaze(self, grid):
                if corruption is None or corruption.keeps(ep.frames[F.OBS_STATE][:, :2]):
                    kept += 1
                    yield ep
            if corruption is not None:
                prov.dropped["episodes within corrupt_radius of the goal"] = corruption.dropped
            prov.extra.update(maze_extra(grid, "point", corruption))

        prov.extra.update(maze_extra(grid, "point", corruption))
        return Conversion(
            episodes=episodes(),
            features=maze_features(4, 2, ["x", "y", "vx", "vy"]),
            fps=POINTMAZE_FPS,
            provenance=prov,
            robot_type="pointmaze",
            total=None if corruption else self.episodes,
        )


def pd_action(grid: MazeGrid, pos: np.ndarray, vel: np.ndarray, goal_cell: np.ndarray, goal_xy: np.ndarray,
              kp: float, kd: float) -> np.ndarray:
    """The waypoint controller: PD toward the next cell on the BFS path (the goal itself in its cell)."""
    cell = grid.xy_to_cell(pos)
    if np.array_equal(cell, goal_cell):
        target = goal_xy
    else:
        target = grid.cell_to_xy(grid.next_cell(cell, goal_cell))
    return kp * (target - pos) - kd * vel


def generate_pointmaze(cfg: PointMazeSource, grid: MazeGrid):
    """Yield `cfg.episodes` fixed-length episodes (before any corruption filter)."""
    rng = np.random.default_rng(cfg.seed)
    env = make_pointmaze_env(cfg.maze)
    free = grid.free_cells
    try:
        for e in range(cfg.episodes):
            start, goal = free[rng.choice(len(free), size=2, replace=False)]
            obs, _ = env.reset(seed=int(rng.integers(2**31)), options={"reset_cell": start, "goal_cell": goal})
            goal_xy = grid.cell_to_xy(goal)
            T = cfg.episode_length
            states = np.zeros((T, 4), np.float32)
            actions = np.zeros((T, 2), np.float32)
            goals = np.zeros((T, 2), np.float32)
            success = np.zeros((T, 1), bool)
            for t in range(T):
                o = obs["observation"]
                states[t] = o
                goals[t] = goal_xy
                a = pd_action(grid, o[:2], o[2:4], goal, goal_xy, cfg.kp, cfg.kd)
                a = np.clip(a + rng.normal(0.0, cfg.action_noise, size=2), -1.0, 1.0)
                actions[t] = a
                obs, *_ = env.step(a)
                if np.linalg.norm(obs["observation"][:2] - goal_xy) <= SUCCESS_RADIUS:
                    success[t] = True
                    # D4RL-diverse style: a new random goal, the episode goes on.
                    goal = free[rng.integers(len(free))]
                    goal_xy = grid.cell_to_xy(goal)
            done = np.zeros((T, 1), bool)
            done[-1] = True
            yield Episode(
                frames={F.OBS_STATE: states, F.ACTION: actions, F.REWARD: success.astype(np.float32),
                        F.DONE: done, F.GOAL: goals, F.SUCCESS: success},
                task=f"reach random goals in PointMaze {grid.name}",
                source=f"generated episode {e}",
            )
    finally:
        env.close()
