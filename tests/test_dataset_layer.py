"""The writer's guarantees and the training index with its frame cache."""

import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from viva_lerobot import features as F
from viva_lerobot.data.index import EpisodeIndex
from viva_lerobot.data.card import push_to_hub, read_viva_meta
from viva_lerobot.data.episodes import Episode, Provenance
from viva_lerobot.data.writer import write_dataset
from viva_lerobot.errors import VivaError


def video_episodes(n_eps=3, T=20, size=32, seed=0):
    """Smooth moving gradients (video codecs keep these close to the source)."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:size, 0:size]
    for e in range(n_eps):
        phase = rng.uniform(0, 2 * np.pi, 3)
        frames = np.stack([
            np.stack([127 + 100 * np.sin(xx / 6 + t / 4 + phase[c] + yy / 9 * c) for c in range(3)], -1)
            for t in range(T)]).astype(np.uint8)
        done = np.zeros((T, 1), bool)
        done[-1] = True
        yield Episode({F.OBS_IMAGE: frames, F.DONE: done}, task=f"clip {e % 2}", source=f"synthetic {e}")


VIDEO_FEATURES = {F.OBS_IMAGE: F.image_feature(32, 32), F.DONE: F.scalar_feature("bool")}


def write_video(root, **kw):
    return write_dataset(video_episodes(**kw), repo_id="test/vid", root=root, fps=10, features=VIDEO_FEATURES,
                         provenance=Provenance(converter="test"), progress=False)


def test_failed_conversion_leaves_nothing(tmp_path):
    def episodes():
        yield from video_episodes(n_eps=2)
        raise RuntimeError("source broke mid-way")

    root = tmp_path / "ds"
    with pytest.raises(RuntimeError, match="mid-way"):
        write_dataset(episodes(), repo_id="t/x", root=root, fps=10, features=VIDEO_FEATURES,
                      provenance=Provenance(converter="test"), progress=False)
    assert list(tmp_path.iterdir()) == [], "no dataset and no temporary folder left behind"


def test_bad_episode_is_named(tmp_path):
    bad = Episode({F.OBS_STATE: np.zeros((5, 3), np.float32)}, source="file.npy[2]")
    with pytest.raises(VivaError, match=r"file.npy\[2\].*shape \(3,\).*expected \(4,\)"):
        write_dataset([bad], repo_id="t/x", root=tmp_path / "ds", fps=10,
                      features={F.OBS_STATE: F.state_feature(4)}, provenance=Provenance(converter="t"), progress=False)
    assert not (tmp_path / "ds").exists()


def test_push_to_hub_offline_keeps_local(tmp_path):
    # The hub is a boundary this machine cannot reach (HF_HUB_OFFLINE=1 in conftest): the real
    # upload path runs and must fail clearly without touching the local dataset.
    root = write_video(tmp_path / "ds", n_eps=1, T=5)
    before = sorted(p.relative_to(root) for p in root.rglob("*"))
    with pytest.raises(VivaError, match="push to the hub.*local dataset is kept"):
        push_to_hub(root, "someone/vid")
    assert sorted(p.relative_to(root) for p in root.rglob("*")) == before
    assert LeRobotDataset("test/vid", root=root).meta.total_episodes == 1


def test_video_frame_cache_matches_lerobot_and_is_reused(tmp_path):
    root = write_video(tmp_path / "vid")
    ds = LeRobotDataset("test/vid", root=root)
    index = EpisodeIndex([root], progress=False)
    assert index.num_frames == 60 and index.image_keys == [F.OBS_IMAGE]
    frames = index.frames(F.OBS_IMAGE)
    assert frames.dtype == np.uint8 and frames.shape == (60, 32, 32, 3)
    for i in (0, 19, 20, 41, 59):
        ref = np.round(ds[i][F.OBS_IMAGE].numpy().transpose(1, 2, 0) * 255).astype(np.uint8)
        np.testing.assert_array_equal(frames[i], ref)
    # Stored frames stay close to their own source frame (lossy AV1 with 4:2:0 chroma), much
    # closer than to the neighbouring source frame: the cache is aligned frame by frame.
    src = np.concatenate([e.frames[F.OBS_IMAGE] for e in video_episodes()]).astype(int)
    err = np.abs(frames.astype(int) - src).mean()
    shifted = np.abs(frames[1:].astype(int) - src[:-1]).mean()
    assert err < 8 and shifted > 2 * err, (err, shifted)
    cache_files = list((tmp_path / "viva-cache" / "frames").rglob("*.u8"))
    assert len(cache_files) == 1
    mtime = cache_files[0].stat().st_mtime_ns
    # A later run reuses the cache ...
    again = EpisodeIndex([root], progress=False)
    np.testing.assert_array_equal(again.get(F.OBS_IMAGE, np.array([3, 44])), frames[[3, 44]])
    assert cache_files[0].stat().st_mtime_ns == mtime
    # ... and a changed dataset gets a new one.
    write_dataset(video_episodes(seed=7), repo_id="test/vid", root=root, fps=10, features=VIDEO_FEATURES,
                  provenance=Provenance(converter="test"), progress=False, overwrite=True)
    changed = EpisodeIndex([root], progress=False)
    new = changed.frames(F.OBS_IMAGE)
    assert len(list((tmp_path / "viva-cache" / "frames").rglob("*.u8"))) == 2
    assert not np.array_equal(np.asarray(new[:20]), np.asarray(frames[:20]))


def test_index_over_two_datasets(tmp_path, pointmaze_small):
    vid = write_video(tmp_path / "vid")
    a = EpisodeIndex([pointmaze_small, pointmaze_small], keys=[F.OBS_STATE])
    ds = LeRobotDataset("test/pm_small", root=pointmaze_small)
    n = ds.meta.total_frames
    assert a.num_frames == 2 * n and a.num_episodes == 2 * ds.meta.total_episodes
    assert a.dones.sum() == a.num_episodes and a.dones[-1]
    np.testing.assert_array_equal(a.ep_end[:-1], a.ep_start[1:])
    np.testing.assert_array_equal(a.get(F.OBS_STATE, np.array([5, n + 5])), np.stack([ds[5][F.OBS_STATE].numpy()] * 2))
    assert (a.dataset_of_frame[:n] == 0).all() and (a.dataset_of_frame[n:] == 1).all()
    assert a.metas[0]["extra"]["corruption"]["radius"] == 1.0
    # Episode ids are contiguous within [start, end).
    for e in range(a.num_episodes):
        assert (a.episode_index[a.ep_start[e]:a.ep_end[e]] == e).all()
    with pytest.raises(VivaError, match="no feature"):
        EpisodeIndex([vid], keys=[F.OBS_STATE])
    with pytest.raises(VivaError, match="not a LeRobot dataset"):
        EpisodeIndex([tmp_path])
    assert read_viva_meta(vid)["episodes"] == 3
