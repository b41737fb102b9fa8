"""JSRL (Uchendu et al. 2023): a guide policy acts for the first h steps of each training episode,
then the learner acts to the end; every transition goes to the learner's replay buffer.

- The guide: behaviour cloning on the prior data (states, or images through a small conv trunk).
- The guide's horizon H: how long the guide's episodes run, measured by rolling the guide out
  (the median episode length of `horizon_episodes` rollouts: the time limit where it never
  succeeds), or given (`--jsrl.horizon`).
- The curriculum: n stages h = H, H - H/n, ..., 0. After each evaluation of the COMBINED policy
  (guide for h steps, then the learner), the mean of its last `window` scores is compared with the
  best such mean so far: once the window is full, h moves one stage shorter when the mean is above
  `tolerance` times the best (strictly: a curriculum whose scores are all 0, a guide that never
  succeeds, moves once, when its first window fills, and then waits for a real score). This is the
  rule of Uchendu et al.'s code (a rolling mean over the last 5 evaluations, a move when it beats the
  previous best less a tolerance; their tolerance t is this one's 1 - t). The random-switching variant
  (`random`) draws h uniformly in [0, H] for each episode instead.
- What the tables report is the learner alone (h = 0), as the paper does.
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
    stages: int = 10  # n: the curriculum's number of steps from H down to 0
    tolerance: float = 0.9  # move on when the window's mean combined score is > tolerance * the best mean so far
    window: int = 5  # evaluations of the combined policy averaged (the reference code's rolling_mean_n)
    random: bool = False  # draw h uniformly per episode instead of the curriculum
    horizon: int | None = None  # H; None: measured by rolling the guide out
    horizon_episodes: int = 5  # guide rollouts that measure H


class BCPolicy(nn.Module):
    """A deterministic policy a = tanh(MLP(x)); x is the normalised state, or a conv trunk's features."""

    def __init__(self, obs_shape: tuple[int, ...], action_dim: int, hidden: tuple[int, ...]):
        super().__init__()
        self.image = len(obs_shape) == 3
        if self.image:
            from viva_lerobot.rl.pixels import ConvTrunk, LatentHead, PixelConfig

            pc = PixelConfig()
            trunk = ConvTrunk(tuple(obs_shape), pc)
            self.encoder = nn.Sequential(trunk, LatentHead(trunk.out_dim, pc.latent_dim))
            d = pc.latent_dim
        else:
            self.encoder = None
            d = obs_shape[0]
        layers = []
        for h in hidden:
            layers += [nn.Linear(d, h), nn.ReLU()]
            d = h
        self.net = nn.Sequential(*layers, nn.Linear(d, action_dim), nn.Tanh())
        dim = 1 if self.image else obs_shape[0]
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("std", torch.ones(dim))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        if self.image:
            return self.net(self.encoder(obs))
        return self.net((obs - self.mean) / self.std)

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        x = torch.as_tensor(np.asarray(obs)) if self.image else torch.as_tensor(obs, dtype=torch.float32)
        return self(x[None])[0].numpy()


def train_bc(observations: np.ndarray | None, actions: np.ndarray, cfg: JSRLConfig, seed: int = 0,
             frames: tuple | None = None) -> BCPolicy:
    """Deterministic behaviour cloning (MSE on tanh outputs) on the prior data: states (`observations`)
    or images (`frames` = (frame array, frame index of each transition))."""
    gen = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    act = torch.as_tensor(np.clip(actions, -0.999, 0.999), dtype=torch.float32)
    if frames is not None:
        frame_array, rows = frames
        pi = BCPolicy(tuple(frame_array.shape[1:]), act.shape[1], cfg.bc_hidden)

        def batch(i):
            idx = rows[i.numpy()]
            return torch.from_numpy(np.ascontiguousarray(frame_array[np.sort(idx)][np.argsort(np.argsort(idx))]))
    else:
        obs = torch.as_tensor(observations, dtype=torch.float32)
        pi = BCPolicy((obs.shape[1],), act.shape[1], cfg.bc_hidden)
        pi.mean.copy_(obs.mean(0))
        pi.std.copy_(obs.std(0).clamp_min(1e-3))

        def batch(i):
            return obs[i]
    opt = torch.optim.Adam(pi.parameters(), lr=cfg.bc_lr)
    for _ in range(cfg.bc_steps):
        i = torch.randint(0, len(act), (256,), generator=gen)
        loss = ((pi(batch(i)) - act[i]) ** 2).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    return pi.eval()


def guide_horizon(env, guide_fn, episode_length: int, episodes: int, seed: int = 0) -> int:
    """H: the median length of the guide's own episodes (the time limit where it never finishes)."""
    lengths = []
    for e in range(max(1, episodes)):
        obs, _ = env.reset(seed=seed + e)
        t = 0
        while True:
            obs, _, term, trunc, _ = env.step(guide_fn(obs))
            t += 1
            if term or trunc:
                break
        lengths.append(t)
    return int(min(episode_length, np.median(lengths)))


class Curriculum:
    """h over training: H, H - H/n, ..., 0, one stage shorter each time the combined policy holds up."""

    def __init__(self, cfg: JSRLConfig, horizon: int, rng: np.random.Generator):
        self.cfg, self.horizon, self.rng = cfg, int(horizon), rng
        self.stage = 0
        self.best: float | None = None  # the best windowed mean of the combined score so far
        self.recent: list[float] = []  # the last `window` combined scores

    @property
    def h(self) -> int:
        return int(round(self.horizon * (1 - self.stage / self.cfg.stages)))

    def episode_h(self) -> int:
        return int(self.rng.integers(0, self.horizon + 1)) if self.cfg.random else self.h

    def on_eval(self, combined_score: float) -> None:
        """After an evaluation of the combined policy (guide for h steps, then the learner)."""
        if self.cfg.random or self.stage >= self.cfg.stages:
            return
        self.recent = [*self.recent, float(combined_score)][-max(1, self.cfg.window):]
        if len(self.recent) < max(1, self.cfg.window):
            return
        mean = float(np.mean(self.recent))
        if self.best is None or mean > self.cfg.tolerance * self.best:
            self.stage += 1
            self.best = mean if self.best is None else max(self.best, mean)

    def state(self) -> dict:
        return {"stage": self.stage, "best": self.best, "horizon": self.horizon, "recent": self.recent}

    def load(self, state: dict) -> None:
        self.stage = int(state["stage"])
        self.best = None if state["best"] is None else float(state["best"])
        self.horizon = int(state.get("horizon", self.horizon))
        self.recent = [float(x) for x in state.get("recent", [])]
