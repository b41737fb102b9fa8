"""DreamerV2 (sheeprl, `viva-rl --method=dreamerv2`) speed on a toolkit task: gradient steps and env steps per second.

Runs the real adapter (rl/dreamer.py) for `--random_steps` env steps of random actions, then `--policy_steps`
of the agent with sheeprl's training at its replay ratio (0.2 gradient steps per env step, plus the
pretraining steps of the size), and reads sheeprl's own timers from its TensorBoard log:
`Time/sps_train` (gradient steps per second of training time) and `Time/sps_env_interaction` (env steps per
second of acting, the policy's forward pass included). Prints one JSON line, with what a run of
`--budget` env steps would take at these rates (gradient steps at the replay ratio, env steps, and the
evaluation episodes not counted).

    python benchmarks/dreamer_steps.py --size tiny                 # the tests' world model
    python benchmarks/dreamer_steps.py --size paper --random_steps 50 --policy_steps 10 --pretrain 1  # minutes here
    python benchmarks/dreamer_steps.py --size paper --device cuda --policy_steps 500
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def read_scalars(log_dir: Path) -> dict:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    out = {}
    for ev in log_dir.glob("**/events.out.tfevents.*"):
        acc = EventAccumulator(str(ev.parent))
        acc.Reload()
        for tag in acc.Tags().get("scalars", []):
            out[tag] = [(s.step, s.value) for s in acc.Scalars(tag)]
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="roboverse", choices=["roboverse", "franka_hinge", "franka_slide"])
    p.add_argument("--size", default="tiny")
    p.add_argument("--random_steps", type=int, default=100)
    p.add_argument("--policy_steps", type=int, default=100)
    p.add_argument("--budget", type=int, default=6000, help="env steps of the run to project (the CPU recipes': 6000)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--pretrain", type=int, default=None, help="pretraining gradient steps (default: the size's)")
    p.add_argument("--out", default=None, help="run folder (default: a temporary one)")
    a = p.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    import torch

    from viva_lerobot.precision import cpu_info
    from viva_lerobot.rl.config import RLConfig
    from viva_lerobot.rl.dreamer import SIZES
    from viva_lerobot.rl.envs import FrankaKitchenEnvConfig, RoboverseEnvConfig
    from viva_lerobot.rl.runner import run

    torch.set_num_threads(a.threads)
    env = (RoboverseEnvConfig(policy_obs="image") if a.env == "roboverse"
           else FrankaKitchenEnvConfig(task=a.env.split("_")[1], policy_obs="image"))
    steps = a.random_steps + a.policy_steps
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(a.out or tmp) / "run"
        cfg = RLConfig(method="dreamerv2", env=env, steps=steps, start_training=a.random_steps, eval_freq=steps,
                       eval_episodes=1, output_dir=out, torch_threads=a.threads, device=a.device, progress=False)
        cfg.dreamer.size = a.size
        if a.pretrain is not None:
            cfg.dreamer.overrides = [f"algo.per_rank_pretrain_steps={a.pretrain}"]
        result = run(cfg)
        tb = read_scalars(out / "sheeprl")

    def last(tag):
        return tb[tag][-1][1] if tag in tb else None

    grad_steps = result["history"][-1]["gradient_steps"]
    sps_train, sps_env = last("Time/sps_train"), last("Time/sps_env_interaction")
    ratio = 0.2  # sheeprl's dreamer_v2 algo.replay_ratio (no size changes it)
    pretrain = next((int(o.split("=")[1]) for o in SIZES[a.size] if "pretrain_steps" in o), 100)
    hours = None
    if sps_train and sps_env:
        hours = ((a.budget * ratio + pretrain) / sps_train + a.budget / sps_env) / 3600
    print(json.dumps({
        "benchmark": "dreamer_steps", "env": a.env, "size": a.size, "device": a.device, "threads": a.threads,
        "cpu": cpu_info()[0], "machine": platform.node(), "load_avg_1m": round(os.getloadavg()[0], 2),
        "env_steps": steps, "gradient_steps": grad_steps,
        "gradient_steps_per_s": None if sps_train is None else round(sps_train, 4),
        "env_steps_per_s": None if sps_env is None else round(sps_env, 2),
        "run_wall_s": result["wall_s"], f"projected_hours_{a.budget}_steps": None if hours is None else round(hours, 2),
    }))


if __name__ == "__main__":
    main()
