"""JSRL's guide: a behaviour-cloned policy from the prior data that acts for the first h steps.

The horizon h follows a curriculum: it starts at the episode length and drops by one stage each
time the learner's evaluation success holds up (at least `tolerance` times the best seen at
the stage before), down to 0; or it is drawn at random per episode (`random`).
Evaluation always uses h = 0 (the learner alone).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn


@dataclass
class JSRLConfig:
    bc_steps: int = 3000
    bc_hidden: tuple[int, ...] = (256, 256)
    bc_lr: float = 1e-3
    stages: int = 10  # the curriculum's number of horizons between the episode length and 0
    tolerance: float = 0.9
    random: bool = False  # draw h uniformly per episode instead of the curriculum


class BCPolicy(nn.Module):
    def __init__(self, obs_dim: int, action_dim: int, hidden: tuple[int, ...]):
        super().__init__()
        layers, d = [], obs_dim
        for h in hidden:
            layers += [nn.Linear(d, h), nn.ReLU()]
            d = h
        self.net = nn.Sequential(*layers, nn.Linear(d, action_dim), nn.Tanh())
        self.register_buffer("mean", torch.zeros(obs_dim))
        self.register_buffer("std", torch.ones(obs_dim))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net((obs - self.mean) / self.std)

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        return self(torch.as_tensor(obs, dtype=torch.float32)[None])[0].numpy()


def train_bc(observations: np.ndarray, actions: np.ndarray, cfg: JSRLConfig, seed: int = 0) -> BCPolicy:
    """Deterministic behaviour cloning (MSE on tanh outputs) on the prior data."""
    gen = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    obs = torch.as_tensor(observations, dtype=torch.float32)
    act = torch.as_tensor(np.clip(actions, -0.999, 0.999), dtype=torch.float32)
    pi = BCPolicy(obs.shape[1], act.shape[1], cfg.bc_hidden)
    pi.mean.copy_(obs.mean(0))
    pi.std.copy_(obs.std(0).clamp_min(1e-3))
    opt = torch.optim.Adam(pi.parameters(), lr=cfg.bc_lr)
    for _ in range(cfg.bc_steps):
        i = torch.randint(0, len(obs), (256,), generator=gen)
        loss = ((pi(obs[i]) - act[i]) ** 2).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    return pi.eval()


class Curriculum:
    def __init__(self, cfg: JSRLConfig, horizon: int, rng: np.random.Generator):
        self.cfg, self.horizon, self.rng = cfg, horizon, rng
        self.stage = 0
        self.best = 0.0

    @property
    def h(self) -> int:
        return int(round(self.horizon * (1 - self.stage / self.cfg.stages)))

    def episode_h(self) -> int:
        return int(self.rng.integers(0, self.horizon + 1)) if self.cfg.random else self.h

    def on_eval(self, success: float) -> None:
        """Move to a shorter guide horizon when the learner's success holds up."""
        if self.cfg.random or self.stage >= self.cfg.stages:
            return
        if success > 0 and success >= self.cfg.tolerance * self.best:
            self.stage += 1
        self.best = max(self.best, success)

    def state(self) -> dict:
        return {"stage": self.stage, "best": self.best}

    def load(self, state: dict) -> None:
        self.stage, self.best = int(state["stage"]), float(state["best"])
