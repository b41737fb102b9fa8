"""Video converters on real video: an Ego4D-layout fixture and a folder of videos.

The fixture is built in a temporary folder from `../shared/data/videos` (see its README): clips
under `v2/clips/<uid>.mp4` with an `ego4d.json` written here, plus two clips that cannot be
decoded (random bytes, and a truncated copy). Conversions run through the real command.
"""

from __future__ import annotations

import json
import logging
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import SHARED_DATA

from viva_lerobot import features as F

VIDEOS = SHARED_DATA / "videos"
pytestmark = pytest.mark.skipif(not VIDEOS.is_dir(), reason=f"real test videos not found at {VIDEOS} "
                                "(they ship beside the project checkout, not in it)")

FPS = 5  # sampling rate used by the fixture conversions
MAX_EP = 20  # max_episode_frames: bikes (50 sampled frames) becomes 3 episodes
# clip uid -> (source file, scenarios of its video)
CLIPS = {
    "c-bikes": ("generic/bikes.mp4", ["Street"]),
    "c-carphone": ("generic/carphone_pristine.mp4", ["Talking on the phone"]),
    "c-drawer": ("real_robot/close_drawer.mp4", ["Robot", "Kitchen"]),
    "c-towel": ("real_robot/fold_towel.mp4", ["Robot", "Laundry"]),
}
BAD = ("c-random", "c-truncated")  # listed and downloaded, but cannot be decoded


def source_info(path: Path) -> tuple[int, float]:
    """Frame count and fps of a video, read with OpenCV (a decoder independent of the converter's)."""
    import cv2

    cap = cv2.VideoCapture(str(path))
    n, fps = int(cap.get(cv2.CAP_PROP_FRAME_COUNT)), cap.get(cv2.CAP_PROP_FPS)
    cap.release()
    return n, fps


def expected_sampled(path: Path) -> int:
    n, fps = source_info(path)
    return math.ceil(n / fps * FPS - 1e-6)  # sample times k / FPS before the clip's end


def expected_lengths(n: int) -> list[int]:
    """The documented split: full episodes, the rest shared evenly by the last two."""
    out = []
    while n > 2 * MAX_EP:
        out.append(MAX_EP)
        n -= MAX_EP
    return out + ([(n + 1) // 2, n // 2] if n > MAX_EP else [n])


def reference_frame(path: Path, t: float) -> np.ndarray:
    """The source frame on screen at t, preprocessed as the method says: short side 256, crop 224, 128."""
    import cv2

    n, fps = source_info(path)
    cap = cv2.VideoCapture(str(path))
    cap.set(cv2.CAP_PROP_POS_FRAMES, min(n - 1, math.floor(t * fps + 1e-6)))
    ok, bgr = cap.read()
    cap.release()
    assert ok
    x = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    h, w = x.shape[:2]
    s = 256 / min(h, w)
    x = cv2.resize(x, (max(256, round(w * s)), max(256, round(h * s))),
                   interpolation=cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR)
    h, w = x.shape[:2]
    x = x[(h - 224) // 2:(h - 224) // 2 + 224, (w - 224) // 2:(w - 224) // 2 + 224]
    return cv2.resize(x, (128, 128), interpolation=cv2.INTER_AREA)


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return float("inf") if mse == 0 else 10 * np.log10(255.0**2 / mse)


def faststart_copy(src: Path, dst: Path) -> None:
    """Remux with the index at the front, so a truncated copy opens and fails mid-stream."""
    import av

    with av.open(str(src)) as i, av.open(str(dst), "w", options={"movflags": "faststart"}) as o:
        s = i.streams.video[0]
        out = o.add_stream_from_template(s)
        for p in i.demux(s):
            if p.dts is not None:
                p.stream = out
                o.mux(p)


@pytest.fixture(scope="module")
def ego4d_root(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("ego4d")
    clips_dir = root / "v2" / "clips"
    clips_dir.mkdir(parents=True)
    videos, clips = [], []
    for uid, (rel, scenarios) in CLIPS.items():
        shutil.copy(VIDEOS / rel, clips_dir / f"{uid}.mp4")
        n, fps = source_info(VIDEOS / rel)
        videos.append({"video_uid": "v" + uid[1:], "duration_sec": n / fps, "scenarios": scenarios,
                       "video_metadata": {"fps": fps}})
        clips.append({"clip_uid": uid, "video_uid": "v" + uid[1:], "video_start_sec": 0.0, "video_end_sec": n / fps})
    rng = np.random.default_rng(0)
    (clips_dir / "c-random.mp4").write_bytes(rng.integers(0, 256, 50_000, dtype=np.uint8).tobytes())
    faststart_copy(VIDEOS / "generic/bikes.mp4", root / "fast.mp4")
    data = (root / "fast.mp4").read_bytes()
    (clips_dir / "c-truncated.mp4").write_bytes(data[: len(data) // 3])
    for uid in (*BAD, "c-not-downloaded"):
        clips.append({"clip_uid": uid, "video_uid": "v-bikes", "video_start_sec": 0.0, "video_end_sec": 10.0})
    (root / "v2" / "ego4d.json").write_text(json.dumps({"videos": videos, "clips": clips}))
    (root / "v2" / "full_scale").mkdir()  # whole videos, named by video uid: one of them downloaded
    shutil.copy(VIDEOS / "real_robot/close_drawer.mp4", root / "v2" / "full_scale" / "v-drawer.mp4")
    return root


def convert(*args: str) -> None:
    from viva_lerobot.scripts.convert import main

    main(["--progress=false", *args])


def ego4d_args(root: Path, out: Path, *extra: str) -> list[str]:
    return ["--source.type=ego4d", f"--source.root={root}", "--dataset.repo_id=local/ego4d_fixture", f"--dataset.root={out}",
            f"--source.fps={FPS}", f"--source.max_episode_frames={MAX_EP}", "--source.shard_frames=60",
            "--source.num_workers=1", *extra]


def fails(capsys, *args: str) -> str:
    """Run the command, expect exit code 2, return its error line."""
    with pytest.raises(SystemExit) as e:
        convert(*args)
    assert e.value.code == 2
    return capsys.readouterr().err


@pytest.fixture(scope="module")
def clean(ego4d_root, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("out") / "ego"
    convert(*ego4d_args(ego4d_root, out))
    return out


def load(root: Path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset("local/ego4d_fixture", root=root)


def test_ego4d_counts_tasks_and_schema(clean, ego4d_root):
    ds = load(clean)
    lengths = [expected_lengths(expected_sampled(VIDEOS / rel)) for rel, _ in CLIPS.values()]
    want = [n for ls in lengths for n in ls]
    eps = ds.meta.episodes
    got = [int(e - s) for s, e in zip(eps["dataset_from_index"], eps["dataset_to_index"])]
    assert got == want  # bikes 50 -> 20+15+15, carphone 4.004 s -> 21 -> 11+10, the robot clips 10 each
    assert ds.num_frames == sum(want) and ds.fps == FPS
    tasks = [t for (_, sc), ls in zip(CLIPS.values(), lengths) for t in ["; ".join(sc)] * len(ls)]
    assert [e[0] for e in eps["tasks"]] == tasks
    feats = ds.meta.features
    assert feats[F.OBS_IMAGE]["dtype"] == "video" and tuple(feats[F.OBS_IMAGE]["shape"]) == (128, 128, 3)
    assert F.ACTION not in feats
    done = np.asarray(ds.hf_dataset.with_format("numpy")[F.DONE]).reshape(-1)
    assert np.flatnonzero(done).tolist() == (np.cumsum(want) - 1).tolist()

    meta = json.loads((clean / "meta" / "viva.json").read_text())
    skipped = {Path(s["file"]).stem: s["reason"] for s in meta["skipped"]}
    assert set(skipped) == set(BAD)
    assert "cannot decode" in skipped["c-random"] and "cannot decode" in skipped["c-truncated"]
    assert meta["dropped"] == {"clips that could not be decoded": 2, "listed clips not downloaded": 1}
    assert meta["extra"]["counts"]["clips_converted"] == len(CLIPS)
    assert meta["extra"]["ego4d"]["not_downloaded"] == 1
    card = (clean / "README.md").read_text()
    assert "c-random.mp4" in card and "c-truncated.mp4" in card and "cannot decode" in card
    assert "1 listed clips not downloaded" in card


def test_stored_frames_match_preprocessed_source(clean):
    ds = load(clean)
    # Global frame i -> (source file, sample time): clips are stored in order, k / FPS within each.
    positions = [(VIDEOS / rel, k / FPS) for rel, _ in CLIPS.values() for k in range(expected_sampled(VIDEOS / rel))]
    assert len(positions) == ds.num_frames
    for i in (0, 7, 19, 20, 34, 49, 50, 60, 70, 75, 80, len(positions) - 1):
        src, t = positions[i]
        stored = (ds[i][F.OBS_IMAGE].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
        assert psnr(stored, reference_frame(src, t)) > 30, (i, src.name, t)


def test_episode_index_frame_cache_matches_lerobot(clean, tmp_path):
    from viva_lerobot.data.index import EpisodeIndex

    ds = load(clean)
    idx = EpisodeIndex(clean, cache_dir=tmp_path, progress=False)
    frames = idx.frames(F.OBS_IMAGE)
    assert frames.shape == (ds.num_frames, 128, 128, 3) and idx.num_episodes == ds.num_episodes
    for i in range(0, ds.num_frames, 4):
        ref = (ds[i][F.OBS_IMAGE].permute(1, 2, 0).numpy() * 255).round()
        assert np.abs(frames[i].astype(np.int16) - ref).max() <= 1, i
    assert np.array_equal(idx.dones, np.asarray(ds.hf_dataset.with_format("numpy")[F.DONE]).reshape(-1))


def test_strict_stops_at_the_undecodable_clip(ego4d_root, tmp_path, capsys):
    out = tmp_path / "strict"
    err = fails(capsys, *ego4d_args(ego4d_root, out, "--source.uids=[c-drawer,c-random]", "--source.strict=true"))
    assert "c-random.mp4" in err and "cannot decode" in err
    assert not out.exists()


def test_interrupted_conversion_resumes_and_equals_a_clean_run(clean, ego4d_root, tmp_path, capsys, caplog):
    out = tmp_path / "resumed"
    err = fails(capsys, *ego4d_args(ego4d_root, out, "--source.max_shards_per_run=1"))
    assert "stopped after 1 new shard" in err and not out.exists()
    work = tmp_path / ".resumed.shards"
    finished = sorted(p.name for p in work.iterdir() if p.name.startswith("shard-"))
    assert len(finished) == 1
    stamp = (work / finished[0] / "meta" / "info.json").stat().st_mtime_ns

    # The rerun writes the two other shards with two worker processes.
    with caplog.at_level(logging.INFO, logger="viva_lerobot.data.writer"):
        convert(*ego4d_args(ego4d_root, out, "--source.num_workers=2"))
    meta = json.loads((out / "meta" / "viva.json").read_text())
    shards = meta["extra"]["shards"]
    assert f"resuming: 1 of {shards['count']} shards" in caplog.text
    # bikes | carphone, drawer, towel | random | truncated (the two unreadable ones give no episodes)
    assert (shards["count"], shards["reused_from_earlier_run"], shards["without_episodes"]) == (4, 1, 2)
    assert not work.exists() and stamp > 0

    a, b = load(clean), load(out)
    cols = ["episode_index", "frame_index", "index", "timestamp", "task_index", F.DONE]
    ha, hb = a.hf_dataset.with_format("numpy"), b.hf_dataset.with_format("numpy")
    for c in cols:
        assert np.array_equal(np.asarray(ha[c]), np.asarray(hb[c])), c
    assert list(a.meta.tasks.index) == list(b.meta.tasks.index)
    # (the reasons' wording may differ: the decoder reports errors per thread count)
    assert [s["file"] for s in json.loads((clean / "meta/viva.json").read_text())["skipped"]] == \
        [s["file"] for s in meta["skipped"]]
    for i in range(0, a.num_frames, 9):
        assert np.array_equal(a[i][F.OBS_IMAGE].numpy(), b[i][F.OBS_IMAGE].numpy()), i


def test_video_folder_tasks_from_subfolders_and_manifest(tmp_path):
    tree = tmp_path / "videos"
    for rel, dst in [("real_robot/close_drawer.mp4", "close_drawer/a.mp4"),
                     ("real_robot/push_bottle.mp4", "close_drawer/b.mov"),
                     ("real_robot/fold_towel.mp4", "fold_towel/take1.mp4"),
                     ("real_robot/pickplace_melon.mp4", ".hidden/ignored.mp4")]:
        (tree / dst).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(VIDEOS / rel, tree / dst)
    (tree / "notes.txt").write_text("not a video")
    out = tmp_path / "folder"
    convert("--source.type=video_folder", f"--source.root={tree}", "--dataset.repo_id=local/folder", f"--dataset.root={out}",
            "--source.num_workers=1", "--source.size=64")
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("local/folder", root=out)
    assert [t[0] for t in ds.meta.episodes["tasks"]] == ["close_drawer", "close_drawer", "fold_towel"]
    assert ds.num_frames == 3 * 10 and tuple(ds.meta.features[F.OBS_IMAGE]["shape"]) == (64, 64, 3)

    (tmp_path / "m.csv").write_text("file,task\nclose_drawer/a.mp4,close the drawer\nfold_towel/take1.mp4,fold the towel\n")
    out2 = tmp_path / "manifest"
    convert("--source.type=video_folder", f"--source.manifest={tmp_path / 'm.csv'}", f"--source.root={tree}",
            "--dataset.repo_id=local/manifest", f"--dataset.root={out2}", "--source.num_workers=1", "--source.size=64")
    ds2 = LeRobotDataset("local/manifest", root=out2)
    assert [t[0] for t in ds2.meta.episodes["tasks"]] == ["close the drawer", "fold the towel"]


def test_clear_errors_name_the_file(ego4d_root, tmp_path, capsys):
    out = tmp_path / "never"
    err = fails(capsys, *ego4d_args(tmp_path / "nowhere", out))
    assert "nowhere" in err and "does not exist" in err
    (tmp_path / "empty" / "v2").mkdir(parents=True)
    err = fails(capsys, *ego4d_args(tmp_path / "empty", out))
    assert "ego4d.json" in err
    err = fails(capsys, *ego4d_args(ego4d_root, out, "--source.uids=[c-bikes,c-nope]"))
    assert "ego4d.json" in err and "c-nope" in err
    err = fails(capsys, *ego4d_args(ego4d_root, out, "--source.uids=[c-not-downloaded]"))
    assert "c-not-downloaded.mp4" in err and "not downloaded" in err
    err = fails(capsys, *ego4d_args(ego4d_root, out, "--source.scenarios=[Skydiving]"))
    assert "Skydiving" in err
    err = fails(capsys, "--source.type=video_folder", f"--source.root={tmp_path / 'nowhere'}", f"--dataset.root={out}")
    assert "nowhere" in err
    (tmp_path / "m.csv").write_text("file,task\nmissing.mp4,x\n")
    err = fails(capsys, "--source.type=video_folder", f"--source.manifest={tmp_path / 'm.csv'}", f"--dataset.root={out}")
    assert "missing.mp4" in err and "m.csv" in err
    assert not out.exists()


def test_selection_by_scenario_uid_and_hours(ego4d_root):
    from viva_lerobot.converters.ego4d import Ego4DSource

    def selected(**kw):
        conv = Ego4DSource(root=ego4d_root, num_workers=1, **kw).read()
        return [Path(f).stem for f in conv.provenance.source_files]

    conv = Ego4DSource(root=ego4d_root, num_workers=1, dataset="full_scale").read()
    assert [Path(f).name for f in conv.provenance.source_files] == ["v-drawer.mp4"]
    assert conv.provenance.extra["ego4d"]["not_downloaded"] == len(CLIPS) - 1

    assert selected(scenarios=["robot"]) == ["c-drawer", "c-towel"]
    assert selected(uids=["v-carphone", "c-towel"]) == ["c-carphone", "c-towel"]
    assert selected(max_hours=14.5 / 3600) == ["c-bikes", "c-carphone"]  # 10 s + 4.004 s, then 2 s would pass it


def test_sampling_and_splitting_rules():
    from viva_lerobot.converters.video_common import episode_lengths, expected_frames, sampled_frames

    carphone = VIDEOS / "generic/carphone_pristine.mp4"  # 120 frames at 29.97 fps: 4.004 s
    counts = {}
    times = [t for t, _ in sampled_frames(carphone, FPS, counts)]
    assert times == [k / FPS for k in range(21)] and counts["source_frames_decoded"] == 120
    assert expected_frames(4.004, 5) == 21 and expected_frames(2.0, 5) == 10
    for n in (1, 20, 21, 40, 41, 50, 1001):
        ls = episode_lengths(n, MAX_EP)
        assert sum(ls) == n and len(ls) == math.ceil(n / MAX_EP) and max(ls) <= MAX_EP
        assert n <= MAX_EP or min(ls) >= MAX_EP // 2


def test_clip_cut_short_keeps_written_episodes(tmp_path):
    from viva_lerobot.converters.video_common import Clip, VideoSettings, clip_episodes
    from viva_lerobot.data.episodes import Provenance

    faststart_copy(VIDEOS / "generic/bikes.mp4", tmp_path / "fast.mp4")
    data = (tmp_path / "fast.mp4").read_bytes()
    (tmp_path / "cut.mp4").write_bytes(data[: len(data) // 2])
    s = VideoSettings(fps=FPS, resize_short=0, crop=0, size=32, max_episode_frames=4, min_clip_frames=2)
    prov = Provenance(converter="test")
    eps = list(clip_episodes(Clip(str(tmp_path / "cut.mp4"), "street"), s, prov))
    assert eps and all(len(e) == 4 for e in eps)
    assert prov.skipped[0]["file"].endswith("cut.mp4") and "which are kept" in prov.skipped[0]["reason"]
    assert prov.dropped == {"clips cut short by a decoding error": 1}
    with pytest.raises(Exception, match="cut.mp4"):
        list(clip_episodes(Clip(str(tmp_path / "cut.mp4"), "street"), VideoSettings(**{**s.__dict__, "strict": True}), prov))
