"""`viva-rl`: online RL with SAC-RLPD on any task (`--env.type`), the ViVa reward and the paper's baselines.

Methods (one code path, `--method`):
- `viva`: prior data in every batch (50/50) and the frozen value's term in the reward;
- `rlpd`: the same agent and batches, extrinsic reward only;
- `sac`:  no prior data at all;
- `jsrl`: a behaviour-cloned guide from the prior data acts for the first h steps of each training
  episode, then the learner (Uchendu et al. 2023, `rl/jsrl.py`); the curriculum moves h one stage
  shorter when the combined policy's evaluation holds up; the reported evaluation is the learner alone;
- `vptr`: V-PTR, the agent reads the frozen value's image encoder e(o) instead of learning its own
  (features computed once per frame; with a state policy, the same state keys as the other methods
  beside e(o)), with prior data and the extrinsic reward only;
- `dreamerv2`: the DreamerV2 baseline, sheeprl's implementation on the same task, budget and seed, no prior
  data (`rl/dreamer.py`; the optional extra `viva-lerobot[dreamer]`); the agent, prior and value settings
  are not used, `--dreamer.*` are.

The agent reads the task's `policy_obs` (a state, or an image: then it is DrQ-RLPD), the value reads
what it was trained on (`observation.state` or `observation.image`); the goal of V(s, g) comes from
`--goal.*` (`rl/prior.py`). The frozen value of every transition is computed once and stored with it
(at load time for the prior data, per frame; at the env step online).

Checkpoints (agent, replay buffer, RNG and loop state) are written atomically every
`checkpoint_every` env steps; `--resume=true` continues from the last one (the interrupted
episode is restarted: a simulator's state is not checkpointed).

The final agent is `<output_dir>/agent_final/` in the hub's folder format; `--record_dataset=true` also
writes the finished training episodes as a LeRobot dataset, `<output_dir>/online_dataset` (rl/export.py).
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from viva_lerobot.errors import VivaError
from viva_lerobot.files import check_output_path, read_json_object, read_jsonl
from viva_lerobot.rl.agent import SACRLPD, SACRLPDConfig
from viva_lerobot.rl.dreamer import DreamerConfig
from viva_lerobot.rl.envs import EnvConfig, MazeEnvConfig, obs_kind_of
from viva_lerobot.rl.export import OnlineRecorder, env_fps, save_agent
from viva_lerobot.rl.jsrl import Curriculum, JSRLConfig, guide_horizon, train_bc
from viva_lerobot.rl.prior import GoalConfig
from viva_lerobot.rl.replay import MASKS, NEXT_VALUES, REWARDS, VALUES, ReplayBuffer, sample_symmetric
from viva_lerobot.rl.reward import REWARD_FORMS, check_reward_form, viva_reward  # noqa: F401  (re-exported)
from viva_lerobot.sysutil import release_free_memory

log = logging.getLogger(__name__)
METHODS = ("viva", "rlpd", "sac", "jsrl", "vptr", "dreamerv2")
PRIOR_METHODS = ("viva", "rlpd", "jsrl", "vptr")
TRIM_EVERY = 20  # env steps between heap trims (sysutil.release_free_memory: glibc fragments otherwise)


@dataclass
class RLConfig:
    method: str = "viva"
    env: EnvConfig = field(default_factory=MazeEnvConfig)
    agent: SACRLPDConfig = field(default_factory=SACRLPDConfig)
    dataset_root: Path | None = None  # prior data (a LeRobot dataset); unused by `sac`
    value_dir: Path | None = None  # a frozen value saved by viva-train (`<output_dir>/final`); viva and vptr
    goal: GoalConfig = field(default_factory=GoalConfig)  # the goal observation of V(s, g)
    beta: float = 0.01  # weight of the value term
    # "value": r + beta V(x, g), x = s or s' (--value_of); "potential": r + beta (gamma V(s', g) - V(s, g))
    reward_form: str = "value"
    value_of: str = "state"  # state | next_state: which V the value form adds (the method's code: next_state)
    reward_scale: float = 1.0  # the shaped reward is reward_scale * (r + bonus) + reward_shift
    reward_shift: float = -1.0  # added to every reward of the batch at update time (rlpd.md, antmaze)
    # The potential form: a terminal state's potential is 0 (gamma * mask * V(s')), as potential-based shaping
    # needs (rl/reward.py); false gives the form as it was before (V(s') kept at terminals).
    terminal_potential: bool = True
    steps: int = 20000  # env steps
    start_training: int = 1000  # env steps of random actions before the first update
    # The evaluation schedule. The tables read two points, halfway (the last curve point at or before
    # steps // 2: `halfway_step`) and final, always
    # evaluated with `eval_episodes`; the curves also get a point every `eval_every` steps from `eval_from` on,
    # with `curve_episodes` episodes (0: eval_episodes). Evaluation episodes are seeded 10_000 + step, so a
    # point's first k episodes are the same whatever k is, and nothing here changes the training transitions.
    eval_every: int = 2000
    eval_episodes: int = 10
    curve_episodes: int = 0
    eval_from: int = 0  # no curve point before this env step (e.g. start_training: the untrained policy)
    # Mazes: the final agent is also evaluated from this many start cells spread over the maze (at least
    # 6 moves from the goal), 2 episodes each, beside the paper's single start (0: off).
    final_eval_starts: int = 0
    checkpoint_every: int = 5000
    replay_capacity: int = 1_000_000
    jsrl: JSRLConfig = field(default_factory=JSRLConfig)
    dreamer: DreamerConfig = field(default_factory=DreamerConfig)  # --method=dreamerv2 only
    seed: int = 0
    output_dir: Path = Path("outputs/rl")
    resume: bool = False
    device: str = "cpu"
    torch_threads: int = 0  # 0: leave torch's default
    progress: bool = True
    # benchmarks/rl_run_cost.py only: the costs before they were cut (RoboVerse and the toy env render at every
    # step, the kitchen renderer draws every geom, the goal is encoded again with every state); the training
    # transitions are the same either way.
    legacy_costs: bool = False
    keep_replay: bool = False  # also write the final replay buffer (replay.npz) beside agent_final/
    # Also write every finished training episode as a LeRobot dataset, <output_dir>/online_dataset (rl/export.py).
    record_dataset: bool = False


# ----------------------------------------------------------------------------- the frozen value
class FrozenValue:
    """A value saved by viva-train, frozen: V(o, g) of batches of observations, and its encoder e(o) (V-PTR)."""

    def __init__(self, path: Path, device: str = "cpu"):
        from viva_lerobot.icvf.model import ICVFValue

        if not (Path(path) / "config.json").exists():
            raise VivaError(f"{path}: not a saved value (no config.json)")
        self.model = ICVFValue.from_pretrained(path).to(device).eval()
        self.model.requires_grad_(False)
        self.key = self.model.config.obs_key
        self.kind = obs_kind_of(self.key)
        self.shape = tuple(self.model.config.obs_shape)
        self.path = Path(path)
        self._goal_cache: tuple[np.ndarray, torch.Tensor] | None = None
        self.legacy_goal = False  # benchmarks/rl_run_cost.py: the cost before the goal was cached

    def values(self, obs: np.ndarray, goal: np.ndarray, batch_size: int = 4096) -> np.ndarray:
        """V(o, g) of a batch (N, *shape), float32 (N,). The goal's encoding is kept between calls
        (one goal a run: encoded once, not again with every state at every env step)."""
        out = []
        for i in range(0, len(obs), batch_size):
            s = torch.from_numpy(np.ascontiguousarray(obs[i:i + batch_size]))
            if self.legacy_goal:  # the goal expanded to the batch and encoded with every state (the old cost)
                g = torch.as_tensor(np.asarray(goal))[None].expand(len(s), *np.shape(goal))
                v = self.model.value(s, g)
            else:
                v = self.model.value(s, goal_embedding=self.goal_embedding(goal))
            out.append(v.float().cpu().numpy())
        return np.concatenate(out).reshape(-1) if out else np.zeros(0, np.float32)

    def goal_embedding(self, goal: np.ndarray) -> torch.Tensor:
        """e(g), computed once per distinct goal and kept."""
        goal = np.asarray(goal)
        cached = self._goal_cache
        if cached is None or cached[0].shape != goal.shape or not np.array_equal(cached[0], goal):
            self._goal_cache = cached = (goal.copy(), self.model.goal_embedding(torch.as_tensor(goal)[None]))
        return cached[1]

    @torch.no_grad()
    def features(self, obs: np.ndarray, batch_size: int = 1024) -> np.ndarray:
        """The frozen encoder's e(o) of a batch (N, *shape), float32 (N, D)."""
        out = [self.model.embed(self.model._as_obs(np.ascontiguousarray(obs[i:i + batch_size]))).float().cpu().numpy()
               for i in range(0, len(obs), batch_size)]
        return np.concatenate(out)

    def training_roots(self) -> list[Path]:
        """The datasets the value was trained on, as its model card records them (empty if unknown)."""
        info = getattr(self.model, "card_info", None) or {}
        roots = []
        for d in info.get("datasets", []) or []:
            root = d.get("root") if isinstance(d, dict) else None
            if root:
                roots.append(Path(root))
        return roots


def per_frame(fn, index, key: str, chunk: int = 4096) -> np.ndarray:
    """fn applied to every frame of `key` in the index, in chunks (images are not all loaded at once)."""
    parts = [fn(index.get(key, np.arange(i, min(i + chunk, index.num_frames)))) for i in range(0, index.num_frames, chunk)]
    return np.concatenate(parts)


def state_values(value, goal: np.ndarray, states: np.ndarray, batch_size: int = 8192) -> np.ndarray:
    """V(s, g) of many states (float32), in batches under no_grad (an ICVFValue or a FrozenValue)."""
    model = value.model if isinstance(value, FrozenValue) else value
    g = torch.as_tensor(goal, dtype=torch.float32)[None]
    out = [model.value(torch.from_numpy(np.ascontiguousarray(states[i:i + batch_size])), g).float().cpu().numpy()
           for i in range(0, len(states), batch_size)]
    return np.concatenate(out).reshape(-1) if out else np.zeros(0, np.float32)


def make_reward_fn(value, goal: np.ndarray | None, beta: float, form: str, gamma: float, shift: float,
                   scale: float = 1.0, value_of: str = "state"):
    """The update-time reward, computing the frozen value on the batch (`viva_reward`); the runner
    stores the values instead, which gives the same rewards (tested)."""
    check_reward_form(form, value_of)
    g = None if goal is None else torch.as_tensor(goal, dtype=torch.float32)[None]

    def reward_fn(obs: torch.Tensor, next_obs: torch.Tensor, rewards: torch.Tensor) -> torch.Tensor:
        if value is None:
            return viva_reward(rewards, shift, scale=scale)
        v, v_next = value.value(obs, g), value.value(next_obs, g)
        return viva_reward(rewards, shift, beta, form, gamma, v, v_next, scale, value_of)

    return reward_fn


# ----------------------------------------------------------------------------- evaluation
def run_episode(env, policy, seed: int, guide=None, guide_steps: int = 0, record: bool = False) -> dict:
    """One episode; `guide` acts for the first `guide_steps` steps (JSRL's combined policy).
    success: the task's flag at the episode's last step. `record`: also the observations and actions."""
    obs, _ = env.reset(seed=seed)
    ret, t, info = 0.0, 0, {}
    trajectory = []
    while True:
        actor = guide if guide is not None and t < guide_steps else policy
        action = actor(obs)
        if record:
            trajectory.append((obs, action))
        obs, r, term, trunc, info = env.step(action)
        ret += float(r)
        t += 1
        if term or trunc:
            break
    out = {"success": bool(info.get("success", term)), "return": ret, "length": t, "final_obs": obs}
    if record:
        out["trajectory"] = trajectory
    return out


def evaluate(policy, env, episodes: int, seed: int, guide=None, guide_steps: int = 0, details: bool = False) -> dict:
    """Mean success, return and length over `episodes` seeded episodes; `details`: also "runs", each
    episode's final observation and (the first episode's) observations and actions."""
    runs = [run_episode(env, policy, seed + e, guide, guide_steps, record=details and e == 0) for e in range(episodes)]
    out = {k: float(np.mean([r[k] for r in runs])) for k in ("success", "return", "length")}
    if details:
        out["runs"] = runs
    return out


def eval_diagnostics(su: "Setup", agent, runs: list[dict]) -> dict:
    """What decides whether the shaping guides the agent (logged with each evaluation): where its episodes end
    (mazes: the final xy), V(s, g) there (viva), and the critic's Q along the first episode (start, mean, end)."""
    out: dict = {}
    finals = [r["final_obs"] for r in runs]
    if isinstance(su.cfg.env, MazeEnvConfig):
        out["final_xy"] = [[round(float(x), 2) for x in np.asarray(f["state"])[:2]] for f in finals]
    if su.cfg.method == "viva" and all(su.value.kind in f for f in finals):  # (an image value: only where
        out["value_at_end"] = round(float(np.mean([su.value_of(f) for f in finals])), 3)  # the eval env renders)
    traj = runs[0].get("trajectory") if runs else None
    if traj and not agent.is_pixel:
        q = agent.q_values(np.stack([su.policy_obs(o) for o, _ in traj]), np.stack([a for _, a in traj]))
        out["q_start"], out["q_mean"], out["q_end"] = (round(float(x), 3) for x in (q[0], q.mean(), q[-1]))
    return out


def halfway_step(cfg: RLConfig) -> int:
    """The env step of the tables' halfway point: the last multiple of eval_every at or before steps // 2
    (what `halfway` reads); 0 when there is none (then the run has no halfway figure, as before)."""
    return (cfg.steps // 2) // cfg.eval_every * cfg.eval_every


def eval_episodes_at(cfg: RLConfig, step: int) -> int:
    """How many evaluation episodes the schedule runs at env step `step` (0: no evaluation there):
    `eval_episodes` at the tables' two points (halfway and final), `curve_episodes` at the other curve points."""
    if step in (halfway_step(cfg), cfg.steps):
        return cfg.eval_episodes
    if step % cfg.eval_every == 0 and step >= cfg.eval_from:
        return cfg.curve_episodes or cfg.eval_episodes
    return 0


def check_schedule(cfg: RLConfig) -> None:
    """One-line errors for a budget or schedule that cannot run."""
    for name in ("steps", "eval_every", "eval_episodes"):
        if getattr(cfg, name) < 1:
            raise VivaError(f"--{name} must be a positive integer, got {getattr(cfg, name)}")
    for name in ("curve_episodes", "eval_from", "start_training"):
        if getattr(cfg, name) < 0:
            raise VivaError(f"--{name} must be 0 or more, got {getattr(cfg, name)}")


def steps_to(history: list[dict], threshold: float = 0.8, key: str = "success") -> int | None:
    for h in history:
        if h[key] >= threshold:
            return int(h["step"])
    return None


def halfway(history: list[dict], steps: int, key: str = "success") -> float | None:
    """The evaluation figure at half the budget (the last evaluation at or before it)."""
    before = [h for h in history if h["step"] <= steps // 2]
    return before[-1][key] if before else None


def write_run_metrics(out: Path, cfg: RLConfig, history: list[dict], wall_s: float, precision: str,
                      goal: str | None, **extra) -> dict:
    """The one `metrics.json` of a run (viva-rl's agents and the DreamerV2 adapter alike; viva-sweep
    reads it): the final and halfway figures of both success and return, written atomically."""
    result = {
        "method": cfg.method, "seed": cfg.seed, "steps": cfg.steps, "metric": cfg.env.metric, "env": cfg.env.type,
        "final_success": history[-1]["success"], "final_return": history[-1]["return"],
        "halfway_success": halfway(history, cfg.steps, "success"),
        "halfway_return": halfway(history, cfg.steps, "return"),
        "steps_to_0.8": steps_to(history, 0.8),
        "history": history, "wall_s": round(wall_s, 1), "precision": precision, "goal": goal, **extra,
    }
    tmp = out / "metrics.json.tmp"
    tmp.write_text(json.dumps(result, indent=2))
    os.replace(tmp, out / "metrics.json")
    return result


def halfway_success(history: list[dict], steps: int) -> float | None:
    return halfway(history, steps, "success")


def multistart_eval(cfg: RLConfig, policy, episodes_per_cell: int = 2) -> dict:
    """Success of `policy` from start cells spread over the maze (MazeGrid.spread_start_cells)."""
    import dataclasses

    grid, goal = cfg.env.grid(), cfg.env.cells()[1]
    cells = []
    for k, cell in enumerate(grid.spread_start_cells(goal, cfg.final_eval_starts)):
        env = dataclasses.replace(cfg.env, start_cell=[int(c) for c in cell]).make()
        ev = evaluate(policy, env, episodes_per_cell, seed=40_000 + 100 * k)
        env.close()
        cells.append({"cell": [int(c) for c in cell], "success": ev["success"]})
    return {"success": float(np.mean([c["success"] for c in cells])), "cells": cells}


# ----------------------------------------------------------------------------- checkpoints
def _save_checkpoint(out: Path, agent: SACRLPD, replay: ReplayBuffer, state: dict) -> None:
    tmp = out / f".checkpoint.tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    torch.save({"agent": agent.state_dict(), "torch_rng": torch.get_rng_state()}, tmp / "agent.pt")
    np.savez(tmp / "replay.npz", **replay.state_arrays())
    (tmp / "state.json").write_text(json.dumps(state))
    final = out / "checkpoint"
    old = out / f".checkpoint.old-{os.getpid()}"
    if final.exists():
        os.replace(final, old)
    os.replace(tmp, final)
    shutil.rmtree(old, ignore_errors=True)


def _load_checkpoint(out: Path, replay: ReplayBuffer, device: str):
    ck = out / "checkpoint"
    try:
        blob = torch.load(ck / "agent.pt", weights_only=True, map_location=device)
        agent = SACRLPD.from_state_dict(blob["agent"], device=device)
        with np.load(ck / "replay.npz", allow_pickle=False) as z:
            replay.load_state_arrays(z)
        state = json.loads((ck / "state.json").read_text())
    except Exception as e:  # a damaged checkpoint: say which, do not start over silently
        raise VivaError(f"{ck}: cannot resume from this checkpoint ({type(e).__name__}: "
                        f"{' '.join(str(e).split())[:200]}); delete it to start the run over") from e
    torch.set_rng_state(blob["torch_rng"])
    return agent, state


def _had_render_switch(env) -> bool:
    """Whether `env` honoured render_images before the run-cost changes (legacy_costs reproduces them): the
    Franka Kitchen env did; RoboVerse and the toy task rendered at every step."""
    return type(env).__module__.startswith("viva_lerobot.envs.kitchen")  # (no import: mujoco may be absent)


# ----------------------------------------------------------------------------- setting up a run
class Setup:
    """What a run needs besides the agent: env, prior data, value, goal, observation mapping."""

    def __init__(self, cfg: RLConfig):
        if cfg.method not in METHODS:
            raise VivaError(f"--method must be one of {', '.join(METHODS)}, got {cfg.method!r}")
        check_reward_form(cfg.reward_form, cfg.value_of)
        cfg.env.check()
        self.cfg = cfg
        self.env, self.eval_env = cfg.env.make(), cfg.env.make()
        self.act_dim = int(np.prod(self.env.action_space.shape))
        self.index = None
        self.value: FrozenValue | None = None
        if cfg.method in ("viva", "vptr"):
            if cfg.value_dir is None:
                raise VivaError(f"--method={cfg.method} needs a frozen value: --value_dir=<viva-train output>/final")
            self.value = FrozenValue(Path(cfg.value_dir), cfg.device)
            if cfg.method == "vptr" and self.value.kind != "image":
                raise VivaError(f"--method=vptr reads a frozen image encoder, but {cfg.value_dir} reads {self.value.key}")
        # Rendering is the costliest part of an image task's step: an env renders only where someone reads
        # the images (the agent, V-PTR's encoder, or an image value in the training env).
        images_train = cfg.env.policy_obs == "image" or (self.value is not None and self.value.kind == "image")
        images_eval = cfg.env.policy_obs == "image" or cfg.method == "vptr"
        for e, wanted in ((self.env, images_train), (self.eval_env, images_eval)):
            if hasattr(e.unwrapped, "render_images"):
                e.unwrapped.render_images = wanted or (cfg.legacy_costs and not _had_render_switch(e.unwrapped))
            if cfg.legacy_costs and getattr(getattr(e.unwrapped, "renderer", None), "cull", None) is not None:
                e.unwrapped.renderer.cull = False  # the kitchen renderer drew every geom before
        if self.value is not None:
            self.value.legacy_goal = cfg.legacy_costs
        space = self.env.observation_space
        for kind in set(cfg.env.policy_keys()) | ({self.value.kind} if self.value else set()):
            if kind not in space.spaces:
                raise VivaError(f"the {cfg.env.type} task gives {sorted(space.spaces)} observations; "
                                f"{kind!r} is needed (--env.policy_obs or the value's {self.value.key if self.value else ''})")
        if self.value is not None:
            env_shape = tuple(space.spaces[self.value.kind].shape)
            if env_shape != self.value.shape:
                raise VivaError(f"{cfg.value_dir}: the value reads {self.value.key} of shape {self.value.shape}, "
                                f"the env gives {env_shape}")
        self.offline = None
        if cfg.method in PRIOR_METHODS:
            self._load_prior()
        self.goal, self.goal_source = None, None
        if cfg.method == "viva":
            self._set_goal()
            if self.offline is not None:  # V(s, g) and V(s', g) of every prior transition, once, per frame
                from viva_lerobot.rl.prior import transition_rows

                fv = per_frame(lambda x: self.value.values(x, self.goal), self.index, self.value.key)
                rows = transition_rows(self.index)
                self.offline.set_values(fv[rows], fv[rows + 1])

    def _load_prior(self) -> None:
        from viva_lerobot.rl.prior import load_prior, open_prior, transition_rows
        from viva_lerobot.rl.replay import OfflineData

        cfg = self.cfg
        if cfg.dataset_root is None:
            raise VivaError(f"--method={cfg.method} needs prior data: --dataset_root=<LeRobot dataset>")
        self.index = open_prior(cfg.dataset_root, cfg.env)
        if cfg.method == "vptr":  # the agent reads e(o): features of every frame, once
            from viva_lerobot import features as F

            if self.value.key not in self.index.keys:
                raise VivaError(f"{cfg.dataset_root}: V-PTR's encoder reads {self.value.key}; the dataset has "
                                f"{sorted(self.index.keys)}")
            feats = per_frame(self.value.features, self.index, self.value.key)
            # With a state policy V-PTR reads what every other method reads (the env's state keys) plus e(o);
            # with an image policy, e(o) alone.
            with_state = cfg.env.policy_obs == "state"
            base_keys = None if with_state else ([F.OBS_STATE] if F.OBS_STATE in self.index.keys else [self.value.key])
            base, _ = load_prior(cfg.dataset_root, cfg.env, base_keys, cfg.agent.action_clip, cfg.seed, index=self.index)
            rows = transition_rows(self.index)
            obs_now, obs_next = feats[rows], feats[rows + 1]
            if with_state:
                obs_now = np.concatenate([base.observations, obs_now], axis=1)
                obs_next = np.concatenate([base.next_observations, obs_next], axis=1)
            self.offline = OfflineData(obs_now, base.actions, base.rewards, obs_next, 1 - base.masks,
                                       action_clip=None, seed=cfg.seed)
        else:
            self.offline, _ = load_prior(cfg.dataset_root, cfg.env, None, cfg.agent.action_clip, cfg.seed,
                                         index=self.index)
        obs, _ = self.eval_env.reset(seed=0)
        env_shape = tuple(np.asarray(self.policy_obs(obs)).shape)
        if cfg.method != "vptr" and not self.offline.is_image and self.offline.observations.shape[1:] != env_shape:
            raise VivaError(f"{cfg.dataset_root}: prior observations {cfg.env.policy_keys()} have shape "
                            f"{self.offline.observations.shape[1:]} but the {cfg.env.type} env gives {env_shape}")

    def _set_goal(self) -> None:
        from viva_lerobot.rl.prior import goal_observation, goal_state

        cfg, value = self.cfg, self.value
        given = any(x is not None for x in (cfg.goal.dataset, cfg.goal.file, cfg.goal.state))
        if isinstance(cfg.env, MazeEnvConfig) and not given:
            from viva_lerobot import features as F

            states = self.index.get(F.OBS_STATE, np.arange(self.index.num_frames)) if self.index else None
            if states is None:
                raise VivaError("the maze goal is a dataset state with the goal's xy: --dataset_root is needed")
            self.goal = goal_state(states, cfg.env.goal_xy())
            self.goal_source = f"the maze's goal cell {list(cfg.env.cells()[1])}: the prior state nearest it, with its xy"
        else:
            trained = [Path(cfg.dataset_root)] if cfg.dataset_root else []
            self.goal = goal_observation(cfg.goal, value.key, value.shape, trained_on=trained + value.training_roots())
            self.goal_source = cfg.goal.describe()
        log.info("goal of V(s, g): %s", self.goal_source)

    # --- observations ---
    def policy_obs(self, obs: dict) -> np.ndarray:
        """What the agent reads of an env observation."""
        keys = self.cfg.env.policy_keys()
        if self.cfg.method == "vptr":
            e = self.value.features(np.asarray(obs[self.value.kind])[None])[0]
            if self.cfg.env.policy_obs != "state":
                return e
            return np.concatenate([*(np.asarray(obs[k], np.float32).reshape(-1) for k in keys), e])
        if len(keys) == 1:
            x = obs[keys[0]]
            return x if self.cfg.env.policy_obs == "image" else np.asarray(x, np.float32)
        return np.concatenate([np.asarray(obs[k], np.float32).reshape(-1) for k in keys])

    def value_of(self, obs: dict) -> float | None:
        if self.cfg.method != "viva":
            return None
        return float(self.value.values(np.asarray(obs[self.value.kind])[None], self.goal)[0])

    def policy_shape(self) -> tuple[int, ...]:
        obs, _ = self.eval_env.reset(seed=0)
        return tuple(np.asarray(self.policy_obs(obs)).shape)

    def score(self, ev: dict) -> float:
        return ev[self.cfg.env.metric]


# ----------------------------------------------------------------------------- the loop
def run(cfg: RLConfig) -> dict:
    from tqdm.auto import tqdm

    if cfg.method not in METHODS:
        raise VivaError(f"--method must be one of {', '.join(METHODS)}, got {cfg.method!r}")
    if cfg.method == "dreamerv2":
        from viva_lerobot.rl.dreamer import run_dreamer

        return run_dreamer(cfg)
    if cfg.torch_threads:
        torch.set_num_threads(cfg.torch_threads)
    check_schedule(cfg)
    out = Path(cfg.output_dir)
    check_output_path(out, "--output_dir")
    if (out / "metrics.json").exists() and not cfg.resume:
        raise VivaError(f"{out}: a finished run is already there (choose another --output_dir)")
    # The log a resumed run appends to, read before anything is written (a damaged one is one line).
    old_log = read_jsonl(out / "log.jsonl", "move it away to resume the run") if cfg.resume else []
    finished = (read_json_object(out / "metrics.json", "delete it and resume again to finish the run anew")
                if cfg.resume and (out / "metrics.json").exists() else None)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    su = Setup(cfg)
    out.mkdir(parents=True, exist_ok=True)
    import draccus

    (out / "config.yaml").write_text(draccus.dump(cfg))
    if finished is not None:  # --resume of a finished run
        log.info("%s already finished; nothing to do", out)
        return finished
    env, eval_env, offline = su.env, su.eval_env, su.offline
    shape = su.policy_shape()
    agent_dim = shape if len(shape) == 3 else shape[0]
    replay = ReplayBuffer(agent_dim, su.act_dim, min(cfg.replay_capacity, cfg.steps), seed=cfg.seed,
                          with_values=cfg.method == "viva")
    guide, curriculum = None, None
    if cfg.method == "jsrl":
        obs_rows = offline.observations if not offline.is_image else None
        guide = train_bc(obs_rows, offline.actions, cfg.jsrl, cfg.seed,
                         frames=(offline.frames, offline.obs_index) if offline.is_image else None)
        guide_fn = lambda o: guide.act(su.policy_obs(o))  # noqa: E731
        horizon = cfg.jsrl.horizon or guide_horizon(eval_env, guide_fn, cfg.env.episode_length, cfg.jsrl.horizon_episodes,
                                                    seed=20_000)
        curriculum = Curriculum(cfg.jsrl, horizon, rng)
        log.info("jsrl: guide horizon H = %d steps (%s)", horizon,
                 "--jsrl.horizon" if cfg.jsrl.horizon else f"median of {cfg.jsrl.horizon_episodes} guide rollouts")

    step, history, episodes, train_successes = 0, [], 0, 0  # training episodes that reached the goal
    if cfg.resume and (out / "checkpoint").exists():
        agent, st = _load_checkpoint(out, replay, cfg.device)
        step, history, episodes = st["step"], st["history"], st["episodes"]
        train_successes = st.get("train_successes", 0)
        rng.bit_generator.state = st["rng"]
        replay.rng.bit_generator.state = st["replay_rng"]
        if offline is not None:
            offline.rng.bit_generator.state = st["offline_rng"]
        if curriculum is not None:
            curriculum.load(st["curriculum"])
        log.info("resumed %s at env step %d", out, step)
    else:
        agent = SACRLPD(agent_dim, su.act_dim, cfg.agent, device=cfg.device)
    recorder = OnlineRecorder(out, cfg, keep=episodes) if cfg.record_dataset else None
    log.info("viva-rl agent %s; %s observations %s%s", agent.precision.describe(), cfg.env.policy_obs, shape,
             " (DrQ-RLPD)" if agent.is_pixel else "")
    if old_log:  # written again from its records: a last line cut short by a kill is dropped, not appended to
        (out / "log.jsonl").write_text("".join(json.dumps(r) + "\n" for r in old_log))
    with (out / "log.jsonl").open("a") as f:
        f.write(json.dumps({"event": "start", "step": step, "method": cfg.method, "goal": su.goal_source}) + "\n")

    def learner(o):
        return agent.act(su.policy_obs(o), deterministic=True)

    raw, _ = env.reset(seed=int(rng.integers(2**31)))
    obs, obs_v = su.policy_obs(raw), su.value_of(raw)
    ep_t, h = 0, (curriculum.episode_h() if curriculum else 0)
    start_time, start_step = time.time(), step
    bar = tqdm(total=cfg.steps, initial=step, desc=f"{cfg.method} seed {cfg.seed}", unit="step", disable=not cfg.progress)
    metrics = {}
    while step < cfg.steps:
        if guide is not None and ep_t < h:  # JSRL: the guide acts for the first h steps
            action = guide.act(obs)
        elif step < cfg.start_training:
            action = rng.uniform(-1, 1, su.act_dim).astype(np.float32)
        else:
            action = agent.act(obs)
        raw_next, r, term, trunc, info = env.step(action)
        next_obs, next_v = su.policy_obs(raw_next), su.value_of(raw_next)
        replay.insert(obs, action, r, next_obs, term, obs_v, next_v)  # mask zero on true terminals only
        if recorder is not None:
            recorder.step(raw, action, r, term, trunc, info, obs_v, next_v)
        raw, obs, obs_v, ep_t = raw_next, next_obs, next_v, ep_t + 1
        step += 1
        if term or trunc:
            episodes += 1
            train_successes += int(bool(info.get("success", term)))
            raw, _ = env.reset(seed=int(rng.integers(2**31)))
            obs, obs_v = su.policy_obs(raw), su.value_of(raw)
            ep_t = 0
            h = curriculum.episode_h() if curriculum else 0
        if step >= cfg.start_training:
            n = cfg.agent.batch_size
            if offline is not None:
                batch = sample_symmetric(replay, offline, n, cfg.agent.utd_ratio)
            else:
                batch = replay.sample(n * cfg.agent.utd_ratio)
            env_rewards = batch[REWARDS]
            batch[REWARDS] = viva_reward(env_rewards, cfg.reward_shift, cfg.beta, cfg.reward_form, cfg.agent.gamma,
                                         batch.get(VALUES), batch.get(NEXT_VALUES), cfg.reward_scale, cfg.value_of,
                                         masks=batch[MASKS] if cfg.terminal_potential else None)
            want = step % 1000 == 0
            metrics = agent.update(batch, return_metrics=want) or metrics
            if want and batch.get(VALUES) is not None:  # how much of the reward the value's term is
                bonus = batch[REWARDS] - viva_reward(env_rewards, cfg.reward_shift, scale=cfg.reward_scale)
                metrics["bonus_mean"] = float(bonus.mean())
                metrics["shaping_share"] = float(bonus.abs().mean() / batch[REWARDS].abs().mean().clamp_min(1e-9))
            if step % TRIM_EVERY == 0:
                release_free_memory()
        n_eval = eval_episodes_at(cfg, step)
        if n_eval:
            ev = evaluate(learner, eval_env, n_eval, seed=10_000 + step, details=True)
            ev.update(eval_diagnostics(su, agent, ev.pop("runs")))
            ev.update(step=step, eval_episodes=n_eval, episodes=episodes, train_successes=train_successes,
                      wall_s=round(time.time() - start_time, 1),
                      steps_per_s=round((step - start_step) / max(time.time() - start_time, 1e-9), 2), **metrics)
            if curriculum is not None and not cfg.jsrl.random:
                # the curriculum follows the COMBINED policy; the table, the learner alone. The random-switching
                # variant has no curriculum, so its combined policy is not evaluated.
                combined = evaluate(learner, eval_env, n_eval, seed=30_000 + step,
                                    guide=lambda o: guide.act(su.policy_obs(o)), guide_steps=curriculum.h)
                ev["jsrl_h"] = curriculum.h
                ev["jsrl_combined_success"], ev["jsrl_combined_return"] = combined["success"], combined["return"]
                curriculum.on_eval(su.score(combined))
                ev["jsrl_next_h"] = curriculum.h
            history.append(ev)
            with (out / "log.jsonl").open("a") as f:
                f.write(json.dumps(ev) + "\n")
            bar.set_postfix(success=ev["success"], ret=round(ev["return"], 2))
        if step % cfg.checkpoint_every == 0 and step < cfg.steps:
            st = {"step": step, "history": history, "episodes": episodes, "train_successes": train_successes,
                  "rng": rng.bit_generator.state,
                  "replay_rng": replay.rng.bit_generator.state,
                  "offline_rng": offline.rng.bit_generator.state if offline is not None else None,
                  "curriculum": curriculum.state() if curriculum else None}
            _save_checkpoint(out, agent, replay, st)
        bar.update(1)
    bar.close()
    multi = multistart_eval(cfg, learner) if cfg.final_eval_starts and isinstance(cfg.env, MazeEnvConfig) else None
    metric = cfg.env.metric
    save_agent(out, agent, cfg, history[-1], su.goal_source)  # <output_dir>/agent_final/ (hub folder format)
    if recorder is not None:
        recorder.write(fps=env_fps(env), progress=cfg.progress)
    result = write_run_metrics(out, cfg, history, time.time() - start_time, agent.precision.label, su.goal_source,
                               **({"final_multistart_success": multi["success"], "multistart": multi["cells"]}
                                  if multi else {}))
    if cfg.keep_replay:
        np.savez(out / "replay.npz", **replay.state_arrays())
    shutil.rmtree(out / "checkpoint", ignore_errors=True)
    env.close()
    eval_env.close()
    print(f"{cfg.method} seed {cfg.seed}: final {metric} {result[f'final_{metric}']:.2f} "
          f"(halfway {result[f'halfway_{metric}']}), steps to success 0.8: {result['steps_to_0.8']} -> "
          f"{out / 'metrics.json'}")
    return result
