"""Online RL guided by a frozen value: the SAC-RLPD agent, its networks and its data."""

from viva_lerobot.rl.agent import (
    SACRLPD,
    SACRLPDConfig,
    actor_loss,
    critic_loss,
    critic_target,
    temperature_loss,
)
from viva_lerobot.rl.networks import CriticEnsemble, EnsembleMLP, TanhGaussianActor
from viva_lerobot.rl.replay import BATCH_KEYS, OfflineData, ReplayBuffer, sample_symmetric

__all__ = [
    "BATCH_KEYS",
    "SACRLPD",
    "CriticEnsemble",
    "EnsembleMLP",
    "OfflineData",
    "ReplayBuffer",
    "SACRLPDConfig",
    "TanhGaussianActor",
    "actor_loss",
    "critic_loss",
    "critic_target",
    "sample_symmetric",
    "temperature_loss",
]
