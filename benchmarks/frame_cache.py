"""Random-access frames per second: the frame cache against `LeRobotDataset.__getitem__`.

Builds one 128x128 video LeRobot dataset (from the real videos in ../shared/data when present,
else from generated frames), then reads random frames both ways in the same run and prints
one JSON line: {"cache_frames_per_s", "lerobot_frames_per_s", "speedup", ...}.

    python benchmarks/frame_cache.py [--seconds 10]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from viva_lerobot import features as F
from viva_lerobot.data.index import EpisodeIndex
from viva_lerobot.data.episodes import Episode, Provenance
from viva_lerobot.data.writer import write_dataset

SIZE = 128
VIDEOS = Path(__file__).resolve().parents[2] / "shared" / "data" / "videos"


def source_episodes(max_len: int = 50):
    files = sorted(VIDEOS.rglob("*.mp4")) if VIDEOS.exists() else []
    if not files:  # generated fallback: moving gradients
        yy, xx = np.mgrid[0:SIZE, 0:SIZE]
        for e in range(12):
            yield np.stack([np.stack([127 + 100 * np.sin(xx / 9 + t / 5 + c + e) for c in range(3)], -1)
                            for t in range(max_len)]).astype(np.uint8)
        return
    for f in files:
        cap = cv2.VideoCapture(str(f))
        frames = []
        while True:
            ok, bgr = cap.read()
            if not ok:
                break
            frames.append(cv2.resize(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), (SIZE, SIZE), interpolation=cv2.INTER_AREA))
        cap.release()
        for s in range(0, len(frames) - 1, max_len):
            yield np.stack(frames[s:s + max_len])


def build(root: Path) -> Path:
    def episodes():
        for clip in source_episodes():
            done = np.zeros((len(clip), 1), bool)
            done[-1] = True
            yield Episode({F.OBS_IMAGE: clip, F.DONE: done}, task="video")

    return write_dataset(episodes(), repo_id="bench/frames128", root=root, fps=25, progress=False,
                         features={F.OBS_IMAGE: F.image_feature(SIZE, SIZE), F.DONE: F.scalar_feature("bool")},
                         provenance=Provenance(converter="benchmark"))


def rate(fn, n_total: int, seconds: float, rng) -> float:
    done, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        for i in rng.integers(0, n_total, size=16):
            fn(int(i))
        done += 16
    return done / (time.perf_counter() - start)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="time spent on each reader")
    args = ap.parse_args(argv)
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    with tempfile.TemporaryDirectory() as tmp:
        root = build(Path(tmp) / "frames128")
        index = EpisodeIndex([root], cache_dir=Path(tmp) / "cache", progress=False)
        t0 = time.perf_counter()
        frames = index.frames(F.OBS_IMAGE)
        build_s = time.perf_counter() - t0
        ds = LeRobotDataset("bench/frames128", root=root)
        n = len(ds)
        rng = np.random.default_rng(0)
        ds[0]  # open the decoder once, as a training loop would
        lerobot_rate = rate(lambda i: ds[i][F.OBS_IMAGE], n, args.seconds, rng)
        cache_rate = rate(lambda i: np.array(frames[i]), n, args.seconds, rng)
        batch = rng.integers(0, n, size=(200, 64))
        t0 = time.perf_counter()
        for b in batch:
            index.get(F.OBS_IMAGE, b)
        batched_rate = batch.size / (time.perf_counter() - t0)
        print(json.dumps({
            "cache_frames_per_s": round(cache_rate, 1),
            "lerobot_frames_per_s": round(lerobot_rate, 1),
            "speedup": round(cache_rate / lerobot_rate, 1),
            "cache_batched_frames_per_s": round(batched_rate, 1),
            "cache_build_s": round(build_s, 2),
            "frames": n,
            "size": SIZE,
            "video_backend": ds._video_backend,
            "source": "shared/data/videos" if VIDEOS.exists() else "generated",
        }))
    sys.stdout.flush()


if __name__ == "__main__":
    main()
