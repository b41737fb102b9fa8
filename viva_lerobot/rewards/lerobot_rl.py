"""The ViVa reward step inside lerobot 0.6.1's own RL programs (lerobot.rl: actor, gym_manipulator).

lerobot 0.6.1 builds the env processor in `lerobot.rl.gym_manipulator.make_processors` from a fixed
list of steps; its config (`HILSerlProcessorConfig`) has a field for each of them (the reward
classifier's `reward_classifier.pretrained_path`, ...) and none for an extra step, and
`actor.act_with_policy` calls that function directly. So the only way in, short of copying lerobot's
actor, is to replace `make_processors` where the actor and gym_manipulator look it up (their module
globals) with one that calls lerobot's and inserts the step (`insert_viva_reward_step`: where the
classifier goes). Everything else (the env, the policy, the transport to the learner, the
recording) stays lerobot's own code. `viva-hilserl actor|gym_manipulator` does this and then runs
lerobot's `actor_cli` / `gym_manipulator.main`.
"""

from __future__ import annotations

import functools
import importlib
import json
import pathlib
import time
from collections.abc import Callable

from lerobot.processor import TransitionKey

from viva_lerobot.rewards.reward_step import (
    INFO_ENV_REWARD,
    INFO_VALUE,
    VivaRewardProcessorStep,
    VivaRewardStepConfig,
    insert_viva_reward_step,
)

# The lerobot.rl modules that call make_processors and step_env_and_process_transition by names bound at import.
PATCHED_MODULES = ("lerobot.rl.gym_manipulator", "lerobot.rl.actor")


def with_viva_reward(make_processors: Callable, viva: VivaRewardStepConfig) -> Callable:
    """`make_processors` (lerobot's signature: env, teleop_device, cfg, device) that inserts a new ViVa
    reward step, on `device` unless the settings name one, into every env processor it makes."""
    original = getattr(make_processors, "__wrapped__", make_processors)  # never two steps

    @functools.wraps(original)
    def make_processors_with_viva(env, teleop_device, cfg, device: str = "cpu"):
        env_processor, action_processor = original(env, teleop_device, cfg, device)
        settings = viva.settings()
        settings["device"] = viva.device or device
        insert_viva_reward_step(env_processor, VivaRewardProcessorStep(**settings))
        return env_processor, action_processor

    make_processors_with_viva.viva_reward = viva
    return make_processors_with_viva


def make_processors_with_viva_reward(env, teleop_device, cfg, device: str = "cpu", *,
                                     viva: VivaRewardStepConfig):
    """lerobot's `gym_manipulator.make_processors` with the ViVa reward step inserted."""
    from lerobot.rl import gym_manipulator

    return with_viva_reward(gym_manipulator.make_processors, viva)(env, teleop_device, cfg, device)


def _lerobot_rl_modules() -> list:
    """lerobot.rl's gym_manipulator and actor, imported (the actor needs grpcio, lerobot's `hilserl` extra; without
    it only gym_manipulator is there). Every module is imported before any is patched: lerobot.rl.actor takes its
    names from gym_manipulator when it is first imported, and would keep a patched one after the restore."""
    modules = []
    for name in PATCHED_MODULES:
        try:
            modules.append(importlib.import_module(name))
        except ImportError:  # lerobot.rl.actor without grpcio
            continue
    return modules


def _replace_global(attr: str, make_replacement: Callable[[Callable], Callable]) -> Callable[[], None]:
    """Replace lerobot.rl's function `attr` where its modules look it up by one `make_replacement(lerobot's)`;
    returns a function that puts lerobot's own back."""
    modules = _lerobot_rl_modules()
    before = [getattr(module, attr) for module in modules]
    replacement = make_replacement(before[0])
    for module in modules:
        setattr(module, attr, replacement)

    def restore() -> None:
        for module, own in zip(modules, before, strict=True):
            setattr(module, attr, own)

    return restore


def patch_lerobot_rl(viva: VivaRewardStepConfig) -> Callable[[], None]:
    """Make lerobot.rl's actor and gym_manipulator build their env processor with the ViVa reward step.
    Returns a function that puts lerobot's own `make_processors` back."""
    return _replace_global("make_processors", lambda own: with_viva_reward(own, viva))


class EpisodeLog:
    """One JSON line per finished episode of lerobot's actor or gym_manipulator, appended (and flushed) to
    `path` as the episode ends, so a killed run keeps the episodes it finished: `episode`, `env_steps` (the
    run's steps so far), `length`, `env_return` (the env's own reward: the one before the ViVa step replaced it
    when the step runs), `success` (the env's reward was above 0 at some step: gym-hil's pick-cube gives 1 when
    the cube is lifted), `reward_return` (the reward the learner got), `seconds` since the log started, and under
    the ViVa step `value_first` / `value_last`: V(s', g) after the episode's first and last steps.
    lerobot's actor logs only the learner's reward per episode, which under the ViVa reward says nothing of
    success; this log is what a success curve is drawn from."""

    def __init__(self, path):
        self.path = pathlib.Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.start = time.monotonic()
        self.episode = self.env_steps = 0
        previous = self.path.read_text().splitlines() if self.path.exists() else []
        if previous:  # a resumed run goes on counting
            last = json.loads(previous[-1])
            self.episode, self.env_steps = last["episode"] + 1, last["env_steps"]
        self._reset()

    def _reset(self) -> None:
        self.length, self.env_return, self.reward_return, self.success = 0, 0.0, 0.0, False
        self.value_first = self.value_last = None

    def record(self, transition) -> None:
        reward = float(transition.get(TransitionKey.REWARD) or 0.0)
        info = transition.get(TransitionKey.INFO) or {}
        env_reward = float(info.get(INFO_ENV_REWARD, reward))
        self.length += 1
        self.env_steps += 1
        self.env_return += env_reward
        self.reward_return += reward
        self.success = self.success or env_reward > 0
        if INFO_VALUE in info:
            self.value_last = float(info[INFO_VALUE])
            self.value_first = self.value_last if self.value_first is None else self.value_first
        done = bool(transition.get(TransitionKey.DONE, False)) or bool(transition.get(TransitionKey.TRUNCATED, False))
        if done:
            line = {"episode": self.episode, "env_steps": self.env_steps, "length": self.length,
                    "env_return": self.env_return, "success": self.success, "reward_return": self.reward_return,
                    "seconds": round(time.monotonic() - self.start, 2)}
            if self.value_last is not None:
                line.update(value_first=self.value_first, value_last=self.value_last)
            with self.path.open("a") as f:
                f.write(json.dumps(line) + "\n")
            self.episode += 1
            self._reset()


def patch_episode_log(path) -> Callable[[], None]:
    """Make lerobot.rl's actor and gym_manipulator write an `EpisodeLog` to `path`, by wrapping
    `step_env_and_process_transition` where they look it up (as `patch_lerobot_rl` does `make_processors`).
    Returns a function that puts lerobot's own back."""
    episodes = EpisodeLog(path)

    def with_log(own: Callable) -> Callable:
        original = getattr(own, "__wrapped__", own)  # never two logs

        @functools.wraps(original)
        def step_and_log(*args, **kwargs):
            new_transition = original(*args, **kwargs)
            episodes.record(new_transition)
            return new_transition

        return step_and_log

    return _replace_global("step_env_and_process_transition", with_log)
