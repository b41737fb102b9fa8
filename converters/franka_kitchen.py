"""`--source.type=franka_kitchen`: the paper's Franka Kitchen failure data, generated (or read).

The method's kitchen data are failures only: an expert's actions with Gaussian noise, every
successful rollout dropped (the paper: 1013 hinge-cabinet and 630 slide-cabinet trajectories of
50 steps). Those datasets were never released, so this source makes them: rollouts of the
toolkit's scripted expert (`viva_lerobot.envs.kitchen.expert`) on gymnasium-robotics'
FrankaKitchen-v1 with N(0, noise^2) added to every action dimension (then clipped to [-1, 1]),
successes dropped and counted, until the requested number of failures is written.

- Work is split into shards of `shard_failures` failures, each written by a worker process with
  its own renderer, and a rerun reuses finished shards (the one writer's `ShardedEpisodes`).
- Seeds: attempt k of shard i draws its env reset seed and its action noise from
  `np.random.SeedSequence([seed, i, k])`, so the dataset is a function of the options; the reset
  seed and attempt of every kept episode are in `meta/viva.json` (`extra.per_episode`).
- A frame t holds the observation before action t (`observation.state`, the env's 59 numbers;
  `observation.image`, rendered by `KitchenRenderer`), the action, and the reward and success
  after it; `next.done` marks the last frame. A failure has `horizon` frames.
- With `--source.path=FILE.npy` it reads the method's own layout instead: a dict saved with
  `np.save` holding `observations` (a dict with 'image' and/or 'state', or a state array),
  `actions`, `rewards` and `dones_float` (1 at each trajectory's last step), read with a
  restricted unpickler (numpy arrays and plain containers only).
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from viva_lerobot import __version__
from viva_lerobot import features as F
from viva_lerobot.converters.base import Conversion, SourceConfig
from viva_lerobot.data.episodes import Episode, Provenance, Shard, ShardedEpisodes, shard_name
from viva_lerobot.distributed import available_cores, thread_share
from viva_lerobot.errors import SourceError, VivaError

log = logging.getLogger(__name__)

# The paper's failure counts (50 steps each).
PAPER_FAILURES = {"hinge": 1013, "slide": 630}
# The default noise per task: a useful share of the rollouts fails, with the least noise that gives
# it (measured with benchmarks/kitchen_expert.py, 50 episodes: hinge 0.15/0.2/0.25 -> 40/52/74%
# failures; slide 0.4/0.6/0.8 -> 2/30/52%). Successes are not rendered, so they cost little.
DEFAULT_NOISE = {"hinge": 0.2, "slide": 0.6}
# LeRobot datasets have integer frame rates; the env steps at 12.5 Hz (frame_skip 40 x 2 ms), and
# gymnasium-robotics declares render_fps 12.
DATASET_FPS = 12
ROBOT_TYPE = "franka_kitchen"
# lerobot's AV1 encoder (SVT-AV1) kills the process (SIGFPE) on frames of 16 or 24 px; 32 works.
MIN_VIDEO_SIDE = 32
ACTION_NAMES = [f"joint{i}_velocity" for i in range(1, 8)] + ["right_finger_velocity", "left_finger_velocity"]


def task_instruction(task: str) -> str:
    from viva_lerobot.envs.kitchen.env import TASKS

    return f"open the {TASKS[task]}"


def kitchen_features(image_size: int, state_dim: int | None = None) -> dict[str, dict]:
    from viva_lerobot.envs.kitchen.env import ACTION_DIM, STATE_DIM

    feats = {}
    if state_dim is None or state_dim:
        feats[F.OBS_STATE] = F.state_feature(state_dim or STATE_DIM)
    if image_size:
        feats[F.OBS_IMAGE] = F.image_feature(image_size, image_size, video=True)
    feats.update({
        F.ACTION: F.vector_feature(ACTION_DIM, ACTION_NAMES),
        F.REWARD: F.scalar_feature("float32"),
        F.SUCCESS: F.scalar_feature("bool"),
        F.DONE: F.scalar_feature("bool"),
    })
    return feats


@dataclass
class KitchenShard:
    """`Shard.read` of the generator: rollouts until `failures` failures, in a worker process."""

    task: str
    index: int
    failures: int
    noise: float
    horizon: int
    image_size: int
    seed: int
    max_attempts: int
    threads: int = 1

    def __call__(self, prov: Provenance):
        _limit_threads(self.threads)
        from viva_lerobot.envs.kitchen.env import KitchenCabinetEnv
        from viva_lerobot.envs.kitchen.expert import CabinetExpert
        from viva_lerobot.envs.kitchen.rollout import replay, rollout

        env = KitchenCabinetEnv(self.task, image_size=self.image_size, horizon=self.horizon,
                                terminate_on_success=True)
        expert = CabinetExpert(self.task)
        per = prov.extra.setdefault("per_episode", {"shard": [], "attempt": [], "reset_seed": [], "final_error": [],
                                                   "min_error": []})
        counts = prov.extra.setdefault("counts", {})
        kept = attempts = successes = 0
        try:
            while kept < self.failures:
                if attempts >= self.max_attempts:
                    raise VivaError(
                        f"franka_kitchen: shard {self.index} found only {kept} of {self.failures} failures in "
                        f"{attempts} attempts at noise {self.noise} (the expert succeeded {successes} times): "
                        "raise --source.noise or --source.max_attempts")
                ss = np.random.SeedSequence([self.seed, self.index, attempts])
                reset_seed = int(ss.generate_state(1)[0])
                # Without images first: only the failures kept are rendered, by an exact replay.
                r = rollout(env, expert, self.noise, np.random.default_rng(ss), reset_seed, images=False)
                attempts += 1
                if r.success:
                    successes += 1
                    continue
                if self.image_size:
                    r.images = replay(env, reset_seed, r.actions, expected_states=r.states).images
                kept += 1
                for key, v in (("shard", self.index), ("attempt", attempts - 1), ("reset_seed", reset_seed),
                               ("final_error", round(float(r.errors[-1]), 4)),
                               ("min_error", round(float(r.errors.min()), 4))):
                    per[key].append(v)
                T = len(r)
                done = np.zeros((T, 1), bool)
                done[-1] = True
                frames = {F.OBS_STATE: r.states, F.ACTION: r.actions, F.REWARD: r.rewards.reshape(T, 1),
                          F.SUCCESS: r.successes.reshape(T, 1), F.DONE: done}
                if r.images is not None:
                    frames[F.OBS_IMAGE] = r.images
                yield Episode(frames=frames, task=task_instruction(self.task),
                              source=f"franka_kitchen {self.task} shard {self.index} attempt {attempts - 1} "
                                     f"(reset seed {reset_seed})")
        finally:
            env.close()
        counts["attempts"] = counts.get("attempts", 0) + attempts
        counts["successes_dropped"] = counts.get("successes_dropped", 0) + successes
        counts["failures_kept"] = counts.get("failures_kept", 0) + kept
        prov.dropped["successful rollouts (the task was done at some step)"] = successes


def _limit_threads(n: int) -> None:
    """This worker's share of the cores: Mesa's software rasteriser (llvmpipe) and torch's pools."""
    from viva_lerobot.distributed import limit_threads

    os.environ["LP_NUM_THREADS"] = str(n)  # read when the first GL context is made
    limit_threads(n)


@SourceConfig.register_subclass("franka_kitchen")
@dataclass
class FrankaKitchenSource(SourceConfig):
    task: str = "hinge"  # hinge | slide
    failures: int | None = None  # failures to write; default: the paper's (hinge 1013, slide 630)
    noise: float | None = None  # std of the Gaussian action noise; default: per task (DEFAULT_NOISE)
    horizon: int = 50  # steps per rollout (the method's episode length)
    image_size: int = 128  # rendered frame side (the method's 128); 0: state only
    seed: int = 0
    num_workers: int | None = None  # worker processes; default: the cores this process may use
    shard_failures: int = 50  # failures per shard (the unit a rerun reuses)
    max_attempts: int | None = None  # per shard; default: 20 rollouts per failure asked of it
    max_shards_per_run: int | None = None  # write at most this many new shards, then stop (rerun to go on)
    path: Path | None = None  # read the method's own .npy layout instead of generating

    def read(self) -> Conversion:
        from viva_lerobot.envs.kitchen.env import TASKS

        if self.task not in TASKS:
            raise VivaError(f"franka_kitchen: --source.task must be one of {', '.join(TASKS)}, got {self.task!r}")
        if self.path is not None:
            return read_method_npy(Path(self.path), self.task)
        failures = PAPER_FAILURES[self.task] if self.failures is None else self.failures
        noise = DEFAULT_NOISE[self.task] if self.noise is None else self.noise
        for name, v, low in (("failures", failures, 1), ("horizon", self.horizon, 2),
                             ("shard_failures", self.shard_failures, 1)):
            if v < low:
                raise VivaError(f"franka_kitchen: --source.{name} must be at least {low}, got {v}")
        if not math.isfinite(noise) or noise < 0:
            raise VivaError(f"franka_kitchen: --source.noise must be a non-negative number, got {noise}")
        if self.image_size < 0 or (self.image_size and self.image_size < MIN_VIDEO_SIDE):
            raise VivaError(f"franka_kitchen: --source.image_size must be 0 (state only) or at least "
                            f"{MIN_VIDEO_SIDE} (the video encoder's smallest frame), got {self.image_size}")
        if self.num_workers is not None and self.num_workers < 0:
            raise VivaError(f"franka_kitchen: --source.num_workers must be 1 or more (0: all cores), "
                            f"got {self.num_workers}")
        if self.max_attempts is not None and self.max_attempts < 1:
            raise VivaError(f"franka_kitchen: --source.max_attempts must be at least 1, got {self.max_attempts}")
        workers = self.num_workers or available_cores()
        shards = self.plan(failures, noise, workers)
        workers = min(workers, len(shards))
        prov = Provenance(converter="franka_kitchen",
                          source_files=[f"generated:FrankaKitchen-v1 ({TASKS[self.task]}), scripted expert"])
        prov.extra.update(self.describe(failures, noise, len(shards)))
        log.info("franka_kitchen %s: %d failures at noise %.3g in %d shard(s), %d worker(s)", self.task, failures,
                 noise, len(shards), workers)
        return Conversion(
            episodes=ShardedEpisodes(shards, num_workers=workers, max_shards_per_run=self.max_shards_per_run),
            features=kitchen_features(self.image_size),
            fps=DATASET_FPS,
            provenance=prov,
            robot_type=ROBOT_TYPE,
        )

    def plan(self, failures: int, noise: float, workers: int) -> list[Shard]:
        from viva_lerobot.envs.kitchen.expert import EXPERT_VERSION
        from viva_lerobot.envs.kitchen.render import KitchenCamera

        n = math.ceil(failures / self.shard_failures)
        sizes = [failures // n + (i < failures % n) for i in range(n)]
        threads = thread_share(min(workers, n))
        shards = []
        for i, size in enumerate(sizes):
            max_attempts = self.max_attempts or 20 * size
            identity = {"version": __version__, "expert": EXPERT_VERSION, "task": self.task, "failures": size,
                        "noise": noise, "horizon": self.horizon, "image_size": self.image_size, "seed": self.seed,
                        "camera": KitchenCamera().as_dict(), "max_attempts": max_attempts}
            read = KitchenShard(self.task, i, size, noise, self.horizon, self.image_size, self.seed, max_attempts,
                                threads)
            shards.append(Shard(name=shard_name(i, identity), read=read))
        return shards

    def describe(self, failures: int, noise: float, num_shards: int) -> dict:
        from viva_lerobot.envs.kitchen.env import ENV_ID, FPS, TASKS, task_goal
        from viva_lerobot.envs.kitchen.expert import EXPERT_VERSION
        from viva_lerobot.envs.kitchen.render import RENDER_NOTE, KitchenCamera

        idx, goal, threshold = task_goal(self.task)
        extra = {
            "env": ENV_ID, "task": self.task, "kitchen_task": TASKS[self.task],
            "goal": {"qpos_indices": idx.tolist(), "values": goal.tolist(), "success_error_below": threshold},
            "control_hz": FPS, "dataset_fps_note": f"LeRobot needs an integer fps: {DATASET_FPS} (the env steps at {FPS} Hz)",
            "horizon": self.horizon, "failures_requested": failures, "paper_failures": PAPER_FAILURES[self.task],
            "action_noise_std": noise, "noise": "N(0, std^2) added to every action dimension, then clipped to [-1, 1]",
            "expert": f"viva_lerobot.envs.kitchen.expert.CabinetExpert v{EXPERT_VERSION} (scripted, task-space DLS)",
            "kept": "failures only: every rollout in which the task was done at any step is dropped",
            "seed": self.seed,
            "seeds": "attempt k of shard i: np.random.SeedSequence([seed, i, k]) gives the env reset seed "
                     "(generate_state(1)[0]) and the action noise (default_rng); per kept episode in per_episode",
            "shard_failures": self.shard_failures, "shards_planned": num_shards,
        }
        if self.image_size:
            extra["images"] = {"size": self.image_size, "camera": KitchenCamera().as_dict(), "rendering": RENDER_NOTE}
        return extra


# --- the method's own layout -------------------------------------------------------------------

def read_method_npy(path: Path, task: str) -> Conversion:
    """The method's kitchen data file: a dict saved by np.save (see the module docstring)."""
    from viva_lerobot.data.safe_npy import load_npy

    data = load_npy(path)
    if data.dtype.hasobject and data.shape == ():
        data = data.item()  # np.save of one dict
    if not isinstance(data, dict):
        raise SourceError(path, f"expected a dict of arrays, found {type(data).__name__}")
    missing = [k for k in ("observations", "actions", "dones_float") if k not in data]
    if missing:
        raise SourceError(path, f"missing key(s) {missing}; it has {sorted(map(str, data))}")
    obs = data["observations"]
    if isinstance(obs, dict):
        states, images = obs.get("state"), obs.get("image")
        if states is None and images is None:
            raise SourceError(path, f"observations has neither 'state' nor 'image'; it has {sorted(map(str, obs))}")
    else:
        states, images = obs, None
    actions = _array(path, "actions", data["actions"], np.float32, ndim=2)
    n = len(actions)
    dones = _array(path, "dones_float", data["dones_float"], np.float64, ndim=1, n=n) > 0.5
    rewards = _array(path, "rewards", data["rewards"], np.float32, ndim=1, n=n) if "rewards" in data \
        else np.zeros(n, np.float32)
    if states is not None:
        states = _array(path, "observations/state", states, np.float32, ndim=2, n=n)
    if images is not None:
        images = _array(path, "observations/image", images, None, ndim=4, n=n)
        if images.dtype != np.uint8:
            if images.dtype.kind != "f":
                raise SourceError(path, f"observations/image has dtype {images.dtype}: expected uint8 "
                                  "(or floats in [0, 1])")
            if not np.all(np.isfinite(images)):
                raise SourceError(path, "observations/image holds NaN or inf")
            lo, hi = float(images.min()), float(images.max())
            if lo < 0 or hi > 1.0 + 1e-6:  # not [0, 1] images: clipping would hide what they are
                raise SourceError(path, f"observations/image floats span [{lo:.3g}, {hi:.3g}]: expected [0, 1] "
                                  "(or uint8)")
            images = np.clip(np.round(images * 255), 0, 255).astype(np.uint8)  # stored in [0, 1]
        if images.shape[-1] != 3 and images.shape[1] == 3:
            images = np.ascontiguousarray(images.transpose(0, 2, 3, 1))  # CHW -> HWC
        if images.shape[-1] != 3 or images.shape[1] != images.shape[2]:
            raise SourceError(path, f"observations/image has shape {images.shape[1:]}: expected square (H, W, 3)")
        if images.shape[1] < MIN_VIDEO_SIDE:
            raise SourceError(path, f"observations/image frames are {images.shape[1]} px: the video encoder needs "
                              f"at least {MIN_VIDEO_SIDE}")
    if n == 0:
        raise SourceError(path, "the file holds no transitions")
    if not dones[-1]:
        raise SourceError(path, "the last transition is not marked done (dones_float): the file looks truncated")
    ends = np.flatnonzero(dones)
    starts = np.concatenate([[0], ends[:-1] + 1])
    success_rewards = rewards > 0
    prov = Provenance(converter="franka_kitchen", source_files=[str(path)])
    prov.extra.update({"task": task, "layout": "the method's dict .npy (observations, actions, rewards, dones_float)",
                       "trajectories": len(ends)})
    state_dim = states.shape[1] if states is not None else 0

    def episodes():
        for e, (s, t) in enumerate(zip(starts, ends + 1)):
            T = t - s
            done = np.zeros((T, 1), bool)
            done[-1] = True
            frames = {F.ACTION: actions[s:t], F.REWARD: rewards[s:t].reshape(T, 1),
                      F.SUCCESS: success_rewards[s:t].reshape(T, 1), F.DONE: done}
            if states is not None:
                frames[F.OBS_STATE] = states[s:t]
            if images is not None:
                frames[F.OBS_IMAGE] = images[s:t]
            yield Episode(frames=frames, task=task_instruction(task), source=f"{path} [trajectory {e}]")

    feats = kitchen_features(images.shape[1] if images is not None else 0, state_dim=state_dim)
    feats[F.ACTION] = F.vector_feature(actions.shape[1], ACTION_NAMES if actions.shape[1] == 9 else None)
    return Conversion(episodes=episodes(), features=feats, fps=DATASET_FPS, provenance=prov, robot_type=ROBOT_TYPE,
                      total=len(ends))


def _array(path: Path, name: str, x, dtype, ndim: int, n: int | None = None) -> np.ndarray:
    try:
        a = np.asarray(x) if dtype is None else np.asarray(x, dtype=dtype)
    except (TypeError, ValueError) as e:
        raise SourceError(path, f"{name} is not a numeric array ({e})") from e
    if a.ndim == ndim - 1 and ndim == 2:
        a = a.reshape(-1, 1)
    if a.ndim == 2 and ndim == 1 and a.shape[1] == 1:
        a = a[:, 0]
    if a.ndim != ndim:
        raise SourceError(path, f"{name} has shape {a.shape}: expected {ndim} dimensions")
    if a.dtype.kind not in "biuf":  # strings, objects: np.asarray keeps them as they are when dtype is None
        raise SourceError(path, f"{name} has dtype {a.dtype}, not numbers")
    if 0 in a.shape[1:]:
        raise SourceError(path, f"{name} has shape {a.shape}: zero-length entries")
    if n is not None and len(a) != n:
        raise SourceError(path, f"{name} has {len(a)} entries but actions has {n}")
    if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
        raise SourceError(path, f"{name} contains NaN or inf")
    return a
