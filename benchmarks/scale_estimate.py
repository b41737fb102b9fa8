"""The scale of Ego4D pre-training on paper, from figures measured small on this machine.

    python benchmarks/scale_estimate.py                  # measures, then extrapolates; one JSON line
    python benchmarks/scale_estimate.py --repeat=4 --icvf_steps=3

Measured here (each figure in the JSON under "measured"):
- conversion throughput per core: `benchmarks/video_convert.py`'s conversion of the shared real videos
  at the recipe's settings (5 fps sampling, short side 256, crop 224, 128x128 stored, AV1), source
  frames decoded per second per core;
- decode-and-cache throughput: building the trainer's uint8 frame cache (`EpisodeIndex.frames`) of that
  dataset with lerobot's decoder, frames per second;
- the ICVF image step of `recipes/icvf_ego4d.yaml` (ResNet-v2-26, 128x128, batch 64, float32 here)
  on random frames, steps per second on this CPU.
Extrapolated (under "extrapolated"): frames and bytes of the whole corpus at the recipe's settings,
the core-hours and node count to convert it, the cache's size, and the CPU time of the method's
pre-training budget (1M steps of batch 64; the method: 1.5 days on a v4 TPU, about 7.7 steps/s).
The shared videos are small (176x144 to 640x272); Ego4D's 1080p decodes several times slower, so the
conversion figure is a lower bound on the cost (the JSON says so).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

EGO4D_HOURS = 3000  # Ego4D's size, rounded down (Grauman et al. 2022: 3,670 hours)
SOURCE_FPS = 30  # Ego4D's canonical frame rate
SAMPLED_FPS = 5  # the recipe's sampling
FRAME_BYTES = 128 * 128 * 3
PRETRAIN_STEPS = 1_000_000
TPU_DAYS = 1.5


def cache_throughput(dataset: Path, cache: Path) -> float:
    from viva_lerobot.data.index import EpisodeIndex

    index = EpisodeIndex([dataset], cache_dir=cache, progress=False)
    start = time.perf_counter()
    frames = index.frames("observation.image")
    return len(frames) / (time.perf_counter() - start)


def icvf_image_steps_per_s(steps: int) -> float:
    import copy
    import dataclasses

    import draccus
    import torch

    from viva_lerobot.icvf.config import TrainConfig
    from viva_lerobot.icvf.loss import icvf_loss, polyak_update
    from viva_lerobot.icvf.model import ICVFValue
    from viva_lerobot.icvf.trainer import make_optimizer

    cfg = draccus.parse(TrainConfig, config_path=ROOT / "recipes" / "icvf_ego4d.yaml", args=["--output_dir=unused"])
    model = ICVFValue(dataclasses.replace(cfg.model, obs_key="observation.image", obs_shape=[128, 128, 3]))
    target = copy.deepcopy(model).requires_grad_(False)
    opt = make_optimizer(model, cfg)
    b = cfg.optimizer.batch_size
    g = torch.Generator().manual_seed(0)

    def batch():
        x = torch.randint(0, 256, (4, b, 128, 128, 3), dtype=torch.uint8, generator=g)
        return {"obs": x[0], "next_obs": x[1], "outcome": x[2], "intent": x[3],
                "reward_outcome": -torch.ones(b), "mask_outcome": torch.ones(b),
                "reward_intent": -torch.ones(b), "mask_intent": torch.ones(b)}

    def step():
        loss, _ = icvf_loss(model, target, batch(), cfg.icvf)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        polyak_update(target, model, cfg.icvf.tau)

    step()  # warm-up
    start = time.perf_counter()
    for _ in range(steps):
        step()
    return steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeat", type=int, default=4, help="copies of each shared video to convert")
    parser.add_argument("--icvf_steps", type=int, default=3, help="ICVF image steps to time")
    args = parser.parse_args()
    from video_convert import BenchConfig, conversion_benchmark

    from viva_lerobot.precision import cpu_info

    with tempfile.TemporaryDirectory(prefix="viva-scale-") as tmp:
        conv = conversion_benchmark(BenchConfig(repeat=args.repeat, fps=SAMPLED_FPS, size=128, workers=1))
        # conversion_benchmark removes its output: convert again for the cache measurement.
        from viva_lerobot.converters.video_folder import VideoFolderSource
        from viva_lerobot.scripts.convert import ConvertConfig, ConvertDatasetConfig, convert

        import contextlib

        data = Path(tmp) / "data"
        with contextlib.redirect_stdout(sys.stderr):
            convert(ConvertConfig(source=VideoFolderSource(root=ROOT.parent / "shared" / "data" / "videos",
                                                           num_workers=1), dataset=ConvertDatasetConfig(repo_id="local/scale", root=data),
                                  progress=False))
        cache_fps = cache_throughput(data, Path(tmp) / "cache")
    steps_per_s = icvf_image_steps_per_s(args.icvf_steps)

    source_frames = EGO4D_HOURS * 3600 * SOURCE_FPS
    sampled = EGO4D_HOURS * 3600 * SAMPLED_FPS
    per_core = conv["source_frames_per_s_per_core"]
    core_hours = source_frames / per_core / 3600
    result = {
        "benchmark": "scale_estimate",
        "cpu": cpu_info()[0] or platform.processor(), "cores": os.cpu_count(), "load_avg_1min": round(os.getloadavg()[0], 2),
        "measured": {
            "conversion_source_frames_per_s_per_core": per_core,
            "conversion_note": "the shared videos are 176x144-640x272; Ego4D's 1080p decodes several times slower",
            "cache_frames_per_s": round(cache_fps, 1),
            "icvf_ego4d_image_steps_per_s_cpu": round(steps_per_s, 4),
            "threads": int(__import__("torch").get_num_threads()),
        },
        "extrapolated": {
            "ego4d_hours": EGO4D_HOURS,
            "sampled_frames": sampled,
            "raw_uint8_bytes_TB": round(sampled * FRAME_BYTES / 1e12, 2),
            "frames_per_hour_of_video": SAMPLED_FPS * 3600,
            "bytes_per_hour_raw_GB": round(SAMPLED_FPS * 3600 * FRAME_BYTES / 1e9, 3),
            "conversion_core_hours_at_least": round(core_hours),
            "conversion_nodes_for_one_day_at_64_cores": round(core_hours / 24 / 64, 1),
            "cache_build_hours_one_process": round(sampled / cache_fps / 3600, 1),
            "pretraining_cpu_days_this_machine": round(PRETRAIN_STEPS / steps_per_s / 86400, 1),
            "method_budget_steps_per_s": round(PRETRAIN_STEPS / (TPU_DAYS * 86400), 2),
            "cpus_like_this_to_match_the_budget": round((PRETRAIN_STEPS / (TPU_DAYS * 86400)) / steps_per_s),
        },
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
