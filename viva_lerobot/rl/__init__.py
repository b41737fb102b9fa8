"""Online RL guided by a frozen value: the SAC-RLPD agent, its networks and its data; a saved agent (the hub's
folder format) loads with `SACRLPDPolicy.from_pretrained(path)` (rl/hub_policy.py), its agent as `.agent`."""

from viva_lerobot.rl.agent import (
    SACRLPD,
    SACRLPDConfig,
    actor_loss,
    critic_loss,
    critic_target,
    temperature_loss,
)
from viva_lerobot.rl.hub_policy import SACRLPDPolicy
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
    "SACRLPDPolicy",
    "TanhGaussianActor",
    "actor_loss",
    "critic_loss",
    "critic_target",
    "sample_symmetric",
    "temperature_loss",
]
