"""bf16 against float32 in ONE run, for each part `precision auto` decides: the state value step (the maze recipe),
the image value step (the kitchen recipe) and the RL update (RLPD's 10-critic AntMaze update, the maze sweep's
agent); prints one JSON line.

    python benchmarks/precision_compare.py --threads 1            # every part
    python benchmarks/precision_compare.py --only state_value --seconds 20

Each part builds its model twice from the same seed, one per precision, and times them in alternating short
rounds (the median of each), so a shared machine's load falls on both alike: the ratio `bf16_over_fp32` is what the
CPU gives bf16 on that work. The value steps are the trainer's own `update_step` (loss, backward, Adam, Polyak)
on a fixed batch of the recipe's shapes (the maze recipe reads 4-D states, batch 256; the kitchen recipe 64x64
frames with the d4pg encoder, batch 32), under torch's CPU autocast, which is what accelerate's bf16 does on a
CPU. Where the CPU has no bf16 arithmetic the bf16 side is emulated and the line says so (`cpu_bf16`).
What bf16 changes in results is measured by training, not here (docs/benchmarks.md, "bf16 by hardware").
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import dataclasses
import json
import time
from pathlib import Path

import draccus
import numpy as np
import torch

import perf

RECIPES = Path(__file__).resolve().parents[1] / "recipes"


class _CPUAutocast:
    """What `update_step` needs of an Accelerator, for one process on the CPU: torch's autocast in `dtype`."""

    num_processes = 1

    def __init__(self, bf16: bool):
        self.bf16 = bf16

    def autocast(self):
        return torch.autocast("cpu", dtype=torch.bfloat16) if self.bf16 else contextlib.nullcontext()

    def backward(self, loss):
        loss.backward()

    def unwrap_model(self, model):
        return model

    def clip_grad_norm_(self, params, norm):
        torch.nn.utils.clip_grad_norm_(params, norm)


def value_step(recipe: str, obs_shape: tuple[int, ...], bf16: bool):
    """The recipe's value and one update step of it on a fixed batch, as a no-argument callable."""
    from viva_lerobot.icvf.config import TrainConfig
    from viva_lerobot.icvf.model import ICVFValue
    from viva_lerobot.icvf.trainer import make_optimizer, update_step

    cfg = draccus.parse(TrainConfig, config_path=RECIPES / recipe, args=["--output_dir=unused"])
    image = len(obs_shape) == 3
    torch.manual_seed(0)
    model = ICVFValue(dataclasses.replace(cfg.model, obs_key="observation.image" if image else "observation.state",
                                          obs_shape=list(obs_shape)))
    target = copy.deepcopy(model).requires_grad_(False)
    opt = make_optimizer(model, cfg)
    b = cfg.optimizer.batch_size
    g = torch.Generator().manual_seed(1)

    def obs():
        if image:
            return torch.randint(0, 256, (b, *obs_shape), generator=g, dtype=torch.uint8)
        return torch.randn(b, *obs_shape, generator=g)

    batch = {"obs": obs(), "next_obs": obs(), "outcome": obs(), "intent": obs(),
             "reward_outcome": -torch.ones(b), "mask_outcome": torch.ones(b),
             "reward_intent": -torch.ones(b), "mask_intent": torch.ones(b)}
    acc = _CPUAutocast(bf16)
    return lambda: update_step(acc, model, target, opt, batch, cfg)


def rl_update(bf16: bool):
    """RLPD's AntMaze update (benchmarks/rl_updates.py's), as a no-argument callable."""
    import rl_updates

    g = torch.Generator().manual_seed(0)
    batches = [rl_updates.random_batch(rl_updates.BATCH * rl_updates.UTD, g) for _ in range(2)]
    _, step = rl_updates.make_viva(batches, bf16)
    return step


PARTS = {
    "state_value": ("the maze recipe's value step (recipes/icvf_pointmaze_corrupt.yaml: monolithic 2 x [512, 512, 512], "
                    "4-D state, batch 256)", lambda bf16: value_step("icvf_pointmaze_corrupt.yaml", (4,), bf16)),
    "image_value": ("the kitchen recipe's value step (recipes/icvf_franka_cpu.yaml: d4pg 64x64, 2 x [256, 256], batch 32)",
                    lambda bf16: value_step("icvf_franka_cpu.yaml", (64, 64, 3), bf16)),
    "rl_update": ("RLPD's AntMaze update (10 critics, UTD 20, [256, 256, 256], batch 256, state 29, action 8)", rl_update),
}


def rate(fn, seconds: float) -> float:
    n, start = 0, time.perf_counter()
    while True:
        fn()
        n += 1
        if time.perf_counter() - start >= seconds:
            return n / (time.perf_counter() - start)


def main(argv: list[str] | None = None) -> None:
    import sys

    sys.path.insert(0, str(Path(__file__).parent))
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seconds", type=float, default=12.0, help="measuring time per part and precision")
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--only", choices=list(PARTS), action="append")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    from viva_lerobot.precision import cpu_has_fast_bf16

    fast, why = cpu_has_fast_bf16()
    result = {**perf.cpu_report(), "threads": args.threads, "cpu_bf16": fast, "cpu_bf16_evidence": why}
    for name in args.only or PARTS:
        what, make = PARTS[name]
        fns = {"fp32": make(False), "bf16": make(True)}
        for fn in fns.values():  # warm-up
            for _ in range(3):
                fn()
        rates = {k: [] for k in fns}
        for _ in range(args.rounds):
            for k, fn in fns.items():
                rates[k].append(rate(fn, args.seconds / args.rounds))
        med = {k: float(np.median(v)) for k, v in rates.items()}
        result[name] = {"what": what, "fp32_per_s": round(med["fp32"], 2), "bf16_per_s": round(med["bf16"], 2),
                        "bf16_over_fp32": round(med["bf16"] / med["fp32"], 2)}
    print(json.dumps(result))


if __name__ == "__main__":
    main()
