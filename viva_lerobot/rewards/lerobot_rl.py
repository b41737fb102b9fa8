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
from collections.abc import Callable

from viva_lerobot.rewards.reward_step import (
    VivaRewardProcessorStep,
    VivaRewardStepConfig,
    insert_viva_reward_step,
)

# The lerobot.rl modules that call make_processors by a name bound at their import.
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


def patch_lerobot_rl(viva: VivaRewardStepConfig) -> Callable[[], None]:
    """Make lerobot.rl's actor and gym_manipulator build their env processor with the ViVa reward step.
    Returns a function that puts lerobot's own `make_processors` back. The actor needs grpcio
    (lerobot's `hilserl` extra); without it only gym_manipulator is patched."""
    undo = []
    wrapper = None
    modules = []
    # Import every module before patching any: lerobot.rl.actor takes `make_processors` from gym_manipulator
    # by name when it is first imported, and would keep a patched one after `restore`.
    for name in PATCHED_MODULES:
        try:
            modules.append(importlib.import_module(name))
        except ImportError:  # lerobot.rl.actor without grpcio
            continue
    for module in modules:
        before = module.make_processors
        wrapper = wrapper or with_viva_reward(before, viva)  # one function, lerobot's own inside
        module.make_processors = wrapper
        undo.append((module, before))

    def restore() -> None:
        for module, before in undo:
            module.make_processors = before

    return restore
