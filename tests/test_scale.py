"""Past one machine: each training process holds only its share of the episodes."""

from __future__ import annotations

import numpy as np
import pytest

from viva_lerobot import features as F
from viva_lerobot.data.index import EpisodeIndex
from viva_lerobot.errors import VivaError


def test_two_shares_split_the_episodes_and_cache_only_their_frames(tmp_path, pointmaze_small):
    from conftest import write_foreign_dataset

    full = EpisodeIndex([pointmaze_small], progress=False)
    halves = [EpisodeIndex([pointmaze_small], progress=False, share=(r, 2)) for r in (0, 1)]
    assert sum(h.num_episodes for h in halves) == full.num_episodes
    assert sum(h.num_frames for h in halves) == full.num_frames
    for r, h in enumerate(halves):  # episode k goes to share k % 2, in order
        want = [k for k in range(full.num_episodes) if k % 2 == r]
        np.testing.assert_array_equal(h.ep_end - h.ep_start, (full.ep_end - full.ep_start)[want])
        rows = np.concatenate([np.arange(full.ep_start[k], full.ep_end[k]) for k in want])
        np.testing.assert_array_equal(h.get(F.OBS_STATE, np.arange(h.num_frames)), full.get(F.OBS_STATE, rows))
        assert h.dones.sum() == h.num_episodes and h.dones[-1]
    # Images: each share decodes and caches only its episodes' frames.
    root = write_foreign_dataset(tmp_path / "cams", "someone/cams", episodes=5, length=8)
    whole = EpisodeIndex([root], keys=["observation.images.front"], cache_dir=tmp_path / "cache", progress=False)
    parts = [EpisodeIndex([root], keys=["observation.images.front"], cache_dir=tmp_path / "cache", progress=False,
                          share=(r, 2)) for r in (0, 1)]
    frames = whole.frames("observation.images.front")
    for r, p in enumerate(parts):
        mine = p.frames("observation.images.front")
        assert len(mine) == p.num_frames == 8 * len(range(r, 5, 2))
        rows = np.concatenate([np.arange(whole.ep_start[k], whole.ep_end[k]) for k in range(r, 5, 2)])
        np.testing.assert_array_equal(np.asarray(mine), frames[rows])
    cache_files = sorted(f.name for f in (tmp_path / "cache").rglob("*.u8"))
    assert any("share0of2" in f for f in cache_files) and any("share1of2" in f for f in cache_files)
    with pytest.raises(VivaError, match="no episode"):
        EpisodeIndex([root], keys=["observation.images.front"], progress=False, share=(7, 8))


def test_the_sampler_of_a_share_draws_only_inside_it(pointmaze_small):
    from viva_lerobot.icvf.config import ICVFConfig
    from viva_lerobot.icvf.sampler import ICVFSampler

    h = EpisodeIndex([pointmaze_small], progress=False, share=(1, 2))
    ids = ICVFSampler(h.dones, ICVFConfig()).sample(2048, np.random.default_rng(0))
    for arr in (ids.obs, ids.next_obs, ids.outcome, ids.intent):
        assert arr.min() >= 0 and arr.max() < h.num_frames  # random goals too: from the share
    # Without random goals every goal is in the state's own episode of the share.
    ids = ICVFSampler(h.dones, ICVFConfig(p_trajgoal=0.8, p_randomgoal=0.0, p_currgoal=0.2)).sample(
        2048, np.random.default_rng(1))
    ep = h.episode_index
    assert (ep[ids.outcome] == ep[ids.obs]).all() and (ep[ids.intent] == ep[ids.obs]).all()


@pytest.mark.slow
def test_two_gloo_processes_on_their_shares_learn_like_one_process(tmp_path, pointmaze_small):
    """Two CPU processes (gloo), each caching and sampling only its half: the loss curve matches the
    single-process run within noise (same global batch)."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    args = [f"--dataset.root={pointmaze_small}", "--steps=400", "--log_freq=50", "--save_freq=400",
            "--tracker=none", "--model.type=monolithic", "--model.hidden_dims=[128,128]", "--optimizer.batch_size=128",
            "--num_workers=0", "--mixed_precision=no"]
    env = {**__import__("os").environ, "OMP_NUM_THREADS": "1", "ACCELERATE_USE_CPU": "true", "PYTHONPATH": str(root)}
    exe = Path(sys.executable).parent / "accelerate"
    r = subprocess.run([str(exe), "launch", "--multi_gpu", "--num_processes=2", "-m", "viva_lerobot.scripts.train",
                        *args, "--dataset.shard_by_rank=true", f"--output_dir={tmp_path / 'two'}"],
                       capture_output=True, text=True, timeout=1200, env=env, cwd=root)
    assert r.returncode == 0, r.stderr[-3000:]
    one = subprocess.run([sys.executable, "-m", "viva_lerobot.scripts.train", *args, f"--output_dir={tmp_path / 'one'}",
                          "--torch_threads=1"], capture_output=True, text=True, timeout=1200, env=env, cwd=root)
    assert one.returncode == 0, one.stderr[-3000:]
    log = lambda d: [json.loads(x)["loss_avg"] for x in (tmp_path / d / "log.jsonl").read_text().splitlines()]  # noqa: E731
    two, single = log("two"), log("one")
    assert len(two) == len(single) == 8
    # Both learn (the loss falls by a third or more over 400 steps; measured: two 0.239 -> 0.154,
    # one 0.285 -> 0.137), and the two curves' last halves agree (measured: means 0.162 and 0.156).
    assert two[-1] < 0.67 * two[0] and single[-1] < 0.67 * single[0], (two, single)
    late = lambda c: sum(c[4:]) / 4  # noqa: E731
    assert abs(late(two) - late(single)) < 0.25 * late(single), (two, single)
    assert abs(two[-1] - single[-1]) < 0.35 * single[-1], (two, single)


def test_datatrove_conversion_with_two_tasks_equals_the_in_process_one(tmp_path):
    """viva-convert --engine=datatrove (LocalPipelineExecutor, 2 tasks) writes the same dataset as the
    in-process converter: the same episodes, frames and data, in the same order."""
    import shutil

    from conftest import shared_videos

    from viva_lerobot.data.card import read_viva_meta
    from viva_lerobot.scripts.convert import main

    pytest.importorskip("datatrove", reason="the distributed extra is not installed")
    videos = shared_videos()
    folder = tmp_path / "videos"
    for task, files in {"robot": ["close_drawer", "fold_towel", "push_bottle"], "street": []}.items():
        (folder / task).mkdir(parents=True)
        for f in files:
            shutil.copy(videos / "real_robot" / f"{f}.mp4", folder / task / f"{f}.mp4")
    shutil.copy(videos / "generic" / "carphone_pristine.mp4", folder / "street" / "carphone.mp4")
    common = ["--source.type=video_folder", f"--source.root={folder}", "--source.fps=5", "--source.size=64",
              "--source.shard_frames=10", "--dataset.repo_id=test/dt", "--progress=false"]
    main([*common, f"--dataset.root={tmp_path / 'inproc'}", "--source.num_workers=1"])
    main([*common, f"--dataset.root={tmp_path / 'dt'}", "--engine=datatrove", "--datatrove.tasks=2",
          "--datatrove.workers=2"])
    a = EpisodeIndex([tmp_path / "inproc"], cache_dir=tmp_path / "c1", progress=False)
    b = EpisodeIndex([tmp_path / "dt"], cache_dir=tmp_path / "c2", progress=False)
    assert a.num_episodes == b.num_episodes >= 4 and a.num_frames == b.num_frames
    np.testing.assert_array_equal(a.ep_end, b.ep_end)
    np.testing.assert_array_equal(np.asarray(a.frames(F.OBS_IMAGE)), np.asarray(b.frames(F.OBS_IMAGE)))
    ma, mb = read_viva_meta(tmp_path / "inproc"), read_viva_meta(tmp_path / "dt")
    assert ma["extra"]["shards"]["count"] == mb["extra"]["shards"]["count"] >= 2
    assert ma["tasks"] == mb["tasks"] and ma["episodes"] == mb["episodes"]
    assert not (tmp_path / ".dt.shards").exists()  # the work folder (datatrove's logs included) is gone
