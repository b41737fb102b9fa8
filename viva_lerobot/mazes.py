"""Maze geometry shared by the converters, the value diagnostics and the RL recipes.

The maps come from gymnasium-robotics itself (so the data, the simulator and the ground
truth agree); this module adds the cell <-> xy conversion, all-pairs BFS shortest-path
distances on the free-cell grid (the ground truth for value checks) and the evaluation
start/goal used by the paper (D4RL's: start bottom-left, goal top-right in D4RL's frame).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from viva_lerobot.errors import VivaError


class MazeNameError(VivaError, ValueError):
    """An unknown maze or robot name (a user setting: one line at the command line)."""

MAZE_NAMES = ("umaze", "medium", "large")
_MAP_ATTR = {"umaze": "U_MAZE", "medium": "MEDIUM_MAZE", "large": "LARGE_MAZE"}
_ENV_NAME = {"umaze": "UMaze", "medium": "Medium", "large": "Large"}
# gymnasium-robotics' maze_size_scaling: 1 for the point mass, 4 for the ant (as in D4RL).
CELL_SIZE = {"point": 1.0, "ant": 4.0}
# Sparse success radius of gymnasium-robotics' mazes (reward is 1 when ||xy - goal|| <= 0.45).
SUCCESS_RADIUS = 0.45
# The paper's evaluation task is D4RL's: start in the reset cell (1, 1), goal in the far corner
# (row, col) below. D4RL's y-up plots draw them bottom-left and top-right. gymnasium-robotics
# builds the same map with y flipped, so its plots draw the same cells top-left and bottom-right;
# the cells, not the picture, make the task (Large: 14 cells of shortest path). The map's own
# bottom-left (7, 1) to top-right (1, 10) in gymnasium's frame is another, longer task (17 cells,
# from the end of a dead-end pocket).
D4RL_RESET_CELL = (1, 1)
D4RL_GOAL_CELL = {"umaze": (3, 1), "medium": (6, 6), "large": (7, 9)}


def env_id(maze: str, robot: str = "point") -> str:
    check_maze_name(maze)
    if robot == "point":
        return f"PointMaze_{_ENV_NAME[maze]}-v3"
    if robot == "ant":
        return f"AntMaze_{_ENV_NAME[maze]}-v5"
    raise MazeNameError(f"unknown robot {robot!r}: expected 'point' or 'ant'")


def make_maze_env(env_id: str, **kwargs):
    """gym.make of a gymnasium-robotics maze env, without the XML file it leaves behind.

    gymnasium-robotics' `Maze.make_maze` (envs/maze/maze_v4.py, run by every maze env's __init__)
    writes the maze's MuJoCo model to `<temp folder>/ant_maze<time.time()>.xml` and never removes it
    (one file per env: dozens after a demo). MuJoCo has read it once the env exists, so it is
    removed here."""
    import gymnasium as gym

    gym.register_envs(require_mazes())
    env = gym.make(env_id, **kwargs)
    forget_maze_xml(env)
    return env


def require_mazes():
    """gymnasium_robotics, or one line naming the `mazes` extra."""
    from viva_lerobot.extras import require

    return require("gymnasium_robotics", "mazes", "the PointMaze / AntMaze tasks")


def forget_maze_xml(env) -> None:
    """Remove the temporary maze XML of a made env (a no-op for any other env)."""
    import os

    xml = getattr(env.unwrapped, "tmp_xml_file_path", None)
    if isinstance(xml, str) and os.path.basename(xml).startswith("ant_maze") and xml.endswith(".xml"):
        try:
            os.unlink(xml)
        except FileNotFoundError:
            pass


def check_maze_name(maze: str) -> None:
    if maze not in MAZE_NAMES:
        raise MazeNameError(f"unknown maze {maze!r}: expected one of {', '.join(MAZE_NAMES)}")


@dataclass(frozen=True)
class MazeGrid:
    """A maze map: `walls[i, j]` is True for a wall cell; row 0 is the top of the maze."""

    name: str
    walls: np.ndarray
    cell_size: float

    @classmethod
    def from_name(cls, maze: str, robot: str = "point") -> "MazeGrid":
        check_maze_name(maze)
        require_mazes()
        from gymnasium_robotics.envs.maze import maps

        raw = getattr(maps, _MAP_ATTR[maze])
        walls = np.array([[c == 1 for c in row] for row in raw], dtype=bool)
        return cls(name=maze, walls=walls, cell_size=CELL_SIZE[robot])

    @property
    def shape(self) -> tuple[int, int]:
        return self.walls.shape

    @cached_property
    def free_cells(self) -> np.ndarray:
        """(F, 2) int array of free (row, col) cells in row-major order."""
        return np.argwhere(~self.walls)

    @cached_property
    def _cell_id(self) -> np.ndarray:
        ids = -np.ones(self.walls.shape, dtype=np.int64)
        ids[tuple(self.free_cells.T)] = np.arange(len(self.free_cells))
        return ids

    # --- geometry (the same formulas as gymnasium-robotics' Maze.cell_rowcol_to_xy) ---
    def cell_to_xy(self, cells: np.ndarray) -> np.ndarray:
        cells = np.asarray(cells, dtype=np.float64)
        h, w = self.shape
        s = self.cell_size
        x = (cells[..., 1] + 0.5) * s - w * s / 2
        y = h * s / 2 - (cells[..., 0] + 0.5) * s
        return np.stack([x, y], axis=-1)

    def xy_to_cell(self, xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy, dtype=np.float64)
        h, w = self.shape
        s = self.cell_size
        col = np.floor((xy[..., 0] + w * s / 2) / s).astype(np.int64)
        row = np.floor((h * s / 2 - xy[..., 1]) / s).astype(np.int64)
        return np.stack([np.clip(row, 0, h - 1), np.clip(col, 0, w - 1)], axis=-1)

    @property
    def xy_bounds(self) -> tuple[float, float, float, float]:
        """(xmin, xmax, ymin, ymax) of the whole map, walls included."""
        h, w = self.shape
        s = self.cell_size
        return (-w * s / 2, w * s / 2, -h * s / 2, h * s / 2)

    # --- evaluation start and goal (the paper's, which are D4RL's: see D4RL_RESET_CELL) ---
    @property
    def eval_start_cell(self) -> np.ndarray:
        return np.array(D4RL_RESET_CELL)

    @property
    def eval_goal_cell(self) -> np.ndarray:
        return np.array(D4RL_GOAL_CELL[self.name])

    # --- shortest paths ---
    @cached_property
    def cell_distances(self) -> np.ndarray:
        """(F, F) BFS steps between free cells (4-neighbour moves); -1 where unreachable."""
        n = len(self.free_cells)
        ids = self._cell_id
        h, w = self.shape
        dist = -np.ones((n, n), dtype=np.int64)
        for src in range(n):
            row = dist[src]
            row[src] = 0
            queue = deque([tuple(self.free_cells[src])])
            while queue:
                i, j = queue.popleft()
                d = row[ids[i, j]]
                for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                    a, b = i + di, j + dj
                    if 0 <= a < h and 0 <= b < w and ids[a, b] >= 0 and row[ids[a, b]] < 0:
                        row[ids[a, b]] = d + 1
                        queue.append((a, b))
        return dist

    def cell_ids(self, xy: np.ndarray) -> np.ndarray:
        """Free-cell id of each point; points inside a wall snap to the nearest free cell."""
        cells = self.xy_to_cell(xy)
        ids = self._cell_id[cells[..., 0], cells[..., 1]]
        bad = ids < 0
        if np.any(bad):
            centers = self.cell_to_xy(self.free_cells)
            pts = np.asarray(xy, dtype=np.float64)[bad]
            nearest = np.argmin(((pts[:, None, :] - centers[None]) ** 2).sum(-1), axis=1)
            ids = ids.copy()
            ids[bad] = nearest
        return ids

    def distance(self, xy_a: np.ndarray, xy_b: np.ndarray) -> np.ndarray:
        """Shortest-path distance between points: BFS steps between their cells times the cell size."""
        d = self.cell_distances[self.cell_ids(xy_a), self.cell_ids(xy_b)].astype(np.float64)
        d[d < 0] = np.inf
        return d * self.cell_size

    def spread_start_cells(self, goal_cell: np.ndarray, n: int, min_steps: int = 6) -> np.ndarray:
        """(n, 2) free cells at least `min_steps` BFS moves from `goal_cell`, spread over that range
        (every k-th of them sorted by distance, then row, col): start cells for a multi-start evaluation."""
        g = self._cell_id[goal_cell[0], goal_cell[1]]
        d = self.cell_distances[:, g]
        far = [(int(d[i]), tuple(c)) for i, c in enumerate(self.free_cells) if d[i] >= min_steps]
        far.sort()
        if n >= len(far):
            return np.array([c for _, c in far])
        picks = np.linspace(0, len(far) - 1, n).round().astype(int)
        return np.array([far[i][1] for i in picks])

    def next_cell(self, cell: np.ndarray, goal_cell: np.ndarray) -> np.ndarray:
        """The neighbour of `cell` one BFS step closer to `goal_cell` (the cell itself at the goal)."""
        ids = self._cell_id
        g = ids[goal_cell[0], goal_cell[1]]
        here = ids[cell[0], cell[1]]
        best, best_d = np.asarray(cell), self.cell_distances[here, g]
        for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            a, b = cell[0] + di, cell[1] + dj
            if 0 <= a < self.shape[0] and 0 <= b < self.shape[1] and ids[a, b] >= 0:
                d = self.cell_distances[ids[a, b], g]
                if 0 <= d < best_d:
                    best, best_d = np.array([a, b]), d
        return best


def eval_goal_xy(grid: MazeGrid) -> np.ndarray:
    """The evaluation goal of the paper's protocol (D4RL's goal cell), in gymnasium-robotics' xy."""
    return grid.cell_to_xy(grid.eval_goal_cell)


def eval_start_xy(grid: MazeGrid) -> np.ndarray:
    """The evaluation start (D4RL's reset cell), in gymnasium-robotics' xy."""
    return grid.cell_to_xy(grid.eval_start_cell)


def near_goal(xy: np.ndarray, goal_xy: np.ndarray, radius: float) -> np.ndarray:
    """True for each point within `radius` (Euclidean, in xy) of the goal."""
    return np.linalg.norm(np.asarray(xy)[..., :2] - np.asarray(goal_xy)[:2], axis=-1) <= radius


@dataclass
class Corruption:
    """What the paper's corruption removed: the goal, the radius and the counts."""

    goal: list[float]
    radius: float
    dropped: int = 0
    kept: int = 0

    def keeps(self, xy: np.ndarray) -> bool:
        """Decide for one trajectory (its (T, 2+) positions) and count the decision."""
        hit = bool(np.any(near_goal(xy, np.asarray(self.goal), self.radius)))
        if hit:
            self.dropped += 1
        else:
            self.kept += 1
        return not hit


# --- D4RL's coordinate frame ---
# D4RL's maze envs put cell (i, j) at xy = ((j - 1) * s, (i - 1) * s) (the origin at the reset
# cell (1, 1), y growing with the row), while gymnasium-robotics centres the map and flips y.
# Data keeps the frame it was recorded in (mirroring an ant's body state is not a rotation);
# these helpers map xy for distance look-ups and goals.
def d4rl_to_gym_xy(grid: MazeGrid, xy: np.ndarray) -> np.ndarray:
    xy = np.asarray(xy, dtype=np.float64)
    h, w = grid.shape
    s = grid.cell_size
    out = np.empty_like(xy[..., :2])
    out[..., 0] = xy[..., 0] + 1.5 * s - w * s / 2
    out[..., 1] = h * s / 2 - 1.5 * s - xy[..., 1]
    return out


def gym_to_d4rl_xy(grid: MazeGrid, xy: np.ndarray) -> np.ndarray:
    xy = np.asarray(xy, dtype=np.float64)
    h, w = grid.shape
    s = grid.cell_size
    out = np.empty_like(xy[..., :2])
    out[..., 0] = xy[..., 0] - 1.5 * s + w * s / 2
    out[..., 1] = h * s / 2 - 1.5 * s - xy[..., 1]
    return out


def maze_state(obs: dict, robot: str) -> np.ndarray:
    """The flat state of a gymnasium-robotics maze observation dict, in D4RL's layout (xy first).

    Point: `observation` = (x, y, vx, vy). Ant: `achieved_goal` (xy) + `observation` (27 dims
    without contact forces) = 29 dims, the D4RL AntMaze layout. Works on single steps and batches.
    """
    if robot == "point":
        return np.asarray(obs["observation"], np.float32)
    if robot == "ant":
        return np.concatenate([obs["achieved_goal"], obs["observation"]], axis=-1).astype(np.float32)
    raise MazeNameError(f"unknown robot {robot!r}: expected 'point' or 'ant'")
