"""Maze converters: real datasets written by lerobot and read back by lerobot."""

import json
import subprocess
import sys

import h5py
import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from viva_lerobot import features as F
from viva_lerobot.converters.pointmaze import PointMazeSource, generate_pointmaze
from viva_lerobot.data.card import read_viva_meta
from viva_lerobot.mazes import MazeGrid, near_goal
from viva_lerobot.scripts.convert import main as convert_main


def column(ds: LeRobotDataset, key: str) -> np.ndarray:
    return np.asarray(ds.hf_dataset.with_format("numpy")[key])


def test_pointmaze_roundtrip_and_corruption(pointmaze_small):
    ds = LeRobotDataset("test/pm_small", root=pointmaze_small)
    meta = read_viva_meta(pointmaze_small)
    corr = meta["extra"]["corruption"]
    assert corr["dropped_episodes"] + corr["kept_episodes"] == 24
    assert corr["dropped_episodes"] > 0 and corr["kept_episodes"] == ds.meta.total_episodes
    assert meta["dropped"]["episodes within corrupt_radius of the goal"] == corr["dropped_episodes"]
    # The goal defaults to the centre of the paper's (D4RL's) goal cell, the radius to one cell.
    grid = MazeGrid.from_name("medium")
    np.testing.assert_allclose(corr["goal"], grid.cell_to_xy(np.array([6, 6])))
    assert corr["radius"] == 1.0
    # No kept frame comes within the radius; the source (regenerated, seeded) did.
    states = column(ds, F.OBS_STATE)
    assert not near_goal(states[:, :2], np.array(corr["goal"]), corr["radius"]).any()
    source = list(generate_pointmaze(PointMazeSource(episodes=24, episode_length=60, seed=3), grid))
    kept = [e for e in source if not near_goal(e.frames[F.OBS_STATE][:, :2], np.array(corr["goal"]), 1.0).any()]
    assert len(kept) == ds.meta.total_episodes
    for key in (F.OBS_STATE, F.ACTION, F.GOAL):
        np.testing.assert_array_equal(column(ds, key), np.concatenate([e.frames[key] for e in kept]))
    # Episode boundaries and done flags survive.
    assert ds.meta.total_frames == 60 * len(kept)
    done = column(ds, F.DONE).reshape(-1)
    assert done.sum() == len(kept) and done[59] and not done[:59].any()
    # lerobot's __getitem__ gives the same frame.
    item = ds[61]
    np.testing.assert_array_equal(item[F.OBS_STATE].numpy(), kept[1].frames[F.OBS_STATE][1])
    # The card names the converter, the command and what was dropped.
    card = (pointmaze_small / "README.md").read_text()
    assert "pointmaze" in card and "--source.corrupt=true" in card and f"{corr['dropped_episodes']} episodes" in card


def test_pointmaze_is_seeded_and_controller_reaches_goals():
    grid = MazeGrid.from_name("medium")
    a = list(generate_pointmaze(PointMazeSource(episodes=6, episode_length=200, seed=1), grid))
    b = list(generate_pointmaze(PointMazeSource(episodes=6, episode_length=200, seed=1), grid))
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.frames[F.OBS_STATE], y.frames[F.OBS_STATE])
    # The BFS waypoint controller reaches its goals despite the action noise.
    assert sum(int(e.frames[F.SUCCESS].sum()) for e in a) >= 6
    # The point never sits inside a wall cell.
    for e in a:
        cells = grid.xy_to_cell(e.frames[F.OBS_STATE][:, :2])
        assert not grid.walls[cells[:, 0], cells[:, 1]].any()


def write_d4rl(path, lengths=(50, 30, 20), terminal_at=1, obs_dim=29, drop=None, override=None):
    """A D4RL-layout hdf5 file with random-walk episodes; episode 1 ends on a terminal, the others on timeouts."""
    rng = np.random.default_rng(0)
    n = sum(lengths)
    obs = np.cumsum(rng.normal(0, 0.3, size=(n, obs_dim)), axis=0).astype(np.float32)
    terminals = np.zeros(n, bool)
    timeouts = np.zeros(n, bool)
    ends = np.cumsum(lengths) - 1
    for k, e in enumerate(ends):
        (terminals if k == terminal_at else timeouts)[e] = True
    data = {"observations": obs, "actions": rng.uniform(-1, 1, (n, 8)).astype(np.float32),
            "rewards": terminals.astype(np.float32), "terminals": terminals, "timeouts": timeouts,
            "infos/goal": np.tile([32.0, 24.0], (n, 1)).astype(np.float32)}
    data.update(override or {})
    with h5py.File(path, "w") as f:
        for k, v in data.items():
            if k != drop:
                f.create_dataset(k, data=v)
    return data


def test_d4rl_hdf5_roundtrip(tmp_path):
    src = tmp_path / "antmaze.hdf5"
    data = write_d4rl(src)
    out = tmp_path / "am"
    convert_main(["--source.type=d4rl_maze", f"--source.path={src}", "--dataset.repo_id=test/am", f"--dataset.root={out}",
                  "--progress=false"])
    ds = LeRobotDataset("test/am", root=out)
    assert ds.meta.total_episodes == 3 and ds.meta.total_frames == 100
    lengths = [ep["dataset_to_index"] - ep["dataset_from_index"] for ep in ds.meta.episodes]
    assert lengths == [50, 30, 20]
    np.testing.assert_array_equal(column(ds, F.OBS_STATE), data["observations"])
    np.testing.assert_array_equal(column(ds, F.ACTION), data["actions"])
    np.testing.assert_array_equal(column(ds, F.SUCCESS).reshape(-1), data["terminals"])
    meta = read_viva_meta(out)
    assert meta["extra"]["coordinates"] == "d4rl" and meta["extra"]["eval_goal"] == [32.0, 24.0]


def test_d4rl_corruption_uses_d4rl_goal(tmp_path):
    src = tmp_path / "antmaze.hdf5"
    n = 60
    obs = np.zeros((n, 29), np.float32)
    obs[:20, :2] = [0, 0]          # episode 0 stays at the start
    obs[20:40, :2] = [31, 23.5]    # episode 1 passes within 4 of D4RL's large goal (32, 24)
    obs[40:, :2] = [16, 8]         # episode 2 elsewhere
    timeouts = np.zeros(n, bool)
    timeouts[[19, 39, 59]] = True
    write_d4rl(src, lengths=(20, 20, 20), override={"observations": obs, "timeouts": timeouts,
                                                    "terminals": np.zeros(n, bool)})
    out = tmp_path / "am_c"
    convert_main(["--source.type=d4rl_maze", f"--source.path={src}", "--source.corrupt=true",
                  "--source.corrupt_radius=4", f"--dataset.root={out}", "--dataset.repo_id=test/am_c", "--progress=false"])
    ds = LeRobotDataset("test/am_c", root=out)
    assert ds.meta.total_episodes == 2
    assert read_viva_meta(out)["extra"]["corruption"] == {"goal": [32.0, 24.0], "radius": 4.0,
                                                          "dropped_episodes": 1, "kept_episodes": 2}


def _convert_cli(*args):
    return subprocess.run([sys.executable, "-m", "viva_lerobot.scripts.convert", *args, "--progress=false"],
                          capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("case,needle", [
    ("missing_key", "missing key(s) ['timeouts']"),
    ("wrong_shape", "'actions' has 99 rows"),
    ("wrong_dtype", "'observations' must be floating point"),
    ("empty", "file is empty"),
    ("truncated", "not a readable hdf5 file"),
    ("absent", "file does not exist"),
])
def test_d4rl_bad_input(tmp_path, case, needle):
    src = tmp_path / "bad.hdf5"
    if case == "missing_key":
        write_d4rl(src, drop="timeouts")
    elif case == "wrong_shape":
        write_d4rl(src, override={"actions": np.zeros((99, 8), np.float32)})
    elif case == "wrong_dtype":
        write_d4rl(src, override={"observations": np.zeros((100, 29), np.int64)})
    elif case == "empty":
        src.write_bytes(b"")
    elif case == "truncated":
        write_d4rl(src)
        src.write_bytes(src.read_bytes()[:3000])
    out = tmp_path / "out"
    r = _convert_cli("--source.type=d4rl_maze", f"--source.path={src}", f"--dataset.root={out}")
    assert r.returncode == 2, r.stderr
    assert str(src) in r.stderr and needle in r.stderr, r.stderr
    assert not out.exists() and not list(tmp_path.glob(".out.tmp-*")), "nothing written"


def test_existing_output_is_kept_unless_overwrite(tmp_path):
    out = tmp_path / "pm"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    r = _convert_cli("--source.type=pointmaze", "--source.episodes=2", "--source.episode_length=10", f"--dataset.root={out}")
    assert r.returncode == 2 and "already exists" in r.stderr
    assert (out / "keep.txt").read_text() == "mine"


def test_lerobot_merges_converted_datasets(tmp_path):
    """lerobot's own tooling accepts the output: lerobot-edit-dataset merges two converted datasets."""
    roots = []
    for seed in (0, 1):
        root = tmp_path / f"pm{seed}"
        convert_main(["--source.type=pointmaze", "--source.episodes=3", "--source.episode_length=20",
                      f"--source.seed={seed}", f"--dataset.repo_id=test/pm{seed}", f"--dataset.root={root}", "--progress=false"])
        roots.append(root)
    merged = tmp_path / "merged"
    exe = __import__("shutil").which("lerobot-edit-dataset") or str(
        __import__("pathlib").Path(sys.executable).parent / "lerobot-edit-dataset")
    r = subprocess.run([exe, "--new_repo_id=test/merged", f"--new_root={merged}", "--operation.type=merge",
                        "--operation.repo_ids=[test/pm0, test/pm1]", f"--operation.roots=[{roots[0]}, {roots[1]}]"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    ds = LeRobotDataset("test/merged", root=merged)
    assert ds.meta.total_episodes == 6 and ds.meta.total_frames == 120
    parts = [column(LeRobotDataset(f"test/pm{s}", root=roots[s]), F.OBS_STATE) for s in (0, 1)]
    np.testing.assert_array_equal(column(ds, F.OBS_STATE), np.concatenate(parts))
    info = json.loads((merged / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v3.0"
