"""Environment steps per second with the 48x48 camera image: the RoboVerse port against the original.

    python benchmarks/roboverse_steps.py                                  # Widow250PickTray-v0, 12 rounds of one episode each
    python benchmarks/roboverse_steps.py --env=Widow250DoubleDrawerOpenGraspNeutral-v0 --policy=drawer_open_transfer

Prints ONE JSON line. Both simulators run the same episodes: the original's scripted policy
(`--policy`, with RoboVerse's N(0, 0.1) collection noise) is run once in the original to record an
action sequence and its layout; then, in alternating rounds (so that each pair of rounds shares the
load of a busy machine), the original replays that sequence from the same seeded reset, and the port from the
same layout (`reset(options=layout)`). The two simulate the same thing (the equivalence test shows
the same trajectories), so the ratio compares implementations, not workloads. The original runs
in a worker process of its own (benchmarks/roboverse_original.py), the port in this one;
both with one thread. `steps_per_s` counts env.step calls (each one 10 physics steps, or 75 for a
gripper move, plus the 48x48 image); `reset_s` is per episode.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import draccus
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


@dataclass
class BenchConfig:
    env: str = "Widow250PickTray-v0"
    policy: str = "pickplace"  # the original's scripted policy that makes the action sequence
    steps: int = 40
    episodes: int = 1  # per round and simulator
    rounds: int = 12  # original and port alternate round by round (pairs share the machine's load)
    seed: int = 0


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def time_port(env_id: str, actions: np.ndarray, layout: dict, episodes: int) -> dict:
    import gymnasium as gym

    import viva_lerobot.envs.roboverse  # noqa: F401

    env = gym.make(f"viva/{env_id}").unwrapped
    t_reset = t_step = 0.0
    try:
        for _ in range(episodes):
            t0 = time.perf_counter()
            env.reset(options=layout)
            t1 = time.perf_counter()
            for a in actions:
                env.step(a)
            t_step += time.perf_counter() - t1
            t_reset += t1 - t0
    finally:
        env.close()
    return {"reset_s": t_reset, "step_s": t_step, "steps": episodes * len(actions), "episodes": episodes}


def summary(runs: list[dict]) -> dict:
    steps = sum(r["steps"] for r in runs)
    step_s = sum(r["step_s"] for r in runs)
    eps = sum(r["episodes"] for r in runs)
    reset_s = sum(r["reset_s"] for r in runs)
    return {"steps_per_s": round(steps / step_s, 2), "step_ms": round(1000 * step_s / steps, 2),
            "reset_s": round(reset_s / eps, 3), "episode_s": round((step_s + reset_s) / eps, 3),
            "per_round_steps_per_s": [round(r["steps"] / r["step_s"], 2) for r in runs]}


def run(cfg: BenchConfig) -> dict:
    import torch

    from roboverse_original import Original, unavailable_reason

    torch.set_num_threads(1)
    reason = unavailable_reason()
    if reason:
        raise SystemExit(f"roboverse_steps: {reason}")
    start = time.perf_counter()
    with Original() as o:
        rec = o.rollout(cfg.env, seed=cfg.seed, steps=cfg.steps, policy=cfg.policy, noise=0.1)
        actions, layout = rec["actions"], rec["layout"]
        time_port(cfg.env, actions, layout, 1)  # warm-up: imports, first mesh loads
        o.time_steps(cfg.env, actions, 1, cfg.seed)
        orig, port = [], []
        for _ in range(cfg.rounds):
            orig.append(o.time_steps(cfg.env, actions, cfg.episodes, cfg.seed))
            port.append(time_port(cfg.env, actions, layout, cfg.episodes))
    o_sum, p_sum = summary(orig), summary(port)
    return {
        "benchmark": "roboverse_steps", "env": cfg.env, "policy": cfg.policy, "steps_per_episode": len(actions),
        "episodes": cfg.episodes * cfg.rounds, "image": "48x48 RGB", "original": o_sum, "port": p_sum,
        "speedup_steps": round(p_sum["steps_per_s"] / o_sum["steps_per_s"], 3),
        "speedup_steps_median_of_rounds": round(float(np.median(
            [(o_r["step_s"] / o_r["steps"]) / (p_r["step_s"] / p_r["steps"]) for o_r, p_r in zip(orig, port)])), 3),
        "speedup_episodes": round(o_sum["episode_s"] / p_sum["episode_s"], 3),
        "cpu": cpu_model(), "load_average_1min": round(os.getloadavg()[0], 2),
        "wall_s": round(time.perf_counter() - start, 1),
    }


def main(argv: list[str] | None = None) -> None:
    cfg = draccus.parse(config_class=BenchConfig, args=argv)
    print(json.dumps(run(cfg)))


if __name__ == "__main__":
    main()
