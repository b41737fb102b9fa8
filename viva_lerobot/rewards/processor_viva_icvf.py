"""Pre/post processors of the `viva_icvf` reward model (lerobot's `PolicyProcessorPipeline`).

Pre: LeRobot batches hold images as float (C, H, W) in [0, 1]; the value's image encoders
take uint8 (H, W, 3) (they scale once, themselves), so image keys go back to uint8 channel-last;
then everything moves to the model's device. No normalisation step: the value carries its own
state normalisation (the training data's mean and std, buffers saved with it), so LeRobot's
dataset statistics (`dataset_stats`) are not applied: they would normalise twice.
Post: the (B,) reward moves to the CPU.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from lerobot.configs.types import PipelineFeatureType, PolicyFeature
from lerobot.processor import (
    DeviceProcessorStep,
    ObservationProcessorStep,
    PolicyAction,
    PolicyProcessorPipeline,
    ProcessorStepRegistry,
    policy_action_to_transition,
    transition_to_policy_action,
)

from viva_lerobot.features import is_image_key
from viva_lerobot.rewards.configuration_viva_icvf import VivaICVFConfig


def images_to_uint8(x: torch.Tensor) -> torch.Tensor:
    """A float image in [0, 1], (..., 3, H, W) or (..., H, W, 3), as uint8 (..., H, W, 3)."""
    if x.dtype != torch.uint8:
        x = (x.float() * 255.0).round_().clamp_(0, 255).to(torch.uint8)
    if x.dim() >= 3 and x.shape[-3] == 3 and x.shape[-1] != 3:
        x = x.movedim(-3, -1)
    return x


@ProcessorStepRegistry.register("viva_icvf_images_to_uint8")
@dataclass
class ImagesToUint8Step(ObservationProcessorStep):
    """Every image observation (`observation.image`, `observation.images.<camera>`) as uint8 (..., H, W, 3)."""

    def observation(self, observation: dict[str, Any]) -> dict[str, Any]:
        return {k: images_to_uint8(v) if is_image_key(k) and isinstance(v, torch.Tensor) else v
                for k, v in observation.items()}

    def transform_features(self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]
                           ) -> dict[PipelineFeatureType, dict[str, PolicyFeature]]:
        obs = features.get(PipelineFeatureType.OBSERVATION, {})
        for k, f in list(obs.items()):
            if is_image_key(k) and len(f.shape) == 3 and f.shape[0] == 3:
                obs[k] = PolicyFeature(type=f.type, shape=(f.shape[1], f.shape[2], 3))
        return features


def make_viva_icvf_pre_post_processors(
    config: VivaICVFConfig, dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
           PolicyProcessorPipeline[PolicyAction, PolicyAction]]:
    """lerobot's `make_reward_pre_post_processors` finds this by name for `type == "viva_icvf"`.
    `dataset_stats` is accepted and unused (see the module docstring)."""
    pre = PolicyProcessorPipeline(steps=[ImagesToUint8Step(), DeviceProcessorStep(device=config.device or "cpu")],
                                  name="viva_icvf_preprocessor")
    post = PolicyProcessorPipeline(steps=[DeviceProcessorStep(device="cpu")], name="viva_icvf_postprocessor",
                                   to_transition=policy_action_to_transition, to_output=transition_to_policy_action)
    return pre, post
