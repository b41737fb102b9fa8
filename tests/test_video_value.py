"""Value curves of video files (`viva_lerobot.value_curve`, `viva-eval-value --video`) on real video.

A tiny image ICVF is pre-trained for a few steps on a tiny dataset converted from the shared
robot demos (`../shared/data/videos`), then `viva-eval-value --video` writes its curve; the
curve's frames must be the converter's frames. The leave-one-out target on real demos is the
slow test (and `benchmarks/video_value.py`).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, SHARED_DATA

from viva_lerobot import features as F
from viva_lerobot.errors import SourceError, VivaError

VIDEOS = SHARED_DATA / "videos"
pytestmark = pytest.mark.skipif(not VIDEOS.is_dir(), reason=f"real test videos not found at {VIDEOS} "
                                "(they ship beside the project checkout, not in it)")
DEMOS = ("close_drawer", "push_bottle")  # the tiny training set: two 2 s robot demos
SIZE = 64
TINY_MODEL = ["--model.encoder.channels=[8,16]", "--model.encoder.latent_dim=16", "--model.hidden_dims=[32,32]",
              "--optimizer.batch_size=16"]


def demo(name: str) -> Path:
    return VIDEOS / "real_robot" / f"{name}.mp4"


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return math.inf if mse == 0 else 10 * math.log10(255.0 ** 2 / mse)


@pytest.fixture(scope="module")
def tiny_video_dataset(tmp_path_factory) -> Path:
    """Two robot demos converted by the real command at the default rate (5 fps), 64x64."""
    from viva_lerobot.scripts.convert import main

    tmp = tmp_path_factory.mktemp("video_value")
    manifest = tmp / "demos.csv"
    manifest.write_text("file,task\n" + "".join(f"{demo(d)},{d}\n" for d in DEMOS))
    root = tmp / "demos"
    main(["--source.type=video_folder", f"--source.manifest={manifest}", f"--source.size={SIZE}",
          "--source.num_workers=1", "--dataset.repo_id=test/demos", f"--dataset.root={root}", "--progress=false"])
    return root


@pytest.fixture(scope="module")
def tiny_value(tiny_video_dataset, tmp_path_factory) -> Path:
    """A few steps of the CPU video recipe with a tiny encoder, through the real command."""
    from viva_lerobot.scripts.train import main

    out = tmp_path_factory.mktemp("tiny_value") / "run"
    main([f"--config_path={ROOT / 'recipes' / 'icvf_video_cpu.yaml'}", f"--dataset.root={tiny_video_dataset}",
          f"--dataset.cache_dir={out.parent / 'cache'}", f"--output_dir={out}", "--steps=8", "--log_freq=4",
          "--save_freq=8", "--eval.every=0", "--tracker=none", "--num_workers=0", "--torch_threads=1",
          *TINY_MODEL])
    return out / "final"


def test_eval_value_video_writes_curve(tiny_value, tmp_path):
    from viva_lerobot.scripts.eval_value import main

    out = tmp_path / "eval"
    main([f"--value.path={tiny_value}", f"--video={demo('push_bottle')}", f"--output_dir={out}"])
    metrics = json.loads((out / "value_curve.json").read_text())
    assert math.isfinite(metrics["spearman_time"]) and -1 <= metrics["spearman_time"] <= 1
    curve = metrics["curve"]
    # 2 s at the converters' default 5 fps, preprocessed to the model's 64x64, goal = the last frame.
    assert curve["length"] == 10 and curve["goal_frame"] == 9
    assert curve["preprocessing"] == {"fps": 5, "resize_short": 256, "crop": 224, "size": SIZE}
    values = curve["curves"]["end"]["values"]
    assert len(values) == 10 and all(math.isfinite(v) for v in values)
    assert curve["spearman_time"] == metrics["spearman_time"] == curve["spearman"]["end"]
    assert (out / "value_curve.png").stat().st_size > 0

    # The CLI's preprocessing and goal options reach the curve: 10 fps gives 20 frames, goal frame 14.
    out2 = tmp_path / "eval2"
    main([f"--value.path={tiny_value}", f"--video={demo('push_bottle')}", f"--output_dir={out2}",
          "--video_fps=10", "--video_goal_index=-6"])
    curve2 = json.loads((out2 / "value_curve.json").read_text())["curve"]
    assert curve2["preprocessing"]["fps"] == 10 and curve2["num_sampled_frames"] == 20
    assert curve2["goal_frame"] == 14 and curve2["length"] == 15


def test_eval_value_video_writes_the_value_video(tiny_value, tmp_path):
    """--video also writes value_video.mp4: decoded back, one frame per sampled frame, the size it
    reports, the same images as rendered (up to H.264's loss), and the card gets the evaluation."""
    import av

    from viva_lerobot.curve_video import render_frames
    from viva_lerobot.icvf.model import ICVFValue
    from viva_lerobot.scripts.eval_value import main
    from viva_lerobot.value_curve import video_value_curve

    out = tmp_path / "eval"
    main([f"--value.path={tiny_value}", f"--video={demo('push_bottle')}", f"--output_dir={out}", "--video_fps=10"])
    metrics = json.loads((out / "value_curve.json").read_text())
    info = metrics["value_video"]
    with av.open(str(out / "value_video.mp4")) as container:
        stream = container.streams.video[0]
        assert float(stream.average_rate) == 10
        decoded = [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]
    assert len(decoded) == info["frames"] == metrics["curve"]["length"] == 20
    assert decoded[0].shape == (info["height"], info["width"], 3) == (360, 800, 3)
    assert all(np.abs(a.astype(int) - b).mean() > 0.1 for a, b in zip(decoded, decoded[1:]))  # the marker moves
    curve = video_value_curve(ICVFValue.from_pretrained(tiny_value), demo("push_bottle"), fps=10, return_frames=True)
    rendered = list(render_frames(curve["frames"], curve["curves"]["end"]["values"],
                                  f"push_bottle.mp4: V(s_t, last frame)", curve["goal_frame"]))
    assert np.mean([psnr(a, b) for a, b in zip(decoded, rendered)]) > 30
    card = json.loads((tiny_value / "value_card.json").read_text())
    assert card["evaluations"]["video push_bottle.mp4"]["metrics"]["spearman_time"] == metrics["spearman_time"]
    assert "### video push_bottle.mp4" in (tiny_value / "README.md").read_text()


def test_curve_frames_match_the_converted_dataset(tiny_video_dataset, tmp_path):
    """value_curve decodes a file as the converter did: its observations vs the stored (AV1) frames."""
    from viva_lerobot.data.index import EpisodeIndex
    from viva_lerobot.data.card import read_viva_meta
    from viva_lerobot.value_curve import VideoPreprocessing, video_frames

    prep = VideoPreprocessing.from_dataset_meta(read_viva_meta(tiny_video_dataset))
    assert prep == VideoPreprocessing(fps=5, resize_short=256, crop=224, size=SIZE)
    index = EpisodeIndex([tiny_video_dataset], cache_dir=tmp_path / "cache", keys=[F.OBS_IMAGE], progress=False)
    assert index.num_episodes == len(DEMOS)
    for e, name in enumerate(DEMOS):  # the manifest's order is the episodes' order
        ours = video_frames(demo(name), prep)
        stored = index.get(F.OBS_IMAGE, np.arange(index.ep_start[e], index.ep_end[e]))
        assert ours.shape == stored.shape == (10, SIZE, SIZE, 3) and ours.dtype == np.uint8
        assert psnr(ours[0], stored[0]) > 30, name
        assert np.mean([psnr(a, b) for a, b in zip(ours, stored)]) > 30, name


def tiny_image_value(size: int = SIZE):
    import torch

    from viva_lerobot.icvf.config import D4PGEncoderConfig, MonolithicConfig
    from viva_lerobot.icvf.model import ICVFValue

    torch.manual_seed(0)
    return ICVFValue(MonolithicConfig(encoder=D4PGEncoderConfig(channels=[8], latent_dim=8), hidden_dims=[16],
                                      obs_key=F.OBS_IMAGE, obs_shape=[size, size, 3])).eval()


def test_options_goal_index_and_errors(tmp_path):
    from viva_lerobot.icvf.config import MonolithicConfig
    from viva_lerobot.icvf.model import ICVFValue
    from viva_lerobot.value_curve import video_value_curve

    model = tiny_image_value(32)
    curve = video_value_curve(model, demo("close_drawer"), fps=10)  # size from the model: 32
    assert curve["length"] == 20 and curve["preprocessing"]["size"] == 32
    cut = video_value_curve(model, demo("close_drawer"), fps=10, goal_index=-6)  # goal: frame 14
    assert cut["length"] == 15 and cut["goal_frame"] == 14 and cut["num_sampled_frames"] == 20
    assert np.allclose(cut["curves"]["start"]["values"], curve["curves"]["start"]["values"][:15], atol=1e-5)

    with pytest.raises(VivaError, match="32x32"):
        video_value_curve(model, demo("close_drawer"), size=64)
    with pytest.raises(VivaError, match="goal_index"):
        video_value_curve(model, demo("close_drawer"), goal_index=50)
    with pytest.raises(SourceError, match="not found"):
        video_value_curve(model, tmp_path / "missing.mp4")
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(np.random.default_rng(0).bytes(4096))
    with pytest.raises(SourceError, match="cannot decode"):
        video_value_curve(model, bad)
    state_value = ICVFValue(MonolithicConfig(hidden_dims=[8], obs_key=F.OBS_STATE, obs_shape=[4]))
    with pytest.raises(VivaError, match="image value"):
        video_value_curve(state_value, demo("close_drawer"))


@pytest.mark.slow
def test_leave_one_out_value_curve_on_a_held_out_demo():
    """Pre-trained on the generic videos and three demos, V(s_t, last frame) rises along the fourth
    (rank correlation with t >= 0.8), where untrained values do not. About 4 minutes on 2 shared cores."""
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "video_value.py"), "--held_out=[push_bottle]"],
                          check=False, capture_output=True, text=True, cwd=ROOT, timeout=1800)
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    held = result["leave_one_out"]["held_out"]["push_bottle"]
    assert held["spearman_time"] >= 0.8, held
    assert abs(held["untrained_spearman_time_mean"]) < 0.5, held
