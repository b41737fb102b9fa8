"""`--source.type=minari`: a Minari maze dataset installed locally (`D4RL/antmaze/large-diverse-v1`, ...).

Minari stores T+1 observations per episode as dicts (`observation`, `achieved_goal`,
`desired_goal`); the converter keeps the first T as states. The state layout matches D4RL's:
xy first (ant: `achieved_goal` + `observation` = 2 + 27 dims; point: `observation` = x, y, vx, vy).
Minari's maze datasets use gymnasium-robotics' coordinate frame. Needs `pip install minari`
(the `minari` extra); nothing is downloaded.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from viva_lerobot import features as F
from viva_lerobot.converters.base import Conversion, MazeSourceFields, SourceConfig
from viva_lerobot.converters.pointmaze import POINTMAZE_FPS, corruption_for, maze_extra, maze_features
from viva_lerobot.data.episodes import Episode, Provenance
from viva_lerobot.errors import SourceError, VivaError
from viva_lerobot.mazes import MazeGrid, maze_state

FPS = {"point": POINTMAZE_FPS, "ant": 20}


@SourceConfig.register_subclass("minari")
@dataclass
class MinariMazeSource(SourceConfig, MazeSourceFields):
    dataset_id: str = "D4RL/antmaze/large-diverse-v1"
    maze: str = "large"
    robot: str = "ant"

    def read(self) -> Conversion:
        try:
            import minari
        except ImportError as e:
            raise VivaError("the minari source needs the minari package: pip install 'viva-lerobot[minari]'") from e
        if self.robot not in FPS:
            raise VivaError(f"minari: robot must be 'point' or 'ant', got {self.robot!r}")
        try:
            ds = minari.load_dataset(self.dataset_id, download=False)
        except Exception as e:  # minari raises FileNotFoundError or ValueError for unknown ids
            local = minari.storage.get_dataset_path() if hasattr(minari.storage, "get_dataset_path") else "?"
            raise SourceError(f"minari:{self.dataset_id}", f"not installed locally under {local} ({e}); "
                              f"download it first with `minari download {self.dataset_id}`") from e
        grid = MazeGrid.from_name(self.maze, self.robot)
        corruption = corruption_for(grid, self.corrupt, self.corrupt_radius, self.goal)
        prov = Provenance(converter="minari", source_files=[f"minari:{self.dataset_id}"])
        where = f"minari:{self.dataset_id}"
        try:
            first = next(ds.iterate_episodes())
        except StopIteration:
            raise SourceError(where, "the dataset has no episodes") from None
        except Exception as e:  # h5py's OSError for a damaged file, KeyError for a missing group, ...
            raise SourceError(where, f"cannot read its episodes ({type(e).__name__}: {_first_line(e)})") from e
        if not isinstance(first.observations, dict) or "observation" not in first.observations:
            raise SourceError(f"minari:{self.dataset_id}", "observations are not maze dicts with 'observation'")
        state_dim = maze_state({k: v[:1] for k, v in first.observations.items()}, self.robot).shape[1]
        action_dim = int(np.prod(first.actions.shape[1:]))

        def episodes():
            try:
                yield from read_episodes()
            except SourceError:
                raise
            except Exception as e:  # a file damaged past its first episode
                raise SourceError(where, f"cannot read its episodes ({type(e).__name__}: {_first_line(e)})") from e

        def read_episodes():
            for ep in ds.iterate_episodes():
                T = len(ep.actions)
                obs = {k: np.asarray(v) for k, v in ep.observations.items()}
                if any(len(v) != T + 1 for v in obs.values()):
                    raise SourceError(f"minari:{self.dataset_id}", f"episode {ep.id}: expected {T + 1} observations")
                states = maze_state({k: v[:T] for k, v in obs.items()}, self.robot)
                if corruption is not None and not corruption.keeps(states[:, :2]):
                    continue
                success = np.asarray(ep.infos["success"][1:] if "success" in ep.infos else ep.terminations, bool)
                done = np.zeros((T, 1), bool)
                done[-1] = True
                yield Episode(
                    frames={F.OBS_STATE: states,
                            F.ACTION: np.asarray(ep.actions, np.float32).reshape(T, -1),
                            F.REWARD: np.asarray(ep.rewards, np.float32).reshape(T, 1),
                            F.DONE: done,
                            F.GOAL: np.asarray(obs["desired_goal"][:T], np.float32),
                            F.SUCCESS: success.reshape(T, 1)},
                    task=f"{self.robot}maze {self.maze}",
                    source=f"minari:{self.dataset_id}#episode{ep.id}",
                )
            if corruption is not None:
                prov.dropped["episodes within corrupt_radius of the goal"] = corruption.dropped
            prov.extra.update(maze_extra(grid, self.robot, corruption), minari_id=self.dataset_id)

        prov.extra.update(maze_extra(grid, self.robot, corruption), minari_id=self.dataset_id)
        return Conversion(episodes=episodes(), features=maze_features(state_dim, action_dim), fps=FPS[self.robot],
                          provenance=prov, robot_type=f"{self.robot}maze",
                          total=None if corruption else ds.total_episodes)


def _first_line(e: BaseException) -> str:
    text = str(e).strip()
    return text.splitlines()[0][:200] if text else "(no message)"
