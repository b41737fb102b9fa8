"""Throughput of video conversion and of the image ICVF trainer on this machine.

    python benchmarks/video_convert.py                    # defaults: repeat=20, all cores
    python benchmarks/video_convert.py --repeat=10 --workers=1

Builds a folder of the shared real videos (`../shared/data/videos`, each copied `repeat`
times), converts it with `viva-convert --source.type=video_folder` at the default rate and
size (5 fps, 256 -> crop 224 -> 128), and prints ONE JSON line. The headline is
`source_frames_per_s_per_core`: source frames decoded per second of the whole command
(start-up, decoding, preprocessing, AV1 encoding, aggregation), divided by the cores used;
`source_frames_per_s_per_core_in_shards` counts only the time inside the shard writers (what a
long conversion approaches, once start-up and aggregation are small beside it).
The shared videos are small (176x144 to 640x272); Ego4D's 1080p decodes several times slower.

`image_trainer_steps_per_s` comes from `trainer_steps_per_s()`: the image ICVF trainer with
its whole data pipeline (frame cache, DataLoader worker, random crops) running
`recipes/icvf_video_cpu.yaml` as written (64x64, batch 64) on the shared videos, after warm-up.
"""

from __future__ import annotations

import contextlib
import json
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import draccus

ROOT = Path(__file__).resolve().parents[1]
VIDEOS = ROOT.parent / "shared" / "data" / "videos"


@dataclass
class BenchConfig:
    repeat: int = 20  # copies of each shared video
    workers: int | None = None  # default: the cores this process may use
    fps: int = 5
    size: int = 128
    shard_frames: int = 400  # small, so that the shards spread evenly over the workers
    videos: Path = VIDEOS


TRAINER_STEPS = 60  # measured after the first TRAINER_WINDOW steps (start-up, first batches)
TRAINER_WINDOW = 20


def trainer_steps_per_s(videos: Path = VIDEOS, overrides: list[str] | None = None) -> float | None:
    """The image trainer's steps per second with its data pipeline (frame cache, DataLoader worker,
    random crops): `recipes/icvf_video_cpu.yaml` as written, plus `overrides` (`--a.b=c`), on the
    shared videos converted at the recipe's 64x64; the mean rate of the windows after the first.
    None where the videos are absent."""
    from viva_lerobot.converters.video_folder import VideoFolderSource
    from viva_lerobot.icvf.config import TrainConfig
    from viva_lerobot.icvf.trainer import LOG_FILE, train
    from viva_lerobot.scripts.convert import ConvertConfig, ConvertDatasetConfig, convert

    if not any(Path(videos).rglob("*.mp4")):
        return None
    with tempfile.TemporaryDirectory(prefix="viva-bench-train-") as tmp:
        data = Path(tmp) / "data"
        with contextlib.redirect_stdout(sys.stderr):
            convert(ConvertConfig(source=VideoFolderSource(root=Path(videos), size=64, num_workers=1),
                                  dataset=ConvertDatasetConfig(repo_id="local/bench_video_train", root=data),
                                  progress=False))
        out = Path(tmp) / "run"
        cfg = draccus.parse(config_class=TrainConfig, config_path=str(ROOT / "recipes" / "icvf_video_cpu.yaml"), args=[
            f"--output_dir={out}", f"--dataset.cache_dir={Path(tmp) / 'cache'}", f"--steps={TRAINER_STEPS}",
            f"--log_freq={TRAINER_WINDOW}", f"--save_freq={TRAINER_STEPS}", "--eval.every=0", "--tracker=none",
            *(overrides or [])])
        cfg.dataset.root = str(data)
        with contextlib.redirect_stdout(sys.stderr):
            train(cfg)
        records = [json.loads(line) for line in (out / LOG_FILE).read_text().splitlines() if line]
    rates = [r["steps_per_s"] for r in records[1:]]
    return round(sum(rates) / len(rates), 2) if rates else None


def conversion_benchmark(cfg: BenchConfig) -> dict:
    from viva_lerobot.converters.video_common import available_cores
    from viva_lerobot.converters.video_folder import VideoFolderSource
    from viva_lerobot.scripts.convert import ConvertConfig, ConvertDatasetConfig, convert

    sources = sorted(Path(cfg.videos).rglob("*.mp4"))
    if not sources:
        raise SystemExit(f"no videos under {cfg.videos} (the project's ../shared/data/videos)")
    workers = cfg.workers or available_cores()
    with tempfile.TemporaryDirectory(prefix="viva-bench-") as tmp:
        tree = Path(tmp) / "videos"
        for src in sources:
            (tree / src.parent.name).mkdir(parents=True, exist_ok=True)
            for r in range(cfg.repeat):
                shutil.copy(src, tree / src.parent.name / f"{src.stem}-{r:03d}.mp4")
        out = Path(tmp) / "out"
        source = VideoFolderSource(root=tree, fps=cfg.fps, size=cfg.size, num_workers=workers,
                                   shard_frames=cfg.shard_frames)
        start = time.perf_counter()
        with contextlib.redirect_stdout(sys.stderr):  # stdout carries only the JSON line
            convert(ConvertConfig(source=source, dataset=ConvertDatasetConfig(repo_id="local/bench_video", root=out),
                                  progress=False))
        wall = time.perf_counter() - start
        meta = json.loads((out / "meta" / "viva.json").read_text())
    counts = meta["extra"]["counts"]
    cores = min(workers, available_cores())
    return {
        "source_frames_per_s_per_core": round(counts["source_frames_decoded"] / wall / cores, 1),
        "source_frames_per_s": round(counts["source_frames_decoded"] / wall, 1),
        # the same, counting only the time inside shard writers (no start-up, planning or aggregation)
        "source_frames_per_s_per_core_in_shards": round(
            counts["source_frames_decoded"] / max(meta["extra"]["shards"]["seconds_writing"], 1e-9), 1),
        "stored_frames_per_s": round(meta["frames"] / wall, 1),
        "source_frames": counts["source_frames_decoded"],
        "stored_frames": meta["frames"],
        "clips": counts["clips_converted"],
        "episodes": meta["episodes"],
        "shards": meta["extra"]["shards"]["count"],
        "wall_s": round(wall, 2),
        "cores": cores,
        "workers": workers,
        "fps": cfg.fps,
        "size": cfg.size,
    }


def main(argv: list[str] | None = None) -> None:
    import logging

    logging.basicConfig(level=logging.WARNING)
    cfg = draccus.parse(config_class=BenchConfig, args=argv)
    result = {"benchmark": "video_convert", **conversion_benchmark(cfg),
              "image_trainer_steps_per_s": trainer_steps_per_s(cfg.videos)}
    print(json.dumps(result))


if __name__ == "__main__":
    main()
