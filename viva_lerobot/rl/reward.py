"""The ViVa reward: the one formula of the shaped reward, shared by `viva-rl` and the LeRobot
reward model `viva_icvf` (`viva_lerobot.rewards`).

Imports only torch, so the reward model does not pull in the RL stack.
"""

from __future__ import annotations

import torch

from viva_lerobot.errors import VivaError

REWARD_FORMS = ("value", "potential")
VALUE_OF = ("state", "next_state")

# The formula's defaults, the same wherever it is configured: viva-rl (RLConfig: --beta, ...; the potential
# form's gamma is the agent's discount, --agent.gamma, whose default is this gamma), the LeRobot reward model
# viva_icvf (VivaICVFConfig) and the viva_reward processor step (VivaRewardStepConfig, viva-relabel and
# viva-hilserl). They are viva-rl's, which every run in results/ used:
# - the value form with V of the state, unscaled: r + beta * V(s, g), the paper's form as it writes it;
# - beta 0.01: the method's AntMaze code uses 0.001 with a value of discount 0.999, whose values span about
#   1 / (1 - 0.999) = 1000; the toolkit's default value discount is 0.99 (span about 100), so 0.01 weighs the
#   value term the same (docs/training.md, recipes/sweep_pointmaze_corrupt.yaml);
# - shift -1: the method's (rlpd.md, AntMaze), 0 at the goal and -1 elsewhere, as the ICVF reward itself.
# The method's whole AntMaze form is --reward_form=value --value_of=next_state --beta=0.001 --reward_scale=10
# --reward_shift=-1 (with a value of discount 0.999: recipes/rl_antmaze_large_corrupt.yaml).
DEFAULT_REWARD_FORM = "value"
DEFAULT_BETA = 0.01
DEFAULT_GAMMA = 0.99
DEFAULT_REWARD_SCALE = 1.0
DEFAULT_REWARD_SHIFT = -1.0
DEFAULT_VALUE_OF = "state"
DEFAULT_TERMINAL_POTENTIAL = True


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


def check_reward_numbers(prefix: str = "--", **numbers: float | None) -> None:
    """The formula's numbers where they enter (viva-rl, the reward model, the processor step, viva-relabel): each
    finite (a NaN beta made every relabelled reward NaN), and `gamma` / `potential_gamma` in [0, 1]. None: unset."""
    import math

    for name, x in numbers.items():
        if x is None:
            continue
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(float(x)):
            raise VivaError(f"{prefix}{name} must be a finite number, got {x!r}")
        if name in ("gamma", "potential_gamma") and not 0.0 <= float(x) <= 1.0:
            raise VivaError(f"{prefix}{name} is a discount and must be in [0, 1], got {x!r}")


def check_reward_form(form: str, value_of: str = "state") -> None:
    if form not in REWARD_FORMS:
        raise VivaError(f"--reward_form must be 'value' or 'potential', got {form!r}")
    if value_of not in VALUE_OF:
        raise VivaError(f"--value_of must be 'state' or 'next_state', got {value_of!r}")
