"""The ViVa reward: the one formula of the shaped reward, shared by `viva-rl` and the LeRobot
reward model `viva_icvf` (`viva_lerobot.rewards`).

Imports only torch, so the reward model does not pull in the RL stack.
"""

from __future__ import annotations

import torch

from viva_lerobot.errors import VivaError

REWARD_FORMS = ("value", "potential")
VALUE_OF = ("state", "next_state")


def viva_reward(rewards: torch.Tensor, shift: float, beta: float = 0.0, form: str = "value",
                gamma: float = 0.99, v: torch.Tensor | None = None, v_next: torch.Tensor | None = None,
                scale: float = 1.0, value_of: str = "state", masks: torch.Tensor | None = None) -> torch.Tensor:
    """The one formula of the shaped reward: scale * (r + bonus) + shift, with

    - bonus = beta * V(s, g) ("value"; with value_of="next_state", beta * V(s', g)), the paper's form;
    - bonus = beta * (gamma * V(s', g) - V(s, g)) ("potential"), its appendix ablation;
    - no bonus when no values are given (RLPD, SAC).

    The method's own AntMaze code (the ViVa authors' fork of RLPD's code) is value form, value_of=next_state,
    beta 0.001, scale 10, shift -1: (r + 0.001 * V(s', g)) * 10 - 1. With scale 1 this is r + shift + bonus.

    `masks` (0 at a true terminal, as the replay stores them): the potential of a terminal state is 0,
    beta * (gamma * mask * V(s', g) - V(s, g)), which potential-based shaping needs to leave the task's
    optimal policies unchanged (Ng et al. 1999); without masks V(s') is kept at terminals too."""
    if v is None:
        bonus = 0.0
    elif form == "value":
        bonus = beta * (v_next if value_of == "next_state" else v).to(rewards.dtype)
    else:
        nxt = v_next.to(rewards.dtype)
        if masks is not None:
            nxt = nxt * masks.to(rewards.dtype).reshape(nxt.shape)
        bonus = beta * (gamma * nxt - v.to(rewards.dtype))
    return (rewards + bonus) * scale + shift


def check_reward_form(form: str, value_of: str = "state") -> None:
    if form not in REWARD_FORMS:
        raise VivaError(f"--reward_form must be 'value' or 'potential', got {form!r}")
    if value_of not in VALUE_OF:
        raise VivaError(f"--value_of must be 'state' or 'next_state', got {value_of!r}")
