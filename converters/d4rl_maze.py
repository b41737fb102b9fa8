"""`--source.type=d4rl_maze`: a D4RL AntMaze (or Maze2D) hdf5 file.

Keys (D4RL's layout): `observations` (N, D) with xy first, `actions` (N, A), `rewards` (N,),
`terminals` (N,), `timeouts` (N,), optionally `infos/goal` (N, 2). Episodes end at a terminal
or a timeout. The data keeps D4RL's coordinate frame (recorded in the metadata); the
evaluation goal defaults to D4RL's goal cell of that maze in the same frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from viva_lerobot import features as F
from viva_lerobot.converters.base import Conversion, MazeSourceFields, SourceConfig
from viva_lerobot.converters.pointmaze import corruption_for, maze_extra, maze_features
from viva_lerobot.data.episodes import Episode, Provenance
from viva_lerobot.errors import SourceError, VivaError
from viva_lerobot.mazes import MazeGrid, eval_goal_xy, gym_to_d4rl_xy

REQUIRED_KEYS = ("observations", "actions", "rewards", "terminals", "timeouts", "infos/goal")
D4RL_FPS = 20  # AntMaze: frame_skip 5 x 0.01 s


def read_d4rl_arrays(path: Path) -> dict[str, np.ndarray]:
    """Read and validate a D4RL hdf5 file; every problem is a SourceError naming the file."""
    import h5py

    if path.is_dir():  # h5py's own error for a folder is several lines about a failed read
        raise SourceError(path, "is a folder, not a file (--source.path must be a D4RL .hdf5 file)")
    if not path.exists():
        raise SourceError(path, "file does not exist")
    if path.stat().st_size == 0:
        raise SourceError(path, "file is empty")
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise SourceError(path, f"not a readable hdf5 file (truncated or corrupt?): {' '.join(str(e).split())}") from e
    with f:
        missing = [k for k in REQUIRED_KEYS if k not in f]
        if missing:
            raise SourceError(path, f"missing key(s) {missing} (D4RL layout needs {list(REQUIRED_KEYS)})")
        try:
            data = {k.removeprefix("infos/"): f[k][()] for k in REQUIRED_KEYS}
        except OSError as e:
            raise SourceError(path, f"cannot read the data (truncated file?): {e}") from e
    obs, act = data["observations"], data["actions"]
    if obs.ndim != 2 or obs.shape[1] < 2:
        raise SourceError(path, f"'observations' must be (N, D) with D >= 2, got shape {obs.shape}")
    if act.ndim != 2:
        raise SourceError(path, f"'actions' must be (N, A), got shape {act.shape}")
    n = len(obs)
    if n == 0:
        raise SourceError(path, "'observations' is empty")
    for k in ("actions", "rewards", "terminals", "timeouts", "goal"):
        if len(data[k]) != n:
            raise SourceError(path, f"'{k}' has {len(data[k])} rows but 'observations' has {n}")
    for k in ("observations", "actions", "rewards"):
        if not np.issubdtype(data[k].dtype, np.floating):
            raise SourceError(path, f"'{k}' must be floating point, got dtype {data[k].dtype}")
    if data["goal"].shape[1:] != (2,):
        raise SourceError(path, f"'infos/goal' must be (N, 2), got shape {data['goal'].shape}")
    return data


def split_episodes(terminals: np.ndarray, timeouts: np.ndarray) -> list[tuple[int, int]]:
    """(start, end) pairs, end exclusive: an episode ends at a terminal or a timeout.

    A tail after the last boundary (a file cut short) is kept as a final episode.
    """
    ends = np.flatnonzero(np.logical_or(terminals.reshape(-1) > 0, timeouts.reshape(-1) > 0)) + 1
    n = len(terminals)
    if len(ends) == 0 or ends[-1] != n:
        ends = np.append(ends, n)
    starts = np.concatenate([[0], ends[:-1]])
    return list(zip(starts.tolist(), ends.tolist()))


@SourceConfig.register_subclass("d4rl_maze")
@dataclass
class D4RLMazeSource(SourceConfig, MazeSourceFields):
    path: Path | None = None
    maze: str = "large"
    robot: str = "ant"  # "ant" (AntMaze, cell size 4) or "point" (Maze2D, cell size 1)

    def read(self) -> Conversion:
        if self.path is None:
            raise VivaError("d4rl_maze: --source.path=<file.hdf5> is required")
        path = Path(self.path).expanduser()
        data = read_d4rl_arrays(path)
        grid = MazeGrid.from_name(self.maze, self.robot)
        goal = self.goal
        if goal is None:  # D4RL's evaluation goal, in D4RL's frame
            goal = gym_to_d4rl_xy(grid, eval_goal_xy(grid)).tolist()
        corruption = corruption_for(grid, self.corrupt, self.corrupt_radius, goal)
        bounds = split_episodes(data["terminals"], data["timeouts"])
        prov = Provenance(converter="d4rl_maze", source_files=[str(path.resolve())])
        obs = data["observations"].astype(np.float32)
        goal_col = data["goal"].astype(np.float32)

        def extra():
            e = maze_extra(grid, self.robot, corruption)
            e["coordinates"] = "d4rl"
            e["eval_goal"] = [float(g) for g in goal]
            return e

        def episodes():
            for k, (s, t) in enumerate(bounds):
                xy = obs[s:t, :2]
                if corruption is not None and not corruption.keeps(xy):
                    continue
                done = np.zeros((t - s, 1), bool)
                done[-1] = True
                term = data["terminals"][s:t].reshape(-1, 1) > 0
                yield Episode(
                    frames={
                        F.OBS_STATE: obs[s:t],
                        F.ACTION: data["actions"][s:t].astype(np.float32),
                        F.REWARD: data["rewards"][s:t].reshape(-1, 1).astype(np.float32),
                        F.DONE: done,
                        F.GOAL: goal_col[s:t],
                        F.SUCCESS: term,
                    },
                    task=f"{self.robot}maze {self.maze}",
                    source=f"{path}[{s}:{t}]",
                )
            if corruption is not None:
                prov.dropped["episodes within corrupt_radius of the goal"] = corruption.dropped
            prov.extra.update(extra())

        prov.extra.update(extra())
        return Conversion(episodes=episodes(), features=maze_features(obs.shape[1], data["actions"].shape[1]),
                          fps=D4RL_FPS, provenance=prov, robot_type=f"{self.robot}maze",
                          total=None if corruption else len(bounds))
