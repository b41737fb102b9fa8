"""Every finished training episode of `viva-rl --record_dataset=true` as a LeRobot dataset (`OnlineRecorder`): what the
env gave (`observation.state`, `observation.image` where it renders one, any other observation key `k` as
`observation.k`), `action`, `next.reward` (the env's), `next.done`, `next.terminal`, `next.success`; with a value,
`viva.value` V(s, g), `viva.next_value` V(s', g) and `next.viva_reward`, the reward the agent trained on (rl/reward.py's
one formula); one frame per env step, in `<output_dir>/online_dataset`, written with the toolkit's writer at the end
of the run. Until then each finished episode waits in `<output_dir>/online_episodes/` as one .npz, written
atomically; a resumed run keeps the episodes its checkpoint counts and drops the later ones (they are run again),
so no episode is recorded twice."""

from __future__ import annotations

import logging
import os
import shutil
from pathlib import Path

import numpy as np
import torch

from viva_lerobot import features as F
from viva_lerobot.errors import VivaError
from viva_lerobot.files import jsonable
from viva_lerobot.rl.reward import viva_reward

log = logging.getLogger(__name__)

DATASET_DIR = "online_dataset"
EPISODES_DIR = "online_episodes"
VALUE, NEXT_VALUE, VIVA_REWARD = "viva.value", "viva.next_value", "next.viva_reward"
DEFAULT_FPS = 10  # for envs whose metadata names no render_fps


class OnlineRecorder:
    """Finished training episodes -> `<out>/online_dataset` (a LeRobot dataset) at the end of the run.

    `keep`: the finished episodes a resumed run's checkpoint counts; files of later ones are removed."""

    def __init__(self, out: Path, cfg, keep: int = 0):
        self.cfg = cfg
        self.work = Path(out) / EPISODES_DIR
        self.root = Path(out) / DATASET_DIR
        self.work.mkdir(parents=True, exist_ok=True)
        for p in self.work.iterdir():
            number = _episode_number(p)
            if number is None or number >= keep:  # a later episode (it is run again) or a half-written file
                p.unlink()
        missing = [k for k in range(keep) if not (self.work / _episode_name(k)).exists()]
        if missing:
            raise VivaError(f"{self.work}: the checkpoint counts {keep} finished episodes but episode files "
                            f"{missing[:3]} are missing; the online dataset would lack them (start the run over, "
                            "or resume with --record_dataset=false)")
        self.count = keep
        self.rows: list[tuple] = []

    def step(self, raw: dict, action, reward: float, terminated: bool, truncated: bool, info: dict,
             value: float | None = None, next_value: float | None = None) -> None:
        """One env step from observation `raw`; the episode is written out when it ends."""
        obs = {k: np.array(v, copy=True) for k, v in raw.items()}
        self.rows.append((obs, np.asarray(action, np.float32).copy(), float(reward), bool(terminated),
                          bool(info.get("success", terminated)), value, next_value))
        if terminated or truncated:
            self._finish()

    def _finish(self) -> None:
        rows, self.rows = self.rows, []
        T = len(rows)
        frames = {}
        for k in rows[0][0]:
            x = np.stack([r[0][k] for r in rows])
            frames[_obs_key(k)] = x if x.dtype == np.uint8 and x.ndim == 4 else x.reshape(T, -1).astype(np.float32)
        frames[F.ACTION] = np.stack([r[1] for r in rows]).reshape(T, -1)
        rewards = np.asarray([r[2] for r in rows], np.float32)
        terminals = np.asarray([r[3] for r in rows], bool)
        frames[F.REWARD] = rewards.reshape(T, 1)
        done = np.zeros((T, 1), bool)
        done[-1] = True
        frames[F.DONE], frames[F.TERMINAL] = done, terminals.reshape(T, 1)
        frames[F.SUCCESS] = np.asarray([r[4] for r in rows], bool).reshape(T, 1)
        if rows[0][5] is not None:  # the frozen values the run stored, and the reward the agent trained on
            cfg = self.cfg
            v = np.asarray([r[5] for r in rows], np.float32)
            v_next = np.asarray([r[6] for r in rows], np.float32)
            shaped = viva_reward(torch.from_numpy(rewards), cfg.reward_shift, cfg.beta, cfg.reward_form,
                                 cfg.shaping_gamma(), torch.from_numpy(v), torch.from_numpy(v_next), cfg.reward_scale,
                                 cfg.value_of,
                                 masks=torch.from_numpy(1.0 - terminals.astype(np.float32))
                                 if cfg.terminal_potential else None)
            frames[VALUE], frames[NEXT_VALUE] = v.reshape(T, 1), v_next.reshape(T, 1)
            frames[VIVA_REWARD] = shaped.numpy().astype(np.float32).reshape(T, 1)
        final = self.work / _episode_name(self.count)
        tmp = self.work / f".{final.name}.tmp"
        with tmp.open("wb") as f:
            np.savez(f, **frames)
        os.replace(tmp, final)
        self.count += 1

    def write(self, fps: int | None = None, task: str | None = None, progress: bool = False) -> Path | None:
        """The dataset of every finished episode (None, with a warning, when no episode finished)."""
        from viva_lerobot.data.episodes import Episode, NoEpisodes, Provenance
        from viva_lerobot.data.writer import write_dataset

        files = [self.work / _episode_name(k) for k in range(self.count)]
        if not files:
            log.warning("no training episode finished: no %s written", self.root)
            shutil.rmtree(self.work, ignore_errors=True)
            return None
        with np.load(files[0]) as z:
            features = {k: _feature(z[k]) for k in z.files}
        cfg = self.cfg
        task = task or _task_name(cfg.env)

        def episodes():
            for k, p in enumerate(files):
                with np.load(p) as z:
                    yield Episode(frames={key: z[key] for key in z.files}, task=task,
                                  source=f"viva-rl training episode {k}")

        import draccus

        prov = Provenance(converter="viva-rl (online episodes)",
                          extra={"method": cfg.method, "seed": cfg.seed, "env": jsonable(draccus.encode(cfg.env)),
                                 "value_dir": str(cfg.value.path) if cfg.value.path else None,
                                 "columns": {VALUE: "V(s, g) of the frame, as the run stored it",
                                             NEXT_VALUE: "V(s', g) of the next observation",
                                             VIVA_REWARD: "the reward the agent trained on (rl/reward.py)",
                                             F.REWARD: "the env's reward"}},
                          config=jsonable(draccus.encode(cfg)))
        try:
            write_dataset(episodes(), repo_id=f"viva-rl/{cfg.method}-seed{cfg.seed}", root=self.root,
                          fps=fps or DEFAULT_FPS, features=features, provenance=prov, overwrite=True,
                          progress=progress, total=len(files), robot_type=_task_name(cfg.env))
        except NoEpisodes:
            return None
        shutil.rmtree(self.work, ignore_errors=True)
        return self.root


def env_fps(env) -> int:
    """Env steps per second: 1 / the simulator's step (MuJoCo's dt; the mazes' robot env holds it, as the
    converters' maze data have it: PointMaze 100, AntMaze 20), else the env's render_fps, else DEFAULT_FPS."""
    u = env.unwrapped
    for sim in (u, getattr(u, "point_env", None), getattr(u, "ant_env", None)):
        dt = getattr(sim, "dt", None)
        if isinstance(dt, (int, float)) and dt > 0:
            return max(1, round(1 / dt))
    fps = (getattr(u, "metadata", None) or {}).get("render_fps")
    return int(fps) if fps else DEFAULT_FPS


def _task_name(env_cfg) -> str:
    if getattr(env_cfg, "id", None):
        return str(env_cfg.id)
    if env_cfg.type == "maze":
        return f"{env_cfg.robot}maze_{env_cfg.maze}"
    return getattr(env_cfg, "task", None) or env_cfg.type


def _obs_key(env_key: str) -> str:
    from viva_lerobot.rl.envs import dataset_key

    return dataset_key(env_key)


def _feature(x: np.ndarray) -> dict:
    if x.dtype == np.uint8 and x.ndim == 4:
        return F.image_feature(x.shape[1], x.shape[2], video=False)
    dtype = "bool" if x.dtype == np.bool_ else "float32"
    return F.vector_feature(int(np.prod(x.shape[1:])), dtype=dtype)


def _episode_name(k: int) -> str:
    return f"episode_{k:06d}.npz"


def _episode_number(p: Path) -> int | None:
    stem = p.name
    if not (stem.startswith("episode_") and stem.endswith(".npz")):
        return None
    digits = stem[len("episode_"):-len(".npz")]
    return int(digits) if digits.isdigit() else None
