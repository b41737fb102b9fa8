"""`viva_reward`: the ViVa reward as a step of LeRobot's env processor pipeline (lerobot.rl).

    import viva_lerobot.rewards  # registers the step "viva_reward" (and the reward model viva_icvf)
    from lerobot.rl.gym_manipulator import make_processors, make_robot_env
    from viva_lerobot.rewards.reward_step import VivaRewardProcessorStep, insert_viva_reward_step

    env, teleop = make_robot_env(cfg.env)
    env_processor, action_processor = make_processors(env, teleop, cfg.env, device)
    insert_viva_reward_step(env_processor, VivaRewardProcessorStep(
        value_path="outputs/icvf/run/final", goal_image="goal.png", beta=0.5, reward_form="potential"))

Written like lerobot 0.6.1's `RewardClassifierProcessorStep` (lerobot/processor/hil_processor.py)
and placed where gym_manipulator's `make_processors` puts that step: after the time limit, the
gripper penalty and the classifier, before `AddBatchDimensionProcessorStep`. Each env transition
(s, a, r, s') reaches the pipeline with the observation s' (the observation s came with the
previous transition); the step computes V(s', g) with the frozen value of a `viva_icvf` reward
model (built by lerobot's own `make_reward_model`, so every goal it supports works here: a state,
an image file, a frame of a LeRobot dataset, or the goal saved in a `viva_icvf` reward model
folder), remembers it for the next transition, and replaces the transition's reward r by the
toolkit's one formula, `viva_lerobot.rl.reward.viva_reward` (what viva-rl computes):

    value form:     scale * (r + beta * V(x, g)) + shift,  x = s (value_of="state") or s'
    potential form: scale * (r + beta * (gamma * m * V(s', g) - V(s, g))) + shift,
                    m = 0 where the transition ends the episode by termination (terminal_potential)

State per episode: the previous V. `DataProcessorPipeline.reset()` (which lerobot.rl's
`reset_and_build_transition` calls before processing an episode's first observation) clears it,
and so does a transition that is done or truncated. The first observation of an episode has no
transition into it: its reward is left as it is (lerobot.rl never uses it).

Serialisation: `get_config()` holds every setting (JSON), so `DataProcessorPipeline.save_pretrained`
/ `from_pretrained` rebuild the step through `ProcessorStepRegistry` (the package must be imported
first, as for any third-party step); the value itself is read again from `value_path` /
`pretrained_path` (a saved `viva_icvf` reward model carries its goal in its weights). The per-episode
V is not state to save (`state_dict()` is empty), as for lerobot's time-limit step.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from typing import Any

import torch
from lerobot.configs.types import PipelineFeatureType, PolicyFeature
from lerobot.processor import (
    AddBatchDimensionProcessorStep,
    DataProcessorPipeline,
    EnvTransition,
    ProcessorStep,
    ProcessorStepRegistry,
    TransitionKey,
)

import viva_lerobot.rl.reward as R
from viva_lerobot import cameras
from viva_lerobot.device import default_device
from viva_lerobot.errors import VivaError
from viva_lerobot.rewards.configuration_viva_icvf import CHOICE_NAME, GoalSettings, VivaICVFConfig
from viva_lerobot.rewards.processor_viva_icvf import images_to_uint8
from viva_lerobot.rl.reward import check_reward_form, check_reward_numbers, viva_reward

log = logging.getLogger(__name__)

STEP_NAME = "viva_reward"
# What the step adds to the transition's info (lerobot.rl's actor logs info, the learner never reads it).
INFO_VALUE = "viva_value"  # V(s', g) of the transition's observation
INFO_ENV_REWARD = "viva_env_reward"  # the reward before the ViVa reward replaced it


@dataclass
class VivaRewardStepConfig(GoalSettings):
    """The settings of the ViVa reward step (the `--viva_reward.*` flags of `viva-hilserl`, the
    `--reward.*` flags of `viva-relabel`). The value and its goal are those of the `viva_icvf` reward
    model (`VivaICVFConfig`, same names); the formula's settings are viva-rl's (`viva_reward`)."""

    # The value: a folder written by viva-train (<output_dir>/final), or (pretrained_path) a saved
    # viva_icvf reward model (its goal inside) or a value folder.
    value_path: str | None = None
    pretrained_path: str | None = None
    obs_key: str | None = None  # the observation the value reads; None: the key it was trained on
    # The goal, at most one (none: the goal saved in a reward model at pretrained_path): GoalSettings' fields.
    # The formula (viva_lerobot.rl.reward.viva_reward): scale * (r + bonus) + shift; the defaults are viva-rl's
    # and the reward model's (viva_lerobot.rl.reward.DEFAULT_*).
    beta: float = R.DEFAULT_BETA
    reward_form: str = R.DEFAULT_REWARD_FORM  # "value" | "potential"
    gamma: float = R.DEFAULT_GAMMA  # the potential form's discount: set it to the agent's (SAC discount)
    reward_shift: float = R.DEFAULT_REWARD_SHIFT
    reward_scale: float = R.DEFAULT_REWARD_SCALE
    # The value form adds V(s) ("state") or V(s') ("next_state"), as viva-rl's --value_of.
    value_of: str = R.DEFAULT_VALUE_OF
    terminal_potential: bool = R.DEFAULT_TERMINAL_POTENTIAL  # a terminal state's potential is 0 (viva-rl's)
    # The value's device; None: the pipeline's (make_processors' device), else the GPU when there is one
    # (cuda, else mps), else cpu (viva_lerobot.device).
    device: str | None = None

    def check_settings(self) -> None:
        """The form and the formula's numbers (finite; gamma in [0, 1]), before any value is loaded."""
        check_reward_form(self.reward_form, self.value_of)
        check_reward_numbers("--viva_reward.", beta=self.beta, gamma=self.gamma, reward_scale=self.reward_scale,
                             reward_shift=self.reward_shift)

    def settings(self) -> dict[str, Any]:
        """Every setting, JSON-serialisable (what get_config and provenance records hold)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(VivaRewardStepConfig)}

    def reward_model_config(self, device: str | None = None) -> VivaICVFConfig:
        """The `viva_icvf` reward model config of the value and goal, through lerobot's factory."""
        from lerobot.rewards import make_reward_model_config

        if self.value_path is None and self.pretrained_path is None:
            raise VivaError("viva_reward needs value_path=<viva-train output_dir>/final, or pretrained_path= a saved "
                            "viva_icvf reward model")
        goal = self.goal_settings()
        return make_reward_model_config(
            CHOICE_NAME, value_path=self.value_path, pretrained_path=self.pretrained_path, obs_key=self.obs_key,
            beta=self.beta, reward_form=self.reward_form, gamma=self.gamma, reward_shift=self.reward_shift,
            device=device or self.device or default_device(), **goal)

    def build_reward_model(self, device: str | None = None):
        """The `viva_icvf` reward model (lerobot's `make_reward_model`), in eval mode."""
        from lerobot.rewards import make_reward_model

        import viva_lerobot.rewards.modeling_viva_icvf  # noqa: F401  (the class lerobot's factory looks up)

        return make_reward_model(self.reward_model_config(device)).eval()


@ProcessorStepRegistry.register(STEP_NAME)
@dataclass
class VivaRewardProcessorStep(VivaRewardStepConfig, ProcessorStep):
    """Replaces each env transition's reward by the ViVa reward (see the module docstring).

    `reward_model`: a built `VivaICVFRewardModel` to use instead of building one from the settings
    (then the value and goal settings should still name it, for get_config)."""

    reward_model: Any = None

    def __post_init__(self):
        self.check_settings()
        if self.reward_model is None:
            self.reward_model = self.build_reward_model()
        self._prev_v: torch.Tensor | None = None

    # --- the reward -----------------------------------------------------------------------------
    def __call__(self, transition: EnvTransition) -> EnvTransition:
        new_transition = transition.copy()
        observation = new_transition.get(TransitionKey.OBSERVATION)
        if observation is None:
            return new_transition
        key = self.reward_model.obs_key
        if not cameras.has(observation, key):
            raise VivaError(f"viva_reward: the value reads {key!r} but the observation has {sorted(observation)}; "
                            "set obs_key, or place the step after the observation processors")
        if cameras.is_composite(key):  # several cameras: each as uint8 (H, W, 3), then side by side
            frames = cameras.read({k: images_to_uint8(torch.as_tensor(observation[k])) for k in cameras.split(key)}, key)
        else:
            frames = observation[key]
        v_next = self.reward_model.frame_values(frames).float().cpu()
        if v_next.numel() != 1:
            raise VivaError(f"viva_reward: one env at a time (lerobot.rl runs one); {key!r} holds {v_next.numel()} "
                            "observations")
        done = _flag(new_transition.get(TransitionKey.DONE, False))
        truncated = _flag(new_transition.get(TransitionKey.TRUNCATED, False))
        info = dict(new_transition.get(TransitionKey.INFO) or {})
        info[INFO_VALUE] = float(v_next)
        v, self._prev_v = self._prev_v, (None if done or truncated else v_next)
        if v is None:  # the episode's first observation: no transition into it
            new_transition[TransitionKey.INFO] = info
            return new_transition
        reward = new_transition.get(TransitionKey.REWARD, 0.0)
        r = torch.as_tensor(reward if reward is not None else 0.0, dtype=torch.float32).reshape(-1)
        if r.numel() != 1:
            raise VivaError(f"viva_reward: the transition's reward has {r.numel()} values for one env")
        masks = torch.tensor([0.0 if done else 1.0]) if self.terminal_potential else None
        shaped = viva_reward(r, self.reward_shift, self.beta, self.reward_form, self.gamma, v, v_next,
                             self.reward_scale, self.value_of, masks)
        info[INFO_ENV_REWARD] = float(r)
        new_transition[TransitionKey.INFO] = info
        # lerobot.rl's transitions carry the reward as a Python float (the env's, the classifier's):
        # keep a tensor reward a tensor of its shape.
        new_transition[TransitionKey.REWARD] = (shaped.reshape(torch.as_tensor(reward).shape).to(reward.dtype)
                                                if isinstance(reward, torch.Tensor) else float(shaped))
        return new_transition

    def reset(self) -> None:
        """A new episode: forget the previous V."""
        self._prev_v = None

    # --- serialisation --------------------------------------------------------------------------
    def get_config(self) -> dict[str, Any]:
        return self.settings()

    def transform_features(self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]
                           ) -> dict[PipelineFeatureType, dict[str, PolicyFeature]]:
        return features


def _flag(x) -> bool:
    return bool(torch.as_tensor(x).any()) if x is not None else False


def insert_viva_reward_step(env_processor: DataProcessorPipeline, step: VivaRewardProcessorStep
                            ) -> DataProcessorPipeline:
    """Put `step` into an env processor made by lerobot's `make_processors` where that function puts
    the reward classifier: just before `AddBatchDimensionProcessorStep` (after the observation
    processors, the time limit, the gripper penalty and the classifier, whose success reward the
    ViVa reward then includes), or at the end of a pipeline without one. Returns the pipeline."""
    steps = list(env_processor.steps)
    if any(isinstance(s, VivaRewardProcessorStep) for s in steps):
        raise VivaError("the env processor already has a viva_reward step")
    at = next((i for i, s in enumerate(steps) if isinstance(s, AddBatchDimensionProcessorStep)), len(steps))
    steps.insert(at, step)
    env_processor.steps = steps
    return env_processor

