"""The ViVa value as a LeRobot reward model, `viva_icvf`.

Importing this package registers the choice `viva_icvf` of lerobot's `RewardModelConfig`, so
lerobot's own factory builds it:

    import viva_lerobot.rewards  # noqa: F401
    from lerobot.rewards import make_reward_model, make_reward_model_config

    cfg = make_reward_model_config("viva_icvf", value_path="outputs/icvf/run/final", goal_state=[...])
    reward_model = make_reward_model(cfg)

lerobot 0.6.1's commands load it with `--reward_model.discover_packages_path=viva_lerobot.rewards`
(lerobot's `parser.wrap` imports that package before parsing). Its automatic discovery,
`register_third_party_plugins`, only imports installed distributions named `lerobot_robot_*`,
`lerobot_camera_*`, `lerobot_teleoperator_*`, `lerobot_policy_*` or `lerobot_env_*`: there is no
reward-model prefix in 0.6.1, so it cannot find this package by itself.

Importing it also registers the processor step `viva_reward` (`reward_step.VivaRewardProcessorStep`)
in lerobot's `ProcessorStepRegistry`: the ViVa reward in lerobot.rl's env pipeline, where
gym_manipulator puts its reward classifier (`insert_viva_reward_step`), and the same reward for
an offline dataset's `next.reward` (`relabel.relabel_dataset`, `viva-relabel`).
"""

from viva_lerobot.rewards.configuration_viva_icvf import CHOICE_NAME, VivaICVFConfig
from viva_lerobot.rewards.lerobot_rl import make_processors_with_viva_reward, patch_lerobot_rl
from viva_lerobot.rewards.modeling_viva_icvf import VivaICVFRewardModel
from viva_lerobot.rewards.processor_viva_icvf import make_viva_icvf_pre_post_processors
from viva_lerobot.rewards.reward_step import (
    STEP_NAME,
    VivaRewardProcessorStep,
    VivaRewardStepConfig,
    insert_viva_reward_step,
)

__all__ = ["CHOICE_NAME", "STEP_NAME", "VivaICVFConfig", "VivaICVFRewardModel", "VivaRewardProcessorStep",
           "VivaRewardStepConfig", "insert_viva_reward_step", "make_processors_with_viva_reward",
           "make_viva_icvf_pre_post_processors", "patch_lerobot_rl"]
