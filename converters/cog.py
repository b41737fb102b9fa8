"""`--source.type=cog`: COG's trajectory files, and files written by RoboVerse's scripted_collect.py.

A file is `np.save` of a list of trajectory dicts, so an object array: it is read with the
restricted unpickler of `viva_lerobot.data.safe_npy` (numpy arrays, dtypes, plain containers;
a file that would run code is refused). Each trajectory holds per-step lists:

- `observations`, `next_observations`: dicts with `image` ((48, 48, 3) uint8 as COG stores it,
  (3, 48, 48), or RoboVerse's live 6912 floats in [0, 1]) and `state` (10), and in some files
  `object_position` (3) and `object_orientation` (4);
- `actions` (8), `rewards`, `terminals`, `agent_infos`, `env_infos` (dicts of flags).

A trajectory of T steps becomes an episode of T + 1 frames: the T observations with their
action, reward, terminal and info flags (`next.*`: what the step led to), then the last
`next_observation` as the final frame, with no step (zero action, no reward, flags False), so
every transition of the file, the last one included, is a pair of consecutive frames.
Features: `observation.image` (PNG frames, or video with `--source.video=true`),
`observation.state`, `observation.object_position` / `_orientation` when the file has them,
`action`, `next.reward`, `next.terminal`, `next.success` (the task's flag, see below),
`next.info.<name>` for every env_infos entry. agent_infos (the scripted policy's own notes)
are not kept; their keys are listed in the card.

The task and its success flag come from the file name: COG's released files (`COG_DATASETS`)
or `scripted_<env id>_<time>.npy` (the env's own success flag), or from `--source.task` and
`--source.success_key`. Without either, the task is the file name and success is reward > 0.

Bad input (not a .npy file, truncated, missing keys, ragged lengths, wrong image sizes) is one
line naming the file, the trajectory and the step, and nothing is written.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from viva_lerobot import features as F
from viva_lerobot.converters.base import Conversion, SourceConfig
from viva_lerobot.data.safe_npy import load_npy
from viva_lerobot.data.episodes import Episode, Provenance
from viva_lerobot.errors import SourceError, VivaError

COG_FPS = 10  # not stated by COG or RoboVerse; a step is 10 (or 75) physics steps of 1/240 s
IMAGE_SIZE = 48
TRAJECTORY_KEYS = ("observations", "next_observations", "actions", "rewards", "terminals", "env_infos")
OBS_EXTRAS = {"object_position": (F.OBJECT_POSITION, 3), "object_orientation": (F.OBJECT_ORIENTATION, 4)}
ROBOT_TYPE = "widowx250"


@dataclass(frozen=True)
class CogDataset:
    """One of COG's released datasets: how it was collected (scripted_collect.py settings) and its task.

    `env` and `policy` are this toolkit's port and scripted policies (viva_lerobot.envs.roboverse),
    used by `--source.type=roboverse --source.dataset=<name>` to generate a dataset like it.
    """

    env: str
    policy: str
    accept_key: str  # scripted_collect -a: the flag that makes an attempt a success; also next.success
    trajectories: int  # the released file's size
    steps: int  # scripted_collect -t: steps per attempt
    task: str
    keep_failures: bool = True  # scripted_collect --save-all


# COG (Singh et al. 2020) names these files; the sizes of the pick-and-place files are the paper's
# (10K grasp attempts of which about 40% succeed; 5K placing attempts, about 90%). The drawer files'
# sizes and every collection setting are this toolkit's reading of COG and RoboVerse (the release
# does not list them): docs/environments.md "RoboVerse and COG" explains each choice.
COG_DATASETS: dict[str, CogDataset] = {
    "pickplace_prior": CogDataset("Widow250PickTray-v0", "grasp_suboptimal", "grasp_success_target", 10_000, 40,
                                  "pick up the object"),
    "pickplace_task": CogDataset("Widow250PlaceTray-v0", "place", "place_success_target", 5_000, 40,
                                 "put the object held in the gripper in the tray"),
    "DrawerOpenGrasp": CogDataset("Widow250DrawerOpenGrasp-v0", "take_out", "grasp_success_target", 5_000, 50,
                                  "open the drawer and take the object out"),
    "drawer_task": CogDataset("Widow250DoubleDrawerGraspNeutral-v0", "grasp", "grasp_success_target", 5_000, 50,
                              "take the object out of the open drawer"),
    "closed_drawer_prior": CogDataset("Widow250DoubleDrawerOpenGraspNeutral-v0", "drawer_open",
                                      "drawer_opened_success", 5_000, 50, "open the bottom drawer"),
    "blocked_drawer_1_prior": CogDataset("Widow250DoubleDrawerCloseOpenGraspNeutral-v0", "drawer_close_open",
                                         "drawer_opened_success", 5_000, 80,
                                         "close the top drawer and open the bottom drawer"),
    "blocked_drawer_2_prior": CogDataset("Widow250DoubleDrawerPickPlaceOpenGraspNeutral-v0", "pickplace_open",
                                         "drawer_opened_success", 5_000, 80,
                                         "move the obstacle away and open the bottom drawer"),
}
_SCRIPTED_NAME = re.compile(r"^scripted_(?P<env>.+?-v\d+)_")


def task_for_file(path: Path) -> tuple[str | None, str | None]:
    """(task, success flag) that a file's name tells, or (None, None)."""
    stem = path.stem
    if stem in COG_DATASETS:
        d = COG_DATASETS[stem]
        return d.task, d.accept_key
    m = _SCRIPTED_NAME.match(stem)
    if m:
        from viva_lerobot.envs.roboverse import task_of

        try:
            t = task_of(m.group("env"))
        except KeyError:
            return None, None
        return t.description, t.success_key
    return None, None


# --- the schema, from the first trajectory ----------------------------------------------------

@dataclass(frozen=True)
class CogSchema:
    state_dim: int
    action_dim: int
    obs_extras: tuple[str, ...]  # object_position, object_orientation, where every observation has them
    info_dtypes: dict  # env_infos name -> "bool" | "float32"
    image_size: int = IMAGE_SIZE

    def features(self, video: bool = False) -> dict[str, dict]:
        feats = {
            F.OBS_IMAGE: F.image_feature(self.image_size, self.image_size, video=video),
            F.OBS_STATE: F.state_feature(self.state_dim),
            **{OBS_EXTRAS[k][0]: F.vector_feature(OBS_EXTRAS[k][1]) for k in self.obs_extras},
            F.ACTION: F.vector_feature(self.action_dim),
            F.REWARD: F.scalar_feature("float32"),
            F.TERMINAL: F.scalar_feature("bool"),
            F.SUCCESS: F.scalar_feature("bool"),
        }
        for name, dtype in self.info_dtypes.items():
            feats[F.info_key(name)] = F.scalar_feature(dtype)
        return feats


def _is_flag(v) -> bool:
    return isinstance(v, (bool, np.bool_)) or (isinstance(v, np.ndarray) and v.dtype == np.bool_ and v.size == 1)


def schema_of(traj, path: Path, image_size: int = IMAGE_SIZE) -> CogSchema:
    _check_keys(traj, path, 0)
    obs = traj["observations"]
    if not obs:
        raise SourceError(path, "trajectory 0 has no steps")
    o0 = _obs_dict(obs[0], path, 0, 0, "observations")
    state = _vector_of(o0["state"], "observations[0]['state']", path)
    action = _vector_of(traj["actions"][0], "actions[0]", path)
    extras = tuple(k for k in OBS_EXTRAS if all(isinstance(o, dict) and k in o for o in obs))
    infos = traj["env_infos"][0]
    if not isinstance(infos, dict):
        raise SourceError(path, f"trajectory 0: env_infos[0] is a {type(infos).__name__}, expected a dict")
    dtypes = {}
    for name, v in infos.items():
        if not isinstance(name, str) or "/" in name or not name.strip():
            # the name becomes the feature next.info.<name>: lerobot's paths and columns cannot hold a "/"
            raise SourceError(path, f"trajectory 0: env_infos key {name!r} cannot name a feature (a non-empty "
                                    "string without '/')")
        if isinstance(v, (str, bytes)):  # a text note (np.str_ too), not a flag or a measurement: not kept
            continue
        if not np.isscalar(v) and np.size(v) != 1:
            raise SourceError(path, f"trajectory 0: env_infos[0][{name!r}] is not a scalar (shape {np.shape(v)})")
        dtypes[str(name)] = "bool" if _is_flag(v) else "float32"
    return CogSchema(len(state), len(action), extras, dtypes, image_size)


# --- one trajectory -> one episode ------------------------------------------------------------

def _vector_of(v, where: str, path: str | Path) -> np.ndarray:
    """Trajectory 0's vector that fixes a feature's width: numbers, one dimension, at least one value."""
    try:
        a = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError):
        raise SourceError(path, f"trajectory 0: {where} is not a vector of numbers ({type(v).__name__} "
                                f"{str(v)[:40]!r})") from None
    if a.ndim != 1 or a.size == 0:
        raise SourceError(path, f"trajectory 0: {where} has shape {a.shape}, expected a vector of at least one value")
    return a


def _check_keys(traj, path: str | Path, i: int) -> None:
    if not isinstance(traj, dict):
        raise SourceError(path, f"trajectory {i} is a {type(traj).__name__}, expected a dict")
    missing = [k for k in TRAJECTORY_KEYS if k not in traj]
    if missing:
        raise SourceError(path, f"trajectory {i} has no {', '.join(repr(k) for k in missing)} "
                                f"(it has {sorted(map(str, traj))})")
    # Per-step entries are sequences indexed by step: a list (or an array, or a tuple); a dict or a
    # string has a length too, but is not one.
    lengths = {k: len(traj[k]) for k in TRAJECTORY_KEYS if isinstance(traj[k], (list, tuple, np.ndarray))
               and not (isinstance(traj[k], np.ndarray) and traj[k].ndim == 0)}
    if len(lengths) < len(TRAJECTORY_KEYS):
        bad = [k for k in TRAJECTORY_KEYS if k not in lengths]
        raise SourceError(path, f"trajectory {i}: {bad} are not per-step lists")
    if len(set(lengths.values())) != 1:
        raise SourceError(path, f"trajectory {i} has ragged per-step lists: {lengths}")
    if not lengths["observations"]:
        raise SourceError(path, f"trajectory {i} has no steps")


def _obs_dict(o, path: str | Path, i: int, t: int, key: str) -> dict:
    if not isinstance(o, dict):
        raise SourceError(path, f"trajectory {i}: {key}[{t}] is a {type(o).__name__}, expected a dict")
    for k in ("image", "state"):
        if k not in o:
            raise SourceError(path, f"trajectory {i}: {key}[{t}] has no {k!r} (it has {sorted(map(str, o))})")
    return o


def image_hwc(img, size: int, flat_layout: str, where: str, path: str | Path) -> np.ndarray:
    """One image as (size, size, 3) uint8 from (s, s, 3), (3, s, s) or 3 s^2 values; floats must be in [0, 1]."""
    a = np.asarray(img)
    n = size * size * 3
    if a.shape == (size, size, 3):
        hwc = a
    elif a.shape == (3, size, size):
        hwc = a.transpose(1, 2, 0)
    elif a.shape == (n,):
        hwc = a.reshape(3, size, size).transpose(1, 2, 0) if flat_layout == "chw" else a.reshape(size, size, 3)
    else:
        raise SourceError(path, f"{where}: image of shape {a.shape}, expected ({size}, {size}, 3) uint8, "
                                f"(3, {size}, {size}) or {n} values in [0, 1]")
    if hwc.dtype == np.uint8:
        return np.ascontiguousarray(hwc)
    if not np.issubdtype(hwc.dtype, np.floating) and not np.issubdtype(hwc.dtype, np.integer):
        raise SourceError(path, f"{where}: image of dtype {hwc.dtype}, expected uint8 or floats in [0, 1]")
    hwc = hwc.astype(np.float64)
    if np.issubdtype(a.dtype, np.floating):
        if not np.all(np.isfinite(hwc)):  # NaN compares false with everything: it would become a black pixel
            raise SourceError(path, f"{where}: float image holding NaN or inf")
        if hwc.min() < 0 or hwc.max() > 1:
            raise SourceError(path, f"{where}: float image with values in [{hwc.min():.3g}, {hwc.max():.3g}], "
                                    "expected [0, 1]")
        hwc = hwc * 255.0
    elif hwc.min() < 0 or hwc.max() > 255:
        raise SourceError(path, f"{where}: integer image with values outside [0, 255]")
    return np.rint(hwc).astype(np.uint8)


def _vector(v, dim: int, where: str, path: str | Path) -> np.ndarray:
    try:
        a = np.asarray(v, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):  # text, a ragged list, a dict, ...
        raise SourceError(path, f"{where} is not a vector of numbers ({type(v).__name__} "
                                f"{str(v)[:40]!r})") from None
    if a.size != dim:
        raise SourceError(path, f"{where} has {a.size} values, expected {dim}")
    return a


def trajectory_episode(traj, i: int, path: str | Path, schema: CogSchema, success_key: str | None, task: str,
                       flat_layout: str = "chw") -> Episode:
    """Episode of T + 1 frames from one trajectory dict (see the module docstring)."""
    _check_keys(traj, path, i)
    T = len(traj["observations"])
    s = schema.image_size
    obs = [_obs_dict(o, path, i, t, "observations") for t, o in enumerate(traj["observations"])]
    last = _obs_dict(traj["next_observations"][-1], path, i, T - 1, "next_observations")
    frames_obs = obs + [last]
    images = np.stack([image_hwc(o["image"], s, flat_layout, f"trajectory {i} step {t}", path)
                       for t, o in enumerate(frames_obs)])
    state = np.stack([_vector(o["state"], schema.state_dim, f"trajectory {i} step {t}: state", path)
                      for t, o in enumerate(frames_obs)]).astype(np.float32)
    frames = {F.OBS_IMAGE: images, F.OBS_STATE: state}
    for k in schema.obs_extras:
        key, dim = OBS_EXTRAS[k]
        missing = [t for t, o in enumerate(frames_obs) if k not in o]
        if missing:
            raise SourceError(path, f"trajectory {i} step {missing[0]}: observation has no {k!r} "
                                    "(trajectory 0 has it at every step)")
        frames[key] = np.stack([_vector(o[k], dim, f"trajectory {i} step {t}: {k}", path)
                                for t, o in enumerate(frames_obs)]).astype(np.float32)
    actions = np.zeros((T + 1, schema.action_dim), np.float32)
    actions[:T] = np.stack([_vector(a, schema.action_dim, f"trajectory {i} step {t}: action", path)
                            for t, a in enumerate(traj["actions"])])
    rewards = np.zeros((T + 1, 1), np.float32)
    rewards[:T, 0] = [_scalar(r, f"trajectory {i} step {t}: reward", path) for t, r in enumerate(traj["rewards"])]
    terminals = np.zeros((T + 1, 1), bool)
    terminals[:T, 0] = [bool(_scalar(d, f"trajectory {i} step {t}: terminal", path))
                        for t, d in enumerate(traj["terminals"])]
    for t, info in enumerate(traj["env_infos"]):
        if not isinstance(info, dict):
            raise SourceError(path, f"trajectory {i} step {t}: env_infos entry is a {type(info).__name__}, "
                                    "expected a dict")
    for name, dtype in schema.info_dtypes.items():
        col = np.zeros((T + 1, 1), np.bool_ if dtype == "bool" else np.float32)
        for t, info in enumerate(traj["env_infos"]):
            if name not in info:
                raise SourceError(path, f"trajectory {i} step {t}: env_infos has no {name!r} "
                                        "(trajectory 0 has it)")
            col[t, 0] = _scalar(info[name], f"trajectory {i} step {t}: env_infos[{name!r}]", path)
        frames[F.info_key(name)] = col
    if success_key is None:
        success = rewards > 0
    else:
        success = frames[F.info_key(success_key)].astype(bool)
    frames.update({F.ACTION: actions, F.REWARD: rewards, F.TERMINAL: terminals, F.SUCCESS: success})
    done = np.zeros((T + 1, 1), bool)
    done[-1] = True  # the episode's end, for readers that want the column (lerobot's next.done)
    frames[F.DONE] = done
    return Episode(frames=frames, task=task, source=f"{path} [trajectory {i}]")


def _scalar(v, where: str, path: str | Path) -> float:
    if np.size(v) != 1:
        raise SourceError(path, f"{where} is not a scalar (shape {np.shape(v)})")
    try:
        x = float(np.asarray(v).reshape(()))
    except (TypeError, ValueError):  # a string, None, a dict, ...
        raise SourceError(path, f"{where} is {str(v)[:40]!r} ({type(v).__name__}), not a number") from None
    if not np.isfinite(x):
        raise SourceError(path, f"{where} is {x}")
    return x


def cog_features(schema: CogSchema, video: bool) -> dict[str, dict]:
    feats = schema.features(video)
    feats[F.DONE] = F.scalar_feature("bool")
    return feats


# --- the source -------------------------------------------------------------------------------

@SourceConfig.register_subclass("cog")
@dataclass
class CogSource(SourceConfig):
    path: Path | None = None  # a COG .npy file (or one written by RoboVerse's scripted_collect.py)
    task: str | None = None  # the dataset's task; default: from the file name
    success_key: str | None = None  # the env_infos flag that is next.success; default: from the file name
    flat_image_layout: str = "chw"  # 6912-value images: RoboVerse's live observation is CHW (transpose_image)
    image_size: int = IMAGE_SIZE
    video: bool = False  # store frames as AV1 video instead of PNG images (lossy; 48x48 PNGs are small)

    def read(self) -> Conversion:
        if self.path is None:
            raise VivaError("--source.path (a COG .npy file) is required")
        if self.flat_image_layout not in ("chw", "hwc"):
            raise VivaError(f"--source.flat_image_layout must be chw or hwc, got {self.flat_image_layout!r}")
        path = Path(self.path).expanduser().resolve()
        data = load_npy(path)
        if data.ndim != 1 or data.dtype != object:
            raise SourceError(path, f"expected a 1-d object array of trajectory dicts, got {data.dtype} {data.shape}")
        if len(data) == 0:
            raise SourceError(path, "the file holds no trajectories")
        name_task, name_key = task_for_file(path)
        task = self.task or name_task or path.stem
        schema = schema_of(data[0], path, self.image_size)
        success_key = self.success_key if self.success_key is not None else name_key
        if success_key is not None and success_key not in schema.info_dtypes:
            raise SourceError(path, f"success flag {success_key!r} is not among the env_infos "
                                    f"{sorted(schema.info_dtypes)} (set --source.success_key)")
        prov = Provenance(converter="cog", source_files=[str(path)])
        # agent_infos is not converted (the policy's notes), only its keys listed: whatever it holds
        # (an array, an int, a list of non-dicts), it cannot stop a conversion.
        agent_infos = data[0].get("agent_infos")
        agent_infos = agent_infos if isinstance(agent_infos, (list, tuple)) and agent_infos else [{}]
        prov.extra["cog"] = {
            "trajectories": len(data), "success_key": success_key or "reward > 0",
            "env_infos": sorted(schema.info_dtypes),
            "agent_infos_not_kept": sorted(map(str, agent_infos[0])) if isinstance(agent_infos[0], dict) else [],
            "final_frame": "the last next_observation, with zero action, no reward and flags False",
        }

        def episodes() -> Iterator[Episode]:
            # A bad trajectory raises mid-way; the writer then removes its temporary folder: nothing is written.
            succeeded = 0
            for i, traj in enumerate(data):
                ep = trajectory_episode(traj, i, path, schema, success_key, task, self.flat_image_layout)
                succeeded += bool(ep.frames[F.SUCCESS][-2, 0])
                data[i] = None  # free the source trajectory once converted
                yield ep
            prov.extra["cog"]["successful_trajectories"] = succeeded

        return Conversion(episodes=episodes(), features=cog_features(schema, self.video), fps=COG_FPS,
                          provenance=prov, robot_type=ROBOT_TYPE, total=len(data))
