"""SAC-RLPD: soft actor-critic with the design choices that let it learn from prior data online.

Observations are flat states, or uint8 images (H, W, 3): then the agent is DrQ-RLPD
(`viva_lerobot.rl.pixels`): random shifts of observations and next observations, a conv trunk that
the critic's loss trains, the actor on the trunk's features with the gradient stopped.

One `update` call is one environment step's worth of learning (Ball et al. 2023): the batch holds
`batch_size * utd_ratio` transitions, the critic takes `utd_ratio` steps on consecutive slices
of it (a fresh random subset of target heads for each step's min, a Polyak update after each),
then the actor and the temperature take ONE step each on the last slice.

The losses are small pure functions below (`critic_target`, `critic_loss`, `actor_loss`,
`temperature_loss`) so a reader can check each against the paper in one place.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields

import numpy as np
import torch
from torch import nn

from viva_lerobot.errors import VivaError
from viva_lerobot.precision import normalize as normalize_precision
from viva_lerobot.precision import resolve as resolve_precision
from viva_lerobot.rl.networks import CriticEnsemble, TanhGaussianActor
from viva_lerobot.rl.pixels import PixelConfig, PixelEncoders, random_shift
from viva_lerobot.rl.replay import ACTION_CLIP, ACTIONS, MASKS, NEXT_OBSERVATIONS, OBSERVATIONS, REWARDS

# A reward hook: (observations, next_observations, rewards) -> shaped rewards, all (B, ...) tensors.
RewardFn = Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]


@dataclass
class SACRLPDConfig:
    num_critics: int = 10  # E: the critic ensemble's size
    critic_subset: int = 2  # K: heads in the target's min (1 for antmaze and pixel tasks)
    hidden_dims: tuple[int, ...] = (256, 256)  # (256, 256, 256) for antmaze
    lr: float = 3e-4  # Adam, the same for actor, critic and temperature
    gamma: float = 0.99
    tau: float = 0.005  # Polyak rate of the target critics, applied after every critic step
    init_temperature: float = 1.0
    target_entropy: float | None = None  # None: -|A| / 2
    backup_entropy: bool = True  # subtract gamma * mask * alpha * log pi(a'|s') in the target (off for antmaze)
    utd_ratio: int = 1  # G: critic steps per env step (20 for antmaze)
    batch_size: int = 256  # per critic step; an update consumes batch_size * utd_ratio transitions
    action_clip: float = ACTION_CLIP  # prior-data actions are clipped to +-this (replay.OfflineData)
    # The critics' inner hidden layers: auto (bf16 only where the hardware has it, viva_lerobot.precision)
    # | no (float32) | bf16. Weights stay float32 either way.
    precision: str = "auto"
    # The initial weights and the noise generator (actions, critic subsets, shifts). None: the library default 0
    # for an agent made directly; viva-rl derives it from --seed (rl/seeding.py) unless --agent.seed is given.
    seed: int | None = None
    pixels: PixelConfig = field(default_factory=PixelConfig)  # the encoder, for image observations
    # Linear layers' init: orthogonal (this toolkit's default, a measured departure: rl/networks.py) | xavier
    # (the reference code's).
    init: str = "orthogonal"

    def __post_init__(self):
        self.precision = normalize_precision(self.precision, "agent.precision")
        if self.precision == "fp16":
            raise VivaError("agent.precision=fp16 is not supported: use auto, no or bf16")

    @classmethod
    def antmaze(cls, **overrides) -> SACRLPDConfig:
        """RLPD's antmaze settings (the ViVa paper's AntMaze table too): UTD 20, three 256 layers, K = 1, no
        backup entropy."""
        settings = {"utd_ratio": 20, "hidden_dims": (256, 256, 256), "critic_subset": 1, "backup_entropy": False}
        return cls(**{**settings, **overrides})

    @classmethod
    def pixels_cog(cls, **overrides) -> SACRLPDConfig:
        """The ViVa paper's table for COG RoboVerse and FrankaKitchen: Q ensemble 2, UTD 1,
        init temperature 0.1, backup entropy on, (256, 256), batch 256, the D4PG encoder, latent 50."""
        settings = {"num_critics": 2, "critic_subset": 2, "utd_ratio": 1, "init_temperature": 0.1,
                    "backup_entropy": True, "hidden_dims": (256, 256), "batch_size": 256}
        return cls(**{**settings, **overrides})


# --------------------------------------------------------------------------- the losses
def critic_target(next_q: torch.Tensor, rewards: torch.Tensor, masks: torch.Tensor,
                  next_log_probs: torch.Tensor, gamma: float, alpha: torch.Tensor,
                  backup_entropy: bool) -> torch.Tensor:
    """y = r + gamma * mask * min_k Qbar_k(s', a') [- gamma * mask * alpha * log pi(a'|s')].

    next_q: (K, B), the K sampled target heads at (s', a'), a' ~ pi(s').
    """
    target = rewards + gamma * masks * next_q.min(dim=0).values
    if backup_entropy:
        target = target - gamma * masks * alpha * next_log_probs
    return target


def critic_loss(q: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean over heads and batch of (Q_k(s, a) - y)^2; q: (E, B), target: (B,)."""
    return (q - target).pow(2).mean()


def actor_loss(log_probs: torch.Tensor, q: torch.Tensor, alpha: torch.Tensor) -> torch.Tensor:
    """mean(alpha * log pi(a|s) - mean_k Q_k(s, a)), a ~ pi(s): the mean over ALL heads, not the min."""
    return (alpha * log_probs - q.mean(dim=0)).mean()


def temperature_loss(log_alpha: torch.Tensor, entropy: torch.Tensor, target_entropy: float) -> torch.Tensor:
    """alpha * (H - H_target): descending it raises alpha when the entropy is below the target."""
    return log_alpha.exp() * (entropy - target_entropy)


# --------------------------------------------------------------------------- the agent
class SACRLPD:
    """The learner; `act` for env stepping, `update` for one env step's worth of learning."""

    def __init__(self, obs_dim: int | tuple[int, ...], action_dim: int, cfg: SACRLPDConfig | None = None,
                 device: str | torch.device = "cpu"):
        """obs_dim: a state's size, or an image's shape (H, W, 3) for DrQ-RLPD on uint8 pixels."""
        self.cfg = cfg = cfg or SACRLPDConfig()
        if not 1 <= cfg.critic_subset <= cfg.num_critics:
            raise ValueError(f"critic_subset must be in [1, {cfg.num_critics}], got {cfg.critic_subset}")
        shape = (obs_dim,) if isinstance(obs_dim, int) else tuple(int(d) for d in obs_dim)
        self.image_shape = shape if len(shape) == 3 else None
        if self.image_shape is None and len(shape) != 1:
            raise ValueError(f"observations must be flat states (D,) or images (H, W, 3), got shape {shape}")
        self.obs_dim = shape[0] if self.image_shape is None else shape
        self.action_dim = action_dim
        self.device = torch.device(device)
        self.precision = resolve_precision(cfg.precision, self.device, "agent.precision")
        seed = 0 if cfg.seed is None else int(cfg.seed)
        self.generator = torch.Generator(self.device).manual_seed(seed)  # action noise, subsets, shifts
        with torch.random.fork_rng(devices=[]):  # seeded initial weights, global RNG left alone
            torch.manual_seed(seed)
            self.encoders = PixelEncoders(self.image_shape, cfg.pixels).to(self.device) if self.image_shape else None
            feat_dim = cfg.pixels.latent_dim if self.image_shape else shape[0]
            self.actor = TanhGaussianActor(feat_dim, action_dim, cfg.hidden_dims, cfg.init).to(self.device)
            hidden_dtype = torch.bfloat16 if self.precision.is_bf16 else torch.float32
            self.critic = CriticEnsemble(feat_dim, action_dim, cfg.hidden_dims, cfg.num_critics,
                                         hidden_dtype, cfg.init).to(self.device)
        self.target_critic = copy.deepcopy(self.critic).requires_grad_(False)
        # The target critic's own Polyak-averaged trunk and head (as in RLPD's code); not the actor's head.
        self.target_encoders = (nn.ModuleDict({"trunk": copy.deepcopy(self.encoders.trunk),
                                               "critic_head": copy.deepcopy(self.encoders.critic_head)})
                                .requires_grad_(False) if self.encoders is not None else None)
        self.log_alpha = nn.Parameter(torch.tensor(float(np.log(cfg.init_temperature)), device=self.device))
        self.target_entropy = cfg.target_entropy if cfg.target_entropy is not None else -action_dim / 2

        actor_params = list(self.actor.parameters())
        critic_params = list(self.critic.parameters())
        target_params = list(self.target_critic.parameters())
        if self.encoders is not None:
            actor_params += list(self.encoders.actor_head.parameters())
            critic_params += list(self.encoders.trunk.parameters()) + list(self.encoders.critic_head.parameters())
            target_params += (list(self.target_encoders["trunk"].parameters())
                              + list(self.target_encoders["critic_head"].parameters()))
        self.actor_opt = _adam(actor_params, cfg.lr)
        self.critic_opt = _adam(critic_params, cfg.lr)
        self.temperature_opt = _adam([self.log_alpha], cfg.lr)
        self._critic_params = critic_params  # Polyak pairs: target_params[i] tracks critic_params[i]
        self._target_params = target_params

    # ----------------------------------------------------------------------- features of observations
    @property
    def is_pixel(self) -> bool:
        return self.image_shape is not None

    def critic_features(self, obs: torch.Tensor) -> torch.Tensor:
        """What the critic reads: the state, or critic_head(trunk(image)) (both trained by the critic loss)."""
        return obs if self.encoders is None else self.encoders.critic_head(self.encoders.trunk(obs))

    def target_features(self, obs: torch.Tensor) -> torch.Tensor:
        """What the target critic reads: the state, or its own averaged trunk and head."""
        if self.encoders is None:
            return obs
        return self.target_encoders["critic_head"](self.target_encoders["trunk"](obs))

    def actor_features(self, obs: torch.Tensor, trunk_features: torch.Tensor | None = None) -> torch.Tensor:
        """What the actor reads: the state, or actor_head(trunk(image)) with the trunk's gradient stopped."""
        if self.encoders is None:
            return obs
        if trunk_features is None:
            with torch.no_grad():
                trunk_features = self.encoders.trunk(obs)
        return self.encoders.actor_head(trunk_features.detach())

    # ----------------------------------------------------------------------- acting
    @property
    def alpha(self) -> torch.Tensor:
        return self.log_alpha.detach().exp()

    @torch.no_grad()
    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """Action(s) for one observation (a state or a uint8 image) or a batch of them, as float32 numpy."""
        if self.is_pixel:
            x = torch.as_tensor(np.asarray(obs, dtype=np.uint8), device=self.device)
            single = x.dim() == 3
        else:
            x = torch.as_tensor(np.asarray(obs), dtype=torch.float32, device=self.device)
            single = x.dim() == 1
        x = x[None] if single else x
        feats = self.actor_features(x)
        actions = self.actor.deterministic(feats) if deterministic else self.actor.sample(feats, self.generator)[0]
        actions = actions.float().cpu().numpy()
        return actions[0] if single else actions

    # ----------------------------------------------------------------------- one step of each loss
    @torch.no_grad()
    def q_values(self, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Q(s, a) of a batch of state observations and actions, averaged over the critic ensemble (N,)."""
        o = torch.as_tensor(np.asarray(obs), dtype=torch.float32, device=self.device)
        a = torch.as_tensor(np.asarray(actions), dtype=torch.float32, device=self.device)
        return self.critic(self.critic_features(o), a, param_grads=False).float().mean(0).cpu().numpy()

    def draw_subset(self) -> torch.Tensor | None:
        """K distinct target heads for the min, drawn anew at every critic step (None: all heads)."""
        if self.cfg.critic_subset == self.cfg.num_critics:
            return None
        perm = torch.randperm(self.cfg.num_critics, generator=self.generator, device=self.device)
        return perm[: self.cfg.critic_subset]

    @torch.no_grad()
    def compute_critic_target(self, rewards, masks, next_obs, next_actions, next_log_probs,
                              members: torch.Tensor | None) -> torch.Tensor:
        next_q = self.target_critic(self.target_features(next_obs), next_actions, members)
        return critic_target(next_q, rewards, masks, next_log_probs, self.cfg.gamma, self.alpha,
                             self.cfg.backup_entropy)

    def critic_step(self, obs, actions, rewards, masks, next_obs, next_actions, next_log_probs) -> torch.Tensor:
        members = self.draw_subset()
        target = self.compute_critic_target(rewards, masks, next_obs, next_actions, next_log_probs, members)
        loss = critic_loss(self.critic(self.critic_features(obs), actions), target)
        self.critic_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.critic_opt.step()
        # Polyak: Qbar <- (1 - tau) * Qbar + tau * Q, after every critic step.
        torch._foreach_lerp_(self._target_params, self._critic_params, self.cfg.tau)
        return loss.detach()

    def compute_actor_loss(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The actor loss and the policy's entropy estimate -mean(log pi) (detached)."""
        if self.is_pixel:  # one trunk pass for both: the actor's head trains, the critic's features do not
            with torch.no_grad():
                trunk = self.encoders.trunk(obs)
                critic_feats = self.encoders.critic_head(trunk)
            actions, log_probs = self.actor.sample(self.actor_features(obs, trunk), self.generator)
        else:
            critic_feats = obs
            actions, log_probs = self.actor.sample(obs, self.generator)
        q = self.critic(critic_feats, actions, param_grads=False)  # the actor step trains only the actor
        return actor_loss(log_probs, q, self.alpha), -log_probs.detach().mean()

    def actor_step(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        loss, entropy = self.compute_actor_loss(obs)
        self.actor_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.actor_opt.step()
        return loss.detach(), entropy

    def temperature_step(self, entropy: torch.Tensor) -> torch.Tensor:
        loss = temperature_loss(self.log_alpha, entropy, self.target_entropy)
        self.temperature_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.temperature_opt.step()
        return loss.detach()

    # ----------------------------------------------------------------------- one env step of learning
    def update(self, batch: dict[str, torch.Tensor], reward_fn: RewardFn | None = None,
               return_metrics: bool = False) -> dict[str, float]:
        """G critic steps on G slices of the batch, then one actor and one temperature step.

        batch: `observations`, `actions`, `rewards`, `next_observations`, `masks` with
        batch_size * utd_ratio rows (see replay.sample_symmetric). `reward_fn`, when given,
        shapes the rewards at update time (e.g. the ViVa term from a frozen value); it is applied
        once to the whole batch, the same as per slice since the value is frozen. Metrics are
        turned into Python floats only when `return_metrics` is set (no per-step sync otherwise).
        """
        cfg = self.cfg
        b = {k: v.to(self.device, non_blocking=True) for k, v in batch.items()}
        obs, actions, next_obs = b[OBSERVATIONS], b[ACTIONS], b[NEXT_OBSERVATIONS]
        rewards, masks = b[REWARDS].float().reshape(-1), b[MASKS].float().reshape(-1)
        n = cfg.batch_size
        if rewards.shape[0] != n * cfg.utd_ratio:
            raise ValueError(f"batch has {rewards.shape[0]} rows, expected batch_size * utd_ratio = "
                             f"{n} * {cfg.utd_ratio}")
        if reward_fn is not None:
            with torch.no_grad():
                rewards = reward_fn(obs, next_obs, rewards).float().reshape(-1)
        if self.is_pixel and cfg.pixels.shift_pad > 0:  # DrQ: independent shifts for obs and next obs
            obs = random_shift(obs, cfg.pixels.shift_pad, self.generator)
            next_obs = random_shift(next_obs, cfg.pixels.shift_pad, self.generator)

        # a' ~ pi(s') for all G slices in one pass: the actor does not change during the critic steps.
        with torch.no_grad():
            next_actions, next_log_probs = self.actor.sample(self.actor_features(next_obs), self.generator)

        critic_losses = []
        for i in range(cfg.utd_ratio):  # UTD: G critic steps on G consecutive slices
            s = slice(i * n, (i + 1) * n)
            critic_losses.append(self.critic_step(obs[s], actions[s], rewards[s], masks[s], next_obs[s],
                                                  next_actions[s], next_log_probs[s]))
        last = slice((cfg.utd_ratio - 1) * n, cfg.utd_ratio * n)
        actor_loss_value, entropy = self.actor_step(obs[last])  # ONE actor step on the last slice
        temp_loss_value = self.temperature_step(entropy)  # ONE temperature step on the last slice

        if not return_metrics:
            return {}
        return {
            "critic_loss": torch.stack(critic_losses).mean().item(),
            "actor_loss": actor_loss_value.item(),
            "temperature_loss": temp_loss_value.item(),
            "temperature": self.alpha.item(),
            "entropy": entropy.item(),
            "reward_mean": rewards.mean().item(),
        }

    # ----------------------------------------------------------------------- checkpoints
    def state_dict(self) -> dict:
        """Tensors and plain types only: a tensor tree (viva_lerobot/tensor_tree.py) saves it without pickle."""
        return {
            "config": asdict(self.cfg),
            "obs_dim": self.obs_dim if not self.is_pixel else list(self.image_shape),
            "action_dim": self.action_dim,
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "target_critic": self.target_critic.state_dict(),
            "log_alpha": self.log_alpha.detach().clone(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "temperature_opt": self.temperature_opt.state_dict(),
            "generator": self.generator.get_state(),
            **({"encoders": self.encoders.state_dict(), "target_encoders": self.target_encoders.state_dict()}
               if self.is_pixel else {}),
        }

    def load_state_dict(self, state: dict) -> None:
        mine = self.obs_dim if not self.is_pixel else list(self.image_shape)
        theirs = state["obs_dim"] if isinstance(state["obs_dim"], int) else list(state["obs_dim"])
        if (theirs, state["action_dim"]) != (mine, self.action_dim):
            raise ValueError(f"checkpoint is for dims {(theirs, state['action_dim'])}, "
                             f"agent has {(mine, self.action_dim)}")
        if self.is_pixel:
            self.encoders.load_state_dict(state["encoders"])
            self.target_encoders.load_state_dict(state["target_encoders"])
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.target_critic.load_state_dict(state["target_critic"])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self.temperature_opt.load_state_dict(state["temperature_opt"])
        self.generator.set_state(state["generator"])

    @classmethod
    def from_state_dict(cls, state: dict, device: str | torch.device = "cpu") -> SACRLPD:
        known = {f.name for f in fields(SACRLPDConfig)}
        config = {k: v for k, v in state["config"].items() if k in known}
        config["hidden_dims"] = tuple(config["hidden_dims"])
        if isinstance(config.get("pixels"), dict):
            config["pixels"] = PixelConfig(**config["pixels"])
        obs_dim = state["obs_dim"] if isinstance(state["obs_dim"], int) else tuple(state["obs_dim"])
        agent = cls(obs_dim, state["action_dim"], SACRLPDConfig(**config), device)
        agent.load_state_dict(state)
        return agent


def _adam(params, lr: float) -> torch.optim.Adam:
    """Adam with the fused kernel where this torch has it for the device, else the foreach one."""
    params = list(params)
    try:
        return torch.optim.Adam(params, lr=lr, fused=True)
    except (RuntimeError, TypeError):
        return torch.optim.Adam(params, lr=lr, foreach=True)
