"""A run's figures: `metrics.json` (`write_run_metrics`, viva-rl's agents and the DreamerV2 adapter alike;
viva-sweep reads it) and the figures read off an evaluation history (`halfway`, `steps_to`)."""

from __future__ import annotations

import json
import os
from pathlib import Path

from viva_lerobot.rl.config import RLConfig


def steps_to(history: list[dict], threshold: float = 0.8, key: str = "success") -> int | None:
    for h in history:
        if h[key] >= threshold:
            return int(h["step"])
    return None


def halfway(history: list[dict], steps: int, key: str = "success") -> float | None:
    """The evaluation figure at half the budget (the last evaluation at or before it)."""
    before = [h for h in history if h["step"] <= steps // 2]
    return before[-1][key] if before else None


def write_run_metrics(out: Path, cfg: RLConfig, history: list[dict], wall_s: float, precision: str,
                      goal: str | None, **extra) -> dict:
    """The one `metrics.json` of a run (viva-rl's agents and the DreamerV2 adapter alike; viva-sweep
    reads it): the final and halfway figures of both success and return, written atomically. `cpu` and
    `torch_threads` say what the wall-clock was measured on (the CPU model changes between machines); viva-rl
    adds `wall_s_complete` (false where a resumed checkpoint had no time, so wall_s counts from the resume) and
    `seeds` (each random part's seed); `seeding` is the seeding version (rl/seeding.py) the run was made with."""
    import torch

    from viva_lerobot.precision import cpu_info
    from viva_lerobot.rl.seeding import SEEDING_VERSION

    result = {
        "method": cfg.method, "seed": cfg.seed, "steps": cfg.steps, "metric": cfg.env.metric, "env": cfg.env.type,
        "final_success": history[-1]["success"], "final_return": history[-1]["return"],
        "halfway_success": halfway(history, cfg.steps, "success"),
        "halfway_return": halfway(history, cfg.steps, "return"),
        "steps_to_0.8": steps_to(history, 0.8),
        "history": history, "wall_s": round(wall_s, 1), "precision": precision, "goal": goal,
        "cpu": cpu_info()[0], "torch_threads": torch.get_num_threads(), "seeding": SEEDING_VERSION, **extra,
    }
    tmp = out / "metrics.json.tmp"
    tmp.write_text(json.dumps(result, indent=2))
    os.replace(tmp, out / "metrics.json")
    return result


def halfway_success(history: list[dict], steps: int) -> float | None:
    return halfway(history, steps, "success")
