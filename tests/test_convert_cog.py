"""`--source.type=cog` and `--source.type=roboverse`: COG-layout files in, LeRobot datasets out.

COG's released files cannot be downloaded here (a Google Drive folder), so the fixtures are files
in their exact layout: one written by running the original RoboVerse's own scripted_collect.py
logic (`collect_one_traj` + `np.save`, through the oracle; skipped where the original is absent)
and others written from the port's trajectories in the same layout.
"""

from __future__ import annotations

import pickle
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import viva_lerobot.envs.roboverse  # noqa: F401
from viva_lerobot import features as F
from viva_lerobot.envs.roboverse.collect import collect_trajectory
from roboverse_original import Original, unavailable_reason
from viva_lerobot.envs.roboverse.policies import make_policy
from viva_lerobot.scripts.convert import main as convert_main


def port_trajectories(env_id: str, policy: str, n: int, steps: int, seed: int = 0) -> list[dict]:
    env = gym.make(f"viva/{env_id}")
    rng = np.random.default_rng(seed)
    pol = make_policy(policy, env, rng)
    try:
        return [collect_trajectory(env, pol, steps, 0.1, "grasp_success_target", rng, seed=seed + i)[0]
                for i in range(n)]
    finally:
        env.close()


@pytest.fixture(scope="module")
def grasp_file(tmp_path_factory) -> Path:
    """pickplace_prior.npy in COG's layout: 3 grasp attempts of 12 steps on the port."""
    path = tmp_path_factory.mktemp("cog") / "pickplace_prior.npy"
    np.save(path, port_trajectories("Widow250PickTray-v0", "grasp", 3, 12))
    return path


def convert(tmp_path, *args) -> Path:
    root = tmp_path / "out"
    convert_main([*args, "--dataset.repo_id=test/cog", f"--dataset.root={root}", "--progress=false"])
    return root


def read_back(root: Path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset("test/cog", root=root)


def test_cog_file_becomes_a_lerobot_dataset(grasp_file, tmp_path):
    root = convert(tmp_path, "--source.type=cog", f"--source.path={grasp_file}")
    ds = read_back(root)
    trajs = np.load(grasp_file, allow_pickle=True)  # our own fixture: safe to load fully here
    lengths = [len(t["observations"]) + 1 for t in trajs]
    assert ds.meta.total_episodes == 3 and ds.meta.total_frames == sum(lengths)
    for key in (F.OBS_IMAGE, F.OBS_STATE, F.OBJECT_POSITION, F.ACTION, F.REWARD, F.TERMINAL, F.SUCCESS,
                F.info_key("grasp_success"), F.info_key("place_success_target")):
        assert key in ds.meta.features, key
    assert ds.meta.features[F.OBS_IMAGE]["shape"] == (48, 48, 3)
    # the task and the success flag come from COG's file name
    assert ds.meta.tasks.index.tolist() == ["pick up the object"]
    ep = trajs[1]
    start = lengths[0]
    T = len(ep["observations"])
    for t in (0, T - 1, T):  # first step, last step, the final frame (the last next_observation)
        frame = ds[start + t]
        obs = ep["observations"][t] if t < T else ep["next_observations"][-1]
        img = (frame[F.OBS_IMAGE].numpy().transpose(1, 2, 0) * 255).round().astype(np.uint8)
        np.testing.assert_array_equal(img, obs["image"])  # lossless PNG frames
        np.testing.assert_allclose(frame[F.OBS_STATE].numpy(), obs["state"], atol=1e-6)
        if t < T:
            np.testing.assert_allclose(frame[F.ACTION].numpy(), ep["actions"][t], atol=1e-6)
            assert bool(frame[F.SUCCESS]) == bool(ep["env_infos"][t]["grasp_success_target"])
            assert float(frame[F.REWARD]) == ep["rewards"][t]
        else:  # no step from the final frame
            assert not frame[F.ACTION].numpy().any() and float(frame[F.REWARD]) == 0.0
    meta = __import__("json").loads((root / "meta" / "viva.json").read_text())
    assert meta["extra"]["cog"]["trajectories"] == 3
    assert meta["extra"]["cog"]["agent_infos_not_kept"] == ["done"]


def test_image_layouts_give_the_same_frames(grasp_file, tmp_path):
    """(48, 48, 3) uint8, (3, 48, 48) and RoboVerse's live flat CHW floats in [0, 1] are the same frames."""
    trajs = list(np.load(grasp_file, allow_pickle=True))[:1]
    for obs in trajs[0]["observations"] + trajs[0]["next_observations"]:
        obs["image"] = np.float32(obs["image"].transpose(2, 0, 1).flatten()) / 255.0
    flat = tmp_path / "flat.npy"
    np.save(flat, trajs)
    chw = np.load(grasp_file, allow_pickle=True)[:1]
    for obs in chw[0]["observations"] + chw[0]["next_observations"]:
        obs["image"] = obs["image"].transpose(2, 0, 1)
    np.save(tmp_path / "chw.npy", chw)
    ref = read_back(convert(tmp_path / "a", "--source.type=cog", f"--source.path={grasp_file}"))
    for name in ("flat", "chw"):
        ds = read_back(convert(tmp_path / name, "--source.type=cog", f"--source.path={tmp_path / name}.npy",
                               "--source.task=grasp"))
        for i in (0, ds.meta.total_frames - 1):
            np.testing.assert_array_equal(ds[i][F.OBS_IMAGE].numpy(), ref[i][F.OBS_IMAGE].numpy())
        assert ds.meta.tasks.index.tolist() == ["grasp"]


@pytest.mark.skipif(unavailable_reason() is not None, reason=unavailable_reason() or "")
def test_file_written_by_the_originals_scripted_collect(tmp_path):
    """RoboVerse's scripted_collect.py logic writes the file; the name tells the env and its success flag."""
    path = tmp_path / "scripted_Widow250PickTray-v0_2026-12-16T10-00-00.npy"
    with Original() as o:
        stats = o.collect("Widow250PickTray-v0", "pickplace", 2, 30, 0.1, "place_success_target", save_all=True,
                          seed=0, out=str(path))
    assert stats["saved"] == 2
    ds = read_back(convert(tmp_path, "--source.type=cog", f"--source.path={path}"))
    assert ds.meta.total_episodes == 2 and ds.meta.total_frames == 2 * 31
    assert ds.meta.tasks.index.tolist() == ["put the object in the tray"]
    succ = np.array([bool(ds[i][F.SUCCESS]) for i in range(ds.meta.total_frames)])
    placed = np.array([bool(ds[i][F.info_key("place_success_target")]) for i in range(ds.meta.total_frames)])
    np.testing.assert_array_equal(succ, placed)  # next.success is the task's flag
    assert int(succ[[29, 60]].sum()) == stats["successes"]  # the flag at each attempt's last step


# --- the restricted unpickler -------------------------------------------------------------------

class _Payload:
    """Unpickling this calls os.system: the crafted file's attack."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        import os

        return (os.system, (f"touch {self.marker}",))


def _crafted_npy(path: Path, marker: Path) -> None:
    from numpy.lib import format as npy_format

    with open(path, "wb") as f:
        npy_format.write_array_header_1_0(f, {"descr": "|O", "fortran_order": False, "shape": (1,)})
        pickle.dump([{"observations": _Payload(marker)}], f, protocol=4)


def test_crafted_pickle_is_refused_and_runs_nothing(tmp_path, capsys):
    marker, path = tmp_path / "pwned", tmp_path / "crafted.npy"
    _crafted_npy(path, marker)
    # the payload is live: numpy's own loader with allow_pickle runs it (in a throw-away process)
    live = tmp_path / "live"
    _crafted_npy(tmp_path / "live.npy", live)
    subprocess.run([sys.executable, "-c", f"import numpy; numpy.load({str(tmp_path / 'live.npy')!r}, "
                    "allow_pickle=True)"], check=False, capture_output=True)
    assert live.exists()
    # the converter refuses it before calling anything
    with pytest.raises(SystemExit) as e:
        convert_main(["--source.type=cog", f"--source.path={path}", f"--dataset.root={tmp_path / 'out'}",
                      "--progress=false"])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(path) in err[0] and "refused to unpickle" in err[0] and "system" in err[0]
    assert not marker.exists()
    assert not (tmp_path / "out").exists()


def test_restricted_unpickler_reads_numpy_1_pickles(grasp_file, tmp_path):
    """COG's files were written by numpy 1.x, whose pickles name numpy.core.multiarray."""
    from viva_lerobot.data.safe_npy import load_npy

    raw = grasp_file.read_bytes()
    old = raw.replace(b"\x8c\x16numpy._core.multiarray", b"\x8c\x15numpy.core.multiarray")
    assert old != raw
    p = tmp_path / "old.npy"
    p.write_bytes(old)
    a, b = load_npy(p), load_npy(grasp_file)
    np.testing.assert_array_equal(a[0]["observations"][3]["image"], b[0]["observations"][3]["image"])


# --- bad input ------------------------------------------------------------------------------------

def _bad(tmp_path, name, trajs=None, raw: bytes | None = None) -> Path:
    p = tmp_path / name
    if raw is not None:
        p.write_bytes(raw)
    else:
        np.save(p, trajs, allow_pickle=True)
    return p


def _expect_error(tmp_path, capsys, path: Path, *needles):
    out = tmp_path / f"out_{path.stem}"
    with pytest.raises(SystemExit) as e:
        convert_main(["--source.type=cog", f"--source.path={path}", f"--dataset.root={out}", "--progress=false",
                      "--source.task=t"])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("viva-convert: error: ") and str(path) in err[0], err[0]
    for n in needles:
        assert n in err[0], err[0]
    assert not out.exists() and not list(tmp_path.glob(f".{out.name}*"))  # nothing written, no temp left


def test_bad_input_one_line_exit_2_nothing_written(grasp_file, tmp_path, capsys):
    raw = grasp_file.read_bytes()
    good = list(np.load(grasp_file, allow_pickle=True))
    _expect_error(tmp_path, capsys, _bad(tmp_path, "truncated.npy", raw=raw[: len(raw) // 2]), "truncated")
    _expect_error(tmp_path, capsys, _bad(tmp_path, "text.npy", raw=b"observations,actions\n1,2\n"),
                  "not a NumPy .npy file")
    _expect_error(tmp_path, capsys, tmp_path / "absent.npy", "file not found")
    no_rewards = [dict(t) for t in good]
    del no_rewards[1]["rewards"]
    _expect_error(tmp_path, capsys, _bad(tmp_path, "missing.npy", no_rewards), "trajectory 1", "'rewards'")
    ragged = [dict(t) for t in good]
    ragged[2]["actions"] = ragged[2]["actions"][:-1]
    _expect_error(tmp_path, capsys, _bad(tmp_path, "ragged.npy", ragged), "trajectory 2", "ragged")
    small = [dict(t) for t in good]
    small[0]["observations"] = [dict(o, image=o["image"][:32, :32]) for o in small[0]["observations"]]
    _expect_error(tmp_path, capsys, _bad(tmp_path, "small.npy", small), "trajectory 0 step 0",
                  "(32, 32, 3)")
    above = [dict(t) for t in good]
    above[1]["observations"] = [dict(o, image=o["image"] / 100.0) for o in above[1]["observations"]]
    _expect_error(tmp_path, capsys, _bad(tmp_path, "range.npy", above), "expected [0, 1]")
    _expect_error(tmp_path, capsys, _bad(tmp_path, "plain.npy", raw=_plain_npy()), "object array")


def _plain_npy() -> bytes:
    import io

    buf = io.BytesIO()
    np.save(buf, np.zeros((4, 3)))
    return buf.getvalue()


# --- generation on the port: --source.type=roboverse ----------------------------------------------

GEN = ["--source.type=roboverse", "--source.env=Widow250PickTray-v0", "--source.policy=grasp", "--source.episodes=3",
       "--source.steps=6", "--source.shard_episodes=2", "--source.seed=5", "--progress=false"]


def _actions(root: Path) -> np.ndarray:
    ds = read_back(root)
    return np.stack([ds[i][F.ACTION].numpy() for i in range(ds.meta.total_frames)])


def test_generation_in_process(tmp_path):
    root = tmp_path / "gen"
    convert_main(["--source.type=roboverse", "--source.env=Widow250PickTray-v0", "--source.policy=grasp",
                  "--source.episodes=2", "--source.steps=6", "--source.num_workers=1", "--progress=false",
                  "--dataset.repo_id=test/cog", f"--dataset.root={root}"])
    ds = read_back(root)
    assert ds.meta.total_episodes == 2 and ds.meta.total_frames == 2 * 7  # 6 steps + the final frame each
    assert ds.meta.tasks.index.tolist() == ["put the object in the tray"]
    meta = __import__("json").loads((root / "meta" / "viva.json").read_text())
    assert meta["extra"]["counts"] == {"attempts": 2, "successes": 0, "kept": 2}  # 6 steps cannot place it
    assert meta["extra"]["roboverse"]["policy"] == "grasp" and meta["extra"]["roboverse"]["noise"] == 0.1
    assert set(ds.meta.features) >= {F.OBS_IMAGE, F.SUCCESS, F.info_key("place_success_target"), F.TERMINAL}


@pytest.mark.slow
def test_generation_in_worker_processes(tmp_path):
    """Two shards written by two worker processes; each shard's episodes follow from its own seed."""
    from viva_lerobot.converters.roboverse import GenerationShard, RoboverseSource, env_schema
    from viva_lerobot.data.episodes import Provenance

    root = tmp_path / "gen"
    convert_main([*GEN, "--source.num_workers=2", "--dataset.repo_id=test/cog", f"--dataset.root={root}"])
    ds = read_back(root)
    assert ds.meta.total_episodes == 3 and ds.meta.total_frames == 3 * 7  # 6 steps + the final frame each
    assert ds.meta.tasks.index.tolist() == ["put the object in the tray"]
    meta = __import__("json").loads((root / "meta" / "viva.json").read_text())
    assert meta["extra"]["counts"]["attempts"] == 3 and meta["extra"]["shards"]["count"] == 2
    assert set(ds.meta.features) >= {F.OBS_IMAGE, F.SUCCESS, F.info_key("place_success_target"), F.TERMINAL}
    # the second shard regenerated here gives the dataset's last episode, action for action
    src = RoboverseSource(env="Widow250PickTray-v0", policy="grasp", episodes=3, steps=6, shard_episodes=2, seed=5)
    gen, _ = src.resolve()
    (ep,) = list(GenerationShard(gen, 1, 1, env_schema(gen.env))(Provenance(converter="t")))
    np.testing.assert_allclose(_actions(root)[14:], ep.frames[F.ACTION], atol=1e-7)


@pytest.mark.slow
def test_generation_resumes_to_the_same_data(tmp_path, capsys):
    straight = tmp_path / "straight"
    convert_main([*GEN, "--source.num_workers=1", "--dataset.repo_id=test/cog", f"--dataset.root={straight}"])
    # interrupted after one shard (exit 2, a clear line), then resumed: the same data as the straight run
    resumed = tmp_path / "resumed"
    with pytest.raises(SystemExit) as e:
        convert_main([*GEN, "--source.num_workers=1", "--source.max_shards_per_run=1", "--dataset.repo_id=test/cog",
                      f"--dataset.root={resumed}"])
    assert e.value.code == 2 and "rerun the same command" in capsys.readouterr().err
    assert not resumed.exists()
    convert_main([*GEN, "--source.num_workers=1", "--dataset.repo_id=test/cog", f"--dataset.root={resumed}"])
    meta = __import__("json").loads((resumed / "meta" / "viva.json").read_text())
    assert meta["extra"]["shards"]["reused_from_earlier_run"] == 1
    np.testing.assert_array_equal(_actions(resumed), _actions(straight))


def test_generation_settings_errors(tmp_path, capsys):
    for args, needle in ((["--source.env=Widow250Fly-v0", "--source.policy=grasp"], "not a RoboVerse id"),
                         (["--source.dataset=pickplace_prior", "--source.accept_key=flying"], "not an info flag"),
                         (["--source.dataset=nope"], "unknown COG dataset")):
        with pytest.raises(SystemExit) as e:
            convert_main(["--source.type=roboverse", *args, "--source.episodes=1", f"--dataset.root={tmp_path / 'x'}"])
        assert e.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and needle in err[0], err
        assert not (tmp_path / "x").exists()


def test_training_index_reads_the_png_frames(grasp_file, tmp_path):
    """The trainers' frame cache decodes PNG-stored frames (image, not video, features) exactly."""
    from viva_lerobot.data.index import EpisodeIndex

    root = convert(tmp_path, "--source.type=cog", f"--source.path={grasp_file}")
    index = EpisodeIndex([root], keys=[F.OBS_IMAGE], cache_dir=tmp_path / "cache", progress=False)
    trajs = np.load(grasp_file, allow_pickle=True)
    frames = index.frames(F.OBS_IMAGE)
    T = len(trajs[0]["observations"])
    np.testing.assert_array_equal(frames[3], trajs[0]["observations"][3]["image"])
    np.testing.assert_array_equal(frames[T], trajs[0]["next_observations"][-1]["image"])
    np.testing.assert_array_equal(frames[T + 1], trajs[1]["observations"][0]["image"])
