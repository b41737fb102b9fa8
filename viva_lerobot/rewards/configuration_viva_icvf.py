"""`viva_icvf`: the config of the ViVa reward model, a choice of LeRobot's `RewardModelConfig`.

Registered under the choice name `viva_icvf` when this module is imported (by
`import viva_lerobot.rewards`, or by any lerobot command given
`--reward_model.discover_packages_path=viva_lerobot.rewards`). The file layout follows what
lerobot 0.6.1's factory expects of a third-party reward model: the config class `<Name>Config`
in `configuration_<x>.py`, the model `<Name>RewardModel` in `modeling_<x>.py` and
`make_<type>_pre_post_processors` in `processor_<x>.py`.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

from lerobot.configs.rewards import RewardModelConfig

import viva_lerobot.rl.reward as R
from viva_lerobot.errors import VivaError
from viva_lerobot.files import read_json_object
from viva_lerobot.rl.reward import check_reward_form, check_reward_numbers

CHOICE_NAME = "viva_icvf"


@dataclass
class GoalSettings:
    """The goal g of V(s, g), one of: `goal_state` (a state vector), `goal_image` (an image file), or a frame
    of a LeRobot dataset (`goal_dataset_root` / `goal_dataset_repo_id`, `goal_episode`, `goal_frame`).
    The one place of these settings: the `viva_icvf` reward model's config and the `viva_reward` step's
    (`VivaRewardStepConfig`) both inherit them, under the same names."""

    goal_state: list[float] | None = None
    goal_image: str | None = None
    # Preprocessing of `goal_image` before it is resized to the value's frame size (0: off): set
    # them to the video converter's --source.resize_short / --source.crop for a value trained on
    # a converted video dataset, so the goal image looks like its frames.
    goal_image_resize_short: int = 0
    goal_image_crop: int = 0
    goal_dataset_root: str | None = None
    goal_dataset_repo_id: str | None = None
    goal_episode: int = 0
    goal_frame: int = -1  # frame inside the episode; negative: from its end (-1: the last frame)

    def goal_settings(self) -> dict:
        """The goal settings by name (what a `viva_icvf` config is made with)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(GoalSettings)}

    def goal_sources(self) -> list[str]:
        """The goal options that are set (at most one)."""
        dataset = self.goal_dataset_root is not None or self.goal_dataset_repo_id is not None
        return [name for name, on in (("goal_state", self.goal_state is not None),
                                      ("goal_image", self.goal_image is not None),
                                      ("goal_dataset", dataset)) if on]


@RewardModelConfig.register_subclass(CHOICE_NAME)
@dataclass
class VivaICVFConfig(RewardModelConfig, GoalSettings):
    """The ViVa reward r + shift + beta * V(s, g) ("value") or r + shift + beta * (gamma * V(s', g) - V(s, g))
    ("potential", `viva_lerobot.rl.reward.viva_reward`) of a frozen value trained by `viva-train`.

    The value: `value_path`, a folder written by `viva-train` (`<output_dir>/final`) or a hub id.
    The goal g, one of: `goal_state` (a state vector), `goal_image` (an image file), or a frame of a
    LeRobot dataset (`goal_dataset_root` / `goal_dataset_repo_id`, `goal_episode`, `goal_frame`).
    """

    value_path: str | None = None
    # The batch key the value reads; None: the key it was trained on (its config's obs_key).
    obs_key: str | None = None
    # The formula's settings; their defaults are viva-rl's (viva_lerobot.rl.reward.DEFAULT_*).
    beta: float = R.DEFAULT_BETA
    reward_form: str = R.DEFAULT_REWARD_FORM  # "value" | "potential" (`viva_lerobot.rl.reward.REWARD_FORMS`)
    gamma: float = R.DEFAULT_GAMMA  # the discount of the potential form
    # r: the batch's reward column; None: the value term alone. LeRobot's processor fills a
    # missing `next.reward` with 0, so a batch without rewards gets the value term alone too.
    reward_key: str | None = "next.reward"
    reward_shift: float = R.DEFAULT_REWARD_SHIFT  # added to every reward
    # The potential form reads s' this many frames after s: LeRobot's dataset stacks [s, s'] on
    # dim 1 through `observation_delta_indices` (lerobot.datasets.factory.resolve_delta_timestamps).
    next_frame_offset: int = 1
    # The goal: GoalSettings' fields (goal_state, goal_image, goal_dataset_*, goal_episode, goal_frame).
    # Written by save_pretrained: the value's architecture (so a saved reward model needs no
    # value_path) and a flag that the goal is a buffer in model.safetensors.
    value_config_json: str | None = None
    goal_in_weights: bool = False

    def check(self) -> None:
        """The settings' consistency; run by the model, not in __post_init__: lerobot's
        `make_reward_model_config` turns any error in a config's constructor into "Reward model type
        'viva_icvf' is not available", which would hide what is wrong."""
        check_reward_form(self.reward_form)
        check_reward_numbers("viva_icvf: ", beta=self.beta, gamma=self.gamma, reward_shift=self.reward_shift)
        if self.next_frame_offset < 1:
            raise VivaError(f"viva_icvf: next_frame_offset must be >= 1, got {self.next_frame_offset}")
        sources = self.goal_sources()
        if len(sources) > 1:
            raise VivaError(f"viva_icvf: give one goal, got {sources}")

    @property
    def observation_delta_indices(self) -> list | None:
        return [0, self.next_frame_offset] if self.reward_form == "potential" else None

    def value_model_config(self) -> dict | None:
        """The value's config.json: from value_config_json, else read from a local value_path."""
        if self.value_config_json:
            return json.loads(self.value_config_json)
        if self.value_path and (Path(self.value_path) / "config.json").is_file():
            return read_json_object(Path(self.value_path) / "config.json", "the value cannot be loaded")
        return None

    def validate_features(self) -> None:
        key = self.obs_key or (self.value_model_config() or {}).get("obs_key")
        if self.input_features and key is not None and key not in self.input_features:
            raise VivaError(f"viva_icvf reads {key!r} but the input features are {sorted(self.input_features)}")
