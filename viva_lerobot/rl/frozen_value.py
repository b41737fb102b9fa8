"""The frozen value of a run: a value saved by viva-train, read but never trained (`FrozenValue`), and the
rewards it gives (`make_reward_fn`, `reward_fn_for`, `state_values`; the training loop's `batch_rewards`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from viva_lerobot.errors import VivaError
from viva_lerobot.rl.envs import obs_kind_of
from viva_lerobot.rl.replay import MASKS, NEXT_VALUES, REWARDS, VALUES
from viva_lerobot.rl.reward import check_reward_form, viva_reward


def run_value(cfg, device: str | None = None) -> FrozenValue | None:
    """The frozen value a run reads (`--value.path`): viva's reward term and V-PTR's encoder; None for the methods
    that read none. The one place a run's value is loaded: the run itself (rl/run_setup.py), a saved agent's
    evaluation and its trace (rl/saved_agent.py)."""
    if cfg.method not in ("viva", "vptr"):
        return None
    if cfg.value.path is None:
        raise VivaError(f"--method={cfg.method} needs a frozen value: --value.path=<viva-train output>/final")
    return FrozenValue(Path(cfg.value.path), device or cfg.device)


class FrozenValue:
    """A value saved by viva-train, frozen: V(o, g) of batches of observations, and its encoder e(o) (V-PTR)."""

    def __init__(self, path: Path, device: str = "cpu"):
        from viva_lerobot.icvf.model import ICVFValue

        if not (Path(path) / "config.json").exists():
            raise VivaError(f"{path}: not a saved value (no config.json)")
        self.model = ICVFValue.from_pretrained(path).to(device).eval()
        self.model.requires_grad_(False)
        self.key = self.model.config.obs_key
        self.kind = obs_kind_of(self.key)
        self.shape = tuple(self.model.config.obs_shape)
        self.path = Path(path)
        self._goal_cache: tuple[np.ndarray, torch.Tensor] | None = None

    def values(self, obs: np.ndarray, goal: np.ndarray, batch_size: int = 4096) -> np.ndarray:
        """V(o, g) of a batch (N, *shape), float32 (N,). The goal's encoding is kept between calls
        (one goal a run: encoded once, not again with every state at every env step)."""
        out = []
        for i in range(0, len(obs), batch_size):
            s = torch.from_numpy(np.ascontiguousarray(obs[i:i + batch_size]))
            v = self.model.value(s, goal_embedding=self.goal_embedding(goal))
            out.append(v.float().cpu().numpy())
        return np.concatenate(out).reshape(-1) if out else np.zeros(0, np.float32)

    def goal_embedding(self, goal: np.ndarray) -> torch.Tensor:
        """e(g), computed once per distinct goal and kept."""
        goal = np.asarray(goal)
        cached = self._goal_cache
        if cached is None or cached[0].shape != goal.shape or not np.array_equal(cached[0], goal):
            self._goal_cache = cached = (goal.copy(), self.model.goal_embedding(torch.as_tensor(goal)[None]))
        return cached[1]

    @torch.no_grad()
    def features(self, obs: np.ndarray, batch_size: int = 1024) -> np.ndarray:
        """The frozen encoder's e(o) of a batch (N, *shape), float32 (N, D)."""
        out = [self.model.embed(self.model._as_obs(np.ascontiguousarray(obs[i:i + batch_size]))).float().cpu().numpy()
               for i in range(0, len(obs), batch_size)]
        return np.concatenate(out)

    def training_roots(self) -> list[Path]:
        """The datasets the value was trained on, as its model card records them (empty if unknown)."""
        info = getattr(self.model, "card_info", None) or {}
        roots = []
        for d in info.get("datasets", []) or []:
            root = d.get("root") if isinstance(d, dict) else None
            if root:
                roots.append(Path(root))
        return roots


def per_frame(fn, index, key: str, chunk: int = 4096) -> np.ndarray:
    """fn applied to every frame of `key` in the index, in chunks (images are not all loaded at once)."""
    parts = [fn(index.get(key, np.arange(i, min(i + chunk, index.num_frames)))) for i in range(0, index.num_frames, chunk)]
    return np.concatenate(parts)


def state_values(value, goal: np.ndarray, states: np.ndarray, batch_size: int = 8192) -> np.ndarray:
    """V(s, g) of many states (float32), in batches under no_grad (an ICVFValue or a FrozenValue)."""
    model = value.model if isinstance(value, FrozenValue) else value
    g = torch.as_tensor(goal, dtype=torch.float32)[None]
    out = [model.value(torch.from_numpy(np.ascontiguousarray(states[i:i + batch_size])), g).float().cpu().numpy()
           for i in range(0, len(states), batch_size)]
    return np.concatenate(out).reshape(-1) if out else np.zeros(0, np.float32)


def make_reward_fn(value, goal: np.ndarray | None, beta: float, form: str, gamma: float, shift: float,
                   scale: float = 1.0, value_of: str = "state", terminal_potential: bool = True):
    """The update-time reward, computing the frozen value on the batch (`viva_reward`); the runner
    stores the values instead (`batch_rewards`), which gives the same rewards (tested).

    The returned fn takes the batch's `masks` (0 at a true terminal, as the replay stores them): with
    `terminal_potential` (viva-rl's --terminal_potential, on by default) the potential of a terminal state
    is 0, as in the training loop; masks None: no transition of the batch is terminal."""
    check_reward_form(form, value_of)
    g = None if goal is None else torch.as_tensor(goal, dtype=torch.float32)[None]

    def reward_fn(obs: torch.Tensor, next_obs: torch.Tensor, rewards: torch.Tensor,
                  masks: torch.Tensor | None = None) -> torch.Tensor:
        if value is None:
            return viva_reward(rewards, shift, scale=scale)
        v, v_next = value.value(obs, g), value.value(next_obs, g)
        return viva_reward(rewards, shift, beta, form, gamma, v, v_next, scale, value_of,
                           masks=masks if terminal_potential else None)

    return reward_fn


def reward_fn_for(cfg, value, goal: np.ndarray | None):
    """`make_reward_fn` with a run's reward settings (an RLConfig: beta, reward_form, shaping_gamma(),
    reward_shift, reward_scale, value_of, terminal_potential)."""
    return make_reward_fn(value, goal, cfg.beta, cfg.reward_form, cfg.shaping_gamma(), cfg.reward_shift,
                          cfg.reward_scale, cfg.value_of, cfg.terminal_potential)


def batch_rewards(cfg, batch: dict[str, torch.Tensor]) -> torch.Tensor:
    """The training loop's shaped rewards of a sampled batch, from the frozen values stored with its
    transitions (none: the extrinsic reward, shifted and scaled); masks 0 at true terminals."""
    return viva_reward(batch[REWARDS], cfg.reward_shift, cfg.beta, cfg.reward_form, cfg.shaping_gamma(),
                       batch.get(VALUES), batch.get(NEXT_VALUES), cfg.reward_scale, cfg.value_of,
                       masks=batch[MASKS] if cfg.terminal_potential else None)
