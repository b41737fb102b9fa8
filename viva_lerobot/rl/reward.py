"""The ViVa reward: the one formula of the shaped reward, shared by `viva-rl` and the LeRobot
reward model `viva_icvf` (`viva_lerobot.rewards`).

Imports only torch, so the reward model does not pull in the RL stack.
"""

from __future__ import annotations

import torch

from viva_lerobot.errors import VivaError

REWARD_FORMS = ("value", "potential")


def viva_reward(rewards: torch.Tensor, shift: float, beta: float = 0.0, form: str = "value",
                gamma: float = 0.99, v: torch.Tensor | None = None, v_next: torch.Tensor | None = None) -> torch.Tensor:
    """The one formula of the shaped reward: r + shift, plus beta * V(s, g) ("value") or
    beta * (gamma * V(s', g) - V(s, g)) ("potential") when values are given."""
    r = rewards + shift
    if v is None:
        return r
    if form == "value":
        return r + beta * v.to(r)
    return r + beta * (gamma * v_next.to(r) - v.to(r))


def check_reward_form(form: str) -> None:
    if form not in REWARD_FORMS:
        raise VivaError(f"--reward_form must be 'value' or 'potential', got {form!r}")
