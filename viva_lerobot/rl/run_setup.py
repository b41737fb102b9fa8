"""Setting up a `viva-rl` run (`Setup`): its envs, prior data, frozen value, goal, and what the agent reads."""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path

import numpy as np

from viva_lerobot.errors import VivaError
from viva_lerobot.files import sha256_of
from viva_lerobot.rl.config import METHODS, PRIOR_METHODS, RLConfig
from viva_lerobot.rl.envs import MazeEnvConfig
from viva_lerobot.rl.frozen_value import FrozenValue, per_frame, run_value
from viva_lerobot.rl.reward import check_reward_form

log = logging.getLogger(__name__)


def run_goal(cfg: RLConfig, value: FrozenValue, prior_states: Callable[[], np.ndarray | None]) -> tuple[np.ndarray, str]:
    """The goal g of a run's V(s, g) and where it came from (the run, and `viva-eval-policy --trace_dir`, which
    has no prior data loaded and reads the maze's states itself): the one given (`--goal.*`), else, on a maze,
    the prior state nearest the goal cell (`prior_states()`: the prior data's states, None when there are none; read
    only there)."""
    from viva_lerobot.rl.prior import goal_observation, goal_state

    if isinstance(cfg.env, MazeEnvConfig) and not cfg.goal.is_given():
        states = prior_states()
        if states is None:
            raise VivaError("the maze goal is a dataset state with the goal's xy: --dataset.root is needed")
        return (goal_state(states, cfg.env.goal_xy()),
                f"the maze's goal cell {list(cfg.env.cells()[1])}: the prior state nearest it, with its xy")
    trained = [Path(cfg.dataset.root)] if cfg.dataset.root else []
    return goal_observation(cfg.goal, value.key, value.shape, trained_on=trained + value.training_roots()), cfg.goal.describe()


def policy_observation(cfg: RLConfig, value: FrozenValue | None, obs: dict) -> np.ndarray:
    """What the agent of a run with `cfg` reads of an env observation: the task's policy keys (one state or image,
    or several state keys concatenated), and for V-PTR the frozen value's encoder features e(o) (beside the state
    keys with a state policy, alone with an image policy). The run (`Setup.policy_obs`) and a saved agent's
    evaluation (rl/saved_agent.py) both call it."""
    keys = cfg.env.policy_keys()
    if cfg.method == "vptr":
        e = value.features(np.asarray(obs[value.kind])[None])[0]
        if cfg.env.policy_obs != "state":
            return e
        return np.concatenate([*(np.asarray(obs[k], np.float32).reshape(-1) for k in keys), e])
    if len(keys) == 1:
        x = obs[keys[0]]
        return x if cfg.env.policy_obs == "image" else np.asarray(x, np.float32)
    return np.concatenate([np.asarray(obs[k], np.float32).reshape(-1) for k in keys])


class Setup:
    """What a run needs besides the agent: env, prior data, value, goal, observation mapping."""

    def __init__(self, cfg: RLConfig):
        if cfg.method not in METHODS:
            raise VivaError(f"--method must be one of {', '.join(METHODS)}, got {cfg.method!r}")
        check_reward_form(cfg.reward_form, cfg.value_of)
        cfg.env.check()
        self.cfg = cfg
        self.seeds = cfg.seeds()
        self.env, self.eval_env = cfg.env.make(), cfg.env.make()
        self.act_dim = int(np.prod(self.env.action_space.shape))
        self.index = None
        self.value: FrozenValue | None = None
        # What the run read, by content (metrics.json's `inputs`): runs made on different machines from files
        # made again there can be tabled together only where these agree (viva-sweep checks).
        self.inputs: dict[str, str] = {}
        self.value = run_value(cfg)
        if self.value is not None:
            from viva_lerobot.icvf.model import WEIGHTS_FILE

            self.inputs["value_sha256"] = sha256_of(Path(cfg.value.path) / WEIGHTS_FILE)
            if cfg.method == "vptr" and self.value.kind != "image":
                raise VivaError(f"--method=vptr reads a frozen image encoder, but {cfg.value.path} reads {self.value.key}")
        # Rendering is the costliest part of an image task's step: an env renders only where someone reads
        # the images (the agent, V-PTR's encoder, or an image value in the training env).
        images_train = cfg.env.policy_obs == "image" or (self.value is not None and self.value.kind == "image")
        images_eval = cfg.env.policy_obs == "image" or cfg.method == "vptr"
        for e, wanted in ((self.env, images_train), (self.eval_env, images_eval)):
            if hasattr(e.unwrapped, "render_images"):
                e.unwrapped.render_images = wanted
        space = self.env.observation_space
        for kind in set(cfg.env.policy_keys()) | ({self.value.kind} if self.value else set()):
            if kind not in space.spaces:
                raise VivaError(f"the {cfg.env.type} task gives {sorted(space.spaces)} observations; "
                                f"{kind!r} is needed (--env.policy_obs or the value's {self.value.key if self.value else ''})")
        if self.value is not None:
            env_shape = tuple(space.spaces[self.value.kind].shape)
            if env_shape != self.value.shape:
                raise VivaError(f"{cfg.value.path}: the value reads {self.value.key} of shape {self.value.shape}, "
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
        if cfg.dataset.root is None:
            raise VivaError(f"--method={cfg.method} needs prior data: --dataset.root=<LeRobot dataset>")
        self.index = open_prior(cfg.dataset.root, cfg.env, cfg.dataset.repo_id)
        if cfg.method == "vptr":  # the agent reads e(o): features of every frame, once
            from viva_lerobot import features as F

            if self.value.key not in self.index.keys:
                raise VivaError(f"{cfg.dataset.root}: V-PTR's encoder reads {self.value.key}; the dataset has "
                                f"{sorted(self.index.keys)}")
            feats = per_frame(self.value.features, self.index, self.value.key)
            # With a state policy V-PTR reads what every other method reads (the env's state keys) plus e(o);
            # with an image policy, e(o) alone.
            with_state = cfg.env.policy_obs == "state"
            base_keys = None if with_state else ([F.OBS_STATE] if F.OBS_STATE in self.index.keys else [self.value.key])
            base, _ = load_prior(cfg.dataset.root, cfg.env, base_keys, cfg.agent.action_clip, self.seeds["prior"], index=self.index)
            rows = transition_rows(self.index)
            obs_now, obs_next = feats[rows], feats[rows + 1]
            if with_state:
                obs_now = np.concatenate([base.observations, obs_now], axis=1)
                obs_next = np.concatenate([base.next_observations, obs_next], axis=1)
            self.offline = OfflineData(obs_now, base.actions, base.rewards, obs_next, 1 - base.masks,
                                       action_clip=None, seed=self.seeds["prior"])
        else:
            self.offline, _ = load_prior(cfg.dataset.root, cfg.env, None, cfg.agent.action_clip, self.seeds["prior"],
                                         index=self.index)
        obs, _ = self.eval_env.reset(seed=0)
        env_shape = tuple(np.asarray(self.policy_obs(obs)).shape)
        if cfg.method != "vptr" and not self.offline.is_image and self.offline.observations.shape[1:] != env_shape:
            raise VivaError(f"{cfg.dataset.root}: prior observations {cfg.env.policy_keys()} have shape "
                            f"{self.offline.observations.shape[1:]} but the {cfg.env.type} env gives {env_shape}")

    def _set_goal(self) -> None:
        from viva_lerobot import features as F

        index = self.index
        self.goal, self.goal_source = run_goal(
            self.cfg, self.value, lambda: index.get(F.OBS_STATE, np.arange(index.num_frames)) if index else None)
        if self.cfg.goal.file is not None:  # read above (goal_observation names a missing or bad file)
            self.inputs["goal_file_sha256"] = sha256_of(self.cfg.goal.file)
        log.info("goal of V(s, g): %s", self.goal_source)

    # --- observations ---
    def policy_obs(self, obs: dict) -> np.ndarray:
        """What the agent reads of an env observation."""
        return policy_observation(self.cfg, self.value, obs)

    def value_of(self, obs: dict) -> float | None:
        if self.cfg.method != "viva":
            return None
        return float(self.value.values(np.asarray(obs[self.value.kind])[None], self.goal)[0])

    def policy_shape(self) -> tuple[int, ...]:
        obs, _ = self.eval_env.reset(seed=0)
        return tuple(np.asarray(self.policy_obs(obs)).shape)

    def score(self, ev: dict) -> float:
        return ev[self.cfg.env.metric]
