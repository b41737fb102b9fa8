"""ICVF training steps per second, with and without the data pipeline; prints ONE JSON line.

Two settings, each run through the trainer's own `update_step` (loss, backward, Adam, Polyak):
- state: the maze recipe (recipes/icvf_antmaze.yaml): monolithic, 2 heads of [512, 512, 512],
  batch 256, a 29-D state like AntMaze; synthetic episodes of 1000 frames held in memory.
- image: IMPALA encoder, 64x64 uint8 frames, batch 64, 2 heads of [256, 256], crop padding 4.
- kitchen: the kitchen value recipe (recipes/icvf_franka_cpu.yaml): d4pg 16-32-64-64, 64x64, batch 32, crop 4.

"without pipeline" feeds one fixed batch that is already on the device; "with pipeline" feeds
the trainer's BatchStream (sampler + frame fetch + crop) through its DataLoader, as `train`
does. pipeline_fraction = 1 - with / without: the share of a step the pipeline costs.

roofline_fraction (benchmarks/perf.py): the step's matrix products alone (the same shapes, counted
from the model: target encoder and heads, online forward and backward), run back to back in the
same process and threads, against the whole step on the fixed batch; both timed in alternating
rounds. 1.0 would be a step doing nothing but its matmuls at the rate the matmul library reaches
on those shapes. The products run in float32, and in bf16 too where `precision auto` picks bf16;
the fraction is against the step's own precision. The line carries the CPU's name and flags.

    python benchmarks/icvf_throughput.py --mixed_precision bf16   # both settings, bf16 autocast
    python benchmarks/icvf_throughput.py --only state --num_workers 1 --threads 1
    python benchmarks/icvf_throughput.py --threads 1 --seconds 4 --roofline_rounds 3 --roofline_seconds 1

The reference code (icvf_release, JAX) is measured outside this project, in its own environment, on the
same machine and hour (docs/benchmarks.md, "How close to the machine's limit"): on an AMD EPYC (AVX2, 2026-12-17)
6.81 and 5.00 state steps/s at one thread against this project's 6.78 and 6.71; earlier on an AMX Xeon
38-43 at two threads. Those are figures of other runs, so the JSON line does not carry them.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import os
import time
from pathlib import Path

import draccus
import numpy as np
import torch

import perf
from viva_lerobot.features import OBS_IMAGE, OBS_STATE
from viva_lerobot.icvf.batches import BatchStream, batch_to_device, make_loader
from viva_lerobot.icvf.config import ImpalaEncoderConfig, MonolithicConfig, OptimizerConfig, TrainConfig
from viva_lerobot.icvf.data import ArrayIndex
from viva_lerobot.icvf.model import ICVFValue
from viva_lerobot.icvf.sampler import ICVFSampler
from viva_lerobot.icvf.trainer import make_optimizer, update_step

RECIPES = Path(__file__).resolve().parents[1] / "recipes"


def state_setting(num_frames: int) -> tuple[TrainConfig, ArrayIndex]:
    cfg = draccus.parse(TrainConfig, config_path=RECIPES / "icvf_antmaze.yaml", args=["--output_dir=unused"])
    rng = np.random.default_rng(0)
    obs = rng.standard_normal((num_frames, 29), dtype=np.float32)
    dones = np.arange(num_frames) % 1000 == 999
    return cfg, ArrayIndex({OBS_STATE: obs}, dones, name="synthetic-antmaze")


def image_setting(num_frames: int) -> tuple[TrainConfig, ArrayIndex]:
    cfg = draccus.parse(TrainConfig, config_path=RECIPES / "icvf_video_cpu.yaml", args=["--output_dir=unused"])
    cfg.model = MonolithicConfig(encoder=ImpalaEncoderConfig(), hidden_dims=[256, 256])
    cfg.optimizer = OptimizerConfig(lr=3e-4, eps=1.5e-4, batch_size=64)
    frames = np.random.default_rng(0).integers(0, 256, size=(num_frames, 64, 64, 3), dtype=np.uint8)
    dones = np.arange(num_frames) % 100 == 99
    return cfg, ArrayIndex({OBS_IMAGE: frames}, dones, name="synthetic-video")


def kitchen_setting(num_frames: int) -> tuple[TrainConfig, ArrayIndex]:
    """The kitchen value recipe (recipes/icvf_franka_cpu.yaml) as it trains: d4pg 16-32-64-64, 64x64, batch 32,
    crop padding 4."""
    cfg = draccus.parse(TrainConfig, config_path=RECIPES / "icvf_franka_cpu.yaml", args=["--output_dir=unused"])
    frames = np.random.default_rng(0).integers(0, 256, size=(num_frames, 64, 64, 3), dtype=np.uint8)
    dones = np.arange(num_frames) % 50 == 49
    return cfg, ArrayIndex({OBS_IMAGE: frames}, dones, name="synthetic-kitchen")


def measure(cfg: TrainConfig, index: ArrayIndex, seconds: float, num_workers: int, rounds: int = 4,
            roofline_rounds: int = 5, roofline_seconds: float = 1.0) -> dict:
    from accelerate import Accelerator
    from accelerate.state import AcceleratorState

    from viva_lerobot.precision import resolve

    AcceleratorState._reset_state()
    precision = resolve(cfg.mixed_precision, "cuda" if torch.cuda.is_available() else "cpu")
    accelerator = Accelerator(mixed_precision=precision.name)
    obs_key = index.keys[0]
    obs_shape = list(index.get(obs_key, np.array([0])).shape[1:])
    torch.manual_seed(0)
    model = ICVFValue(dataclasses.replace(cfg.model, obs_key=obs_key, obs_shape=obs_shape))
    target = copy.deepcopy(model).requires_grad_(False)
    model.to(accelerator.device)
    target.to(accelerator.device)
    optimizer = make_optimizer(model, cfg)
    model, optimizer = accelerator.prepare(model, optimizer)
    sampler = ICVFSampler(index.dones, cfg.icvf)
    stream = BatchStream(index, sampler, obs_key, cfg.optimizer.batch_size, seed=0, crop_padding=cfg.crop_padding)

    def run(next_batch, duration: float) -> float:
        n, start = 0, time.perf_counter()
        while time.perf_counter() - start < duration:
            update_step(accelerator, model, target, optimizer, next_batch(), cfg)
            n += 1
        return n / (time.perf_counter() - start)

    fixed = batch_to_device(stream.batch_at(1), accelerator.device)
    batches = iter(make_loader(stream, num_workers, pin_memory=accelerator.device.type == "cuda"))
    def from_pipeline():
        return batch_to_device(next(batches), accelerator.device)

    for _ in range(5):  # warm-up
        update_step(accelerator, model, target, optimizer, from_pipeline(), cfg)
    # Alternate the two modes in short rounds and take medians: on a shared machine the load
    # changes over time, and both modes should see the same conditions.
    without, with_pipeline = [], []
    for _ in range(rounds):
        without.append(run(lambda: fixed, seconds / rounds))
        with_pipeline.append(run(from_pipeline, seconds / rounds))
    without, with_pipeline = float(np.median(without)), float(np.median(with_pipeline))
    # The pipeline alone, in this process: what one batch costs to sample, fetch and crop.
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < min(seconds, 2.0):
        stream.batch_at(n)
        n += 1
    pipeline_batches_per_s = n / (time.perf_counter() - start)
    # The roofline: the step on the fixed batch against its own matrix products.
    gemms = perf.icvf_step_gemms(accelerator.unwrap_model(model), cfg.optimizer.batch_size)
    roofline = perf.measure_roofline(
        lambda: update_step(accelerator, model, target, optimizer, fixed, cfg), gemms,
        step_dtype=torch.bfloat16 if precision.is_bf16 else torch.float32, device=accelerator.device,
        rounds=roofline_rounds, seconds_per_round=roofline_seconds)
    return {
        "roofline": roofline,
        "steps_per_s": with_pipeline,
        "steps_per_s_no_pipeline": without,
        "pipeline_fraction": max(0.0, 1.0 - with_pipeline / without),
        "pipeline_batches_per_s": pipeline_batches_per_s,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=12.0, help="measuring time per setting and mode")
    # 0: the pipeline runs in the training process; on 2 cores a worker process competes with the
    # two compute threads (measured: state pipeline_fraction 0.02 inline, 0.21 with one worker).
    parser.add_argument("--num_workers", type=int, default=0, help="DataLoader worker processes")
    # auto: bf16 only where the hardware has it (viva_lerobot.precision), as the trainer does.
    parser.add_argument("--mixed_precision", default="auto", choices=["auto", "no", "bf16"])
    parser.add_argument("--threads", type=int, default=None, help="torch intra-op threads (default: torch's)")
    parser.add_argument("--only", choices=["state", "image", "kitchen"], default=None)
    parser.add_argument("--roofline_rounds", type=int, default=5, help="alternating rounds of step and products")
    parser.add_argument("--roofline_seconds", type=float, default=1.0, help="seconds per round and callable")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)

    from viva_lerobot.precision import resolve

    device = "cuda" if torch.cuda.is_available() else "cpu"
    chosen = resolve(args.mixed_precision, device)
    result: dict = {"device": device, **perf.cpu_report(), "mixed_precision": chosen.label,
                    "precision_reason": chosen.reason}
    for name, setting, frames in (("state", state_setting, 200_000), ("image", image_setting, 5_000),
                                  ("kitchen", kitchen_setting, 5_000)):
        if args.only and args.only != name:
            continue
        cfg, index = setting(frames)
        cfg.mixed_precision = args.mixed_precision
        workers = args.num_workers
        r = measure(cfg, index, args.seconds, workers, roofline_rounds=args.roofline_rounds,
                    roofline_seconds=args.roofline_seconds)
        result[f"{name}_steps_per_s"] = round(r["steps_per_s"], 2)
        result[f"{name}_steps_per_s_no_pipeline"] = round(r["steps_per_s_no_pipeline"], 2)
        result[f"{name}_pipeline_fraction"] = round(r["pipeline_fraction"], 3)
        result[f"{name}_pipeline_batches_per_s"] = round(r["pipeline_batches_per_s"], 1)
        result[f"{name}_num_workers"] = workers
        result[f"{name}_roofline_fraction"] = r["roofline"]["roofline_fraction"]
        result[f"{name}_roofline"] = r["roofline"]
    fractions = [v for k, v in result.items() if k.endswith("_pipeline_fraction")]
    result["pipeline_fraction"] = max(fractions) if fractions else None
    result["load_avg_1min_end"] = round(os.getloadavg()[0], 2)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
