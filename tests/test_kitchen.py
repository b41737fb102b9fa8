"""Franka Kitchen: the cabinet env, its renderer, the scripted expert and the failure-data converter.

Everything runs the real simulator (gymnasium-robotics FrankaKitchen-v1 on MuJoCo, rendered with
EGL in software) and the real command; datasets are read back with lerobot's LeRobotDataset.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from viva_lerobot import features as F
from viva_lerobot.data.card import read_viva_meta
from viva_lerobot.envs.kitchen import CabinetExpert, KitchenCabinetEnv, rollout, task_error
from viva_lerobot.scripts.convert import main as convert_main


def convert(*args):
    convert_main([*args, "--progress=false"])


def convert_error(capsys, *args) -> str:
    with pytest.raises(SystemExit) as e:
        convert(*args)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("viva-convert: error: franka_kitchen") or "viva-convert: error:" in err
    assert len(err.splitlines()) == 1, err
    return err


# --- the environment ---------------------------------------------------------------------------

def test_env_observations_actions_and_sparse_reward():
    env = KitchenCabinetEnv("slide", image_size=32)
    try:
        obs, info = env.reset(seed=0)
        assert obs["state"].shape == (59,) and obs["state"].dtype == np.float32
        assert obs["image"].shape == (32, 32, 3) and obs["image"].dtype == np.uint8
        assert env.observation_space.contains(obs)
        assert obs["image"].std() > 10, "a rendered kitchen, not a blank frame"
        assert not info["success"] and info["task_error"] == pytest.approx(0.37, abs=0.01)
        q0 = env.data.qpos[:7].copy()
        obs, r, term, trunc, info = env.step(np.full(9, 5.0))  # clipped to +1: every joint moves forward
        assert np.all(env.data.qpos[:4] > q0[:4]) and r == 0.0 and not term and not trunc
        # Sparse success from gymnasium-robotics' own test: the slide joint within 0.3 of its goal 0.37.
        env.data.qpos[19] = 0.2
        assert env.is_success() and task_error("slide", env.data.qpos) == pytest.approx(0.17, abs=1e-6)
        env.data.qpos[19] = 0.05
        assert not env.is_success()
    finally:
        env.close()


def test_env_ends_at_success_or_horizon():
    env = KitchenCabinetEnv("hinge", image_size=0, horizon=3)
    try:
        env.reset(seed=1)
        steps = [env.step(np.zeros(9)) for _ in range(3)]
        assert [s[3] for s in steps] == [False, False, True], "truncated at the horizon"
        assert all(s[1] == 0.0 and not s[2] for s in steps)
        assert "image" not in steps[0][0]
    finally:
        env.close()


def test_bad_env_options():
    from viva_lerobot.errors import VivaError

    with pytest.raises(VivaError, match="unknown kitchen task 'microwave'"):
        KitchenCabinetEnv("microwave")
    with pytest.raises(VivaError, match="horizon"):
        KitchenCabinetEnv("hinge", horizon=0)


# --- the expert --------------------------------------------------------------------------------

@pytest.mark.parametrize("task", ["hinge", "slide"])
def test_expert_opens_the_cabinet_without_noise(task):
    """The 50-seed figure is benchmarks/kitchen_expert.py's; here two seeds per task."""
    env = KitchenCabinetEnv(task, image_size=0)
    try:
        for seed in (0, 7):
            r = rollout(env, CabinetExpert(task), 0.0, np.random.default_rng(0), seed)
            assert r.success, f"{task} seed {seed}: final error {r.errors[-1]:.3f}"
            assert len(r) < 50 and r.successes[-1] and not r.successes[:-1].any(), "ends at the first success"
            assert np.all(np.abs(r.actions) <= 1.0)
    finally:
        env.close()


def test_idle_arm_never_succeeds():
    env = KitchenCabinetEnv("hinge", image_size=0)
    try:
        env.reset(seed=0)
        for _ in range(50):
            _, _, term, trunc, info = env.step(np.zeros(9))
        assert trunc and not term and not info["success"]
    finally:
        env.close()


# --- the converter -----------------------------------------------------------------------------

def test_failure_dataset_roundtrip_state_and_image(tmp_path):
    """A horizon too short for the expert makes every rollout a failure: 3 episodes in 2 shards."""
    out = tmp_path / "hinge"
    convert("--source.type=franka_kitchen", "--source.task=hinge", "--source.failures=3", "--source.horizon=12",
            "--source.image_size=32", "--source.noise=0.3", "--source.shard_failures=2", "--source.num_workers=1",
            "--dataset.repo_id=test/kitchen_hinge", f"--dataset.root={out}")
    ds = LeRobotDataset("test/kitchen_hinge", root=out)
    assert ds.meta.total_episodes == 3 and ds.meta.total_frames == 36
    assert ds.meta.robot_type == "franka_kitchen"
    feats = ds.meta.features
    assert feats[F.OBS_IMAGE]["dtype"] == "video" and tuple(feats[F.OBS_IMAGE]["shape"]) == (32, 32, 3)
    assert tuple(feats[F.OBS_STATE]["shape"]) == (59,) and tuple(feats[F.ACTION]["shape"]) == (9,)
    for key in (F.REWARD, F.SUCCESS, F.DONE):
        assert key in feats
    hf = ds.hf_dataset.with_format("numpy")
    actions = np.asarray(hf[F.ACTION])
    assert np.all(np.abs(actions) <= 1.0) and actions.std() > 0.1
    assert not np.asarray(hf[F.SUCCESS]).any() and not np.asarray(hf[F.REWARD]).any(), "failures only"
    done = np.asarray(hf[F.DONE]).reshape(-1)
    assert done.sum() == 3 and done[11] and done[23] and done[35]
    item = ds[12]  # the first frame of the second episode, decoded from its video by lerobot
    assert item[F.OBS_IMAGE].shape == (3, 32, 32) and float(item[F.OBS_IMAGE].std()) > 0.02
    state0 = np.asarray(item[F.OBS_STATE])
    assert state0.shape == (59,) and abs(state0[28]) < 0.01 and abs(state0[30]) < 0.01, "cabinets closed at the start"

    meta = read_viva_meta(out)
    extra = meta["extra"]
    assert extra["action_noise_std"] == 0.3 and extra["task"] == "hinge" and extra["horizon"] == 12
    assert extra["counts"] == {"attempts": 3, "successes_dropped": 0, "failures_kept": 3}
    per = extra["per_episode"]
    assert per["shard"] == [0, 0, 1] and per["attempt"] == [0, 1, 0] and len(set(per["reset_seed"])) == 3
    assert "mjRND_SHADOW" in extra["images"]["rendering"]
    card = (out / "README.md").read_text()
    assert "mjRND_SHADOW" in card and "action_noise_std" in card and "extra.per_episode" in card



def test_generation_is_seeded():
    """Attempt k of shard i draws from SeedSequence([seed, i, k]): the same options, the same episodes."""
    from viva_lerobot.converters.franka_kitchen import KitchenShard
    from viva_lerobot.data.episodes import Provenance

    def first(seed):
        shard = KitchenShard("slide", index=0, failures=1, noise=0.3, horizon=6, image_size=0, seed=seed,
                             max_attempts=2)
        return next(iter(shard(Provenance(converter="t")))).frames[F.ACTION]

    a, b, c = first(0), first(0), first(1)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 0.1


def test_successes_are_dropped_and_a_hopeless_shard_says_so(tmp_path, capsys):
    """Without noise the expert always opens the slide cabinet: every attempt is a dropped success."""
    out = tmp_path / "slide"
    err = convert_error(capsys, "--source.type=franka_kitchen", "--source.task=slide", "--source.failures=1",
                        "--source.noise=0", "--source.image_size=0", "--source.max_attempts=2",
                        "--source.num_workers=1", f"--dataset.root={out}")
    assert "found only 0 of 1 failures in 2 attempts at noise 0.0 (the expert succeeded 2 times)" in err
    assert not out.exists()


@pytest.mark.parametrize("args,needle", [
    (["--source.task=microwave"], "--source.task must be one of hinge, slide"),
    (["--source.noise=-0.1"], "--source.noise must be a non-negative number"),
    (["--source.failures=0"], "--source.failures must be at least 1"),
    (["--source.image_size=24"], "--source.image_size must be 0 (state only) or at least 32"),
    (["--source.horizon=1"], "--source.horizon must be at least 2"),
])
def test_bad_options_are_one_line_errors(tmp_path, capsys, args, needle):
    out = tmp_path / "x"
    err = convert_error(capsys, "--source.type=franka_kitchen", *args, f"--dataset.root={out}")
    assert needle in err, err
    assert not out.exists()


def test_no_opengl_context_is_a_one_line_error_that_says_what_to_set(tmp_path):
    """Without a display and with MUJOCO_GL unset (or glfw), MuJoCo cannot make a GL context; the converter
    says so in one line with the fix (MUJOCO_GL=egl), not a worker's traceback, and writes nothing. A
    subprocess: MuJoCo reads MUJOCO_GL when it is imported."""
    import os
    import subprocess
    import sys

    out = tmp_path / "slide"
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env.update(MUJOCO_GL="glfw", OMP_NUM_THREADS="1")
    p = subprocess.run([sys.executable, "-m", "viva_lerobot.scripts.convert", "--source.type=franka_kitchen",
                        "--source.task=slide", "--source.failures=1", "--source.num_workers=1", "--progress=false",
                        f"--dataset.root={out}"], env=env, capture_output=True, text=True, timeout=300,
                       check=False)
    assert p.returncode == 2, p.stderr[-2000:]
    err = [line for line in p.stderr.splitlines() if line.startswith("viva-convert: error:")]
    assert len(err) == 1, p.stderr[-2000:]
    assert "could not make an OpenGL context" in err[0] and "MUJOCO_GL=glfw" in err[0]
    assert "set MUJOCO_GL=egl" in err[0]
    assert "Traceback" not in p.stderr
    assert not out.exists()


# --- the method's own layout -------------------------------------------------------------------

def _method_file(path, n_traj=2, T=5, image=True, state=True):
    rng = np.random.default_rng(0)
    n = n_traj * T
    obs = {}
    if image:  # smooth pictures (video coding keeps them), a different one per step
        ramp = np.linspace(0, 200, 32)
        obs["image"] = np.stack([np.stack(np.broadcast_arrays(np.full((32, 32), 20.0 * i), ramp[:, None], ramp[None, :]),
                                          -1) for i in range(n)]).astype(np.uint8)
    if state:
        obs["state"] = rng.normal(size=(n, 59)).astype(np.float32)
    dones = np.zeros(n, np.float32)
    dones[T - 1::T] = 1
    np.save(path, {"observations": obs, "actions": rng.uniform(-1, 1, (n, 9)).astype(np.float32),
                   "rewards": np.zeros(n, np.float32), "dones_float": dones}, allow_pickle=True)
    return obs


def test_method_npy_layout_roundtrip(tmp_path):
    src = tmp_path / "hinge_failures.npy"
    obs = _method_file(src)
    out = tmp_path / "from_npy"
    convert("--source.type=franka_kitchen", "--source.task=hinge", f"--source.path={src}",
            "--dataset.repo_id=test/kitchen_npy", f"--dataset.root={out}")
    ds = LeRobotDataset("test/kitchen_npy", root=out)
    assert ds.meta.total_episodes == 2 and ds.meta.total_frames == 10
    np.testing.assert_allclose(np.asarray(ds.hf_dataset.with_format("numpy")[F.OBS_STATE]), obs["state"], atol=1e-6)
    img = (ds[6][F.OBS_IMAGE].permute(1, 2, 0).numpy() * 255)
    assert np.abs(img - obs["image"][6]).mean() < 8, "the same picture after lossy video coding"
    assert np.abs(img - obs["image"][0]).mean() > 15, "and not another one"
    assert read_viva_meta(out)["extra"]["trajectories"] == 2


def test_method_npy_that_runs_code_is_refused(tmp_path, capsys):
    import os

    class Payload:
        def __reduce__(self):
            return (os.system, ("touch " + str(tmp_path / "pwned"),))

    src = tmp_path / "evil.npy"
    np.save(src, {"observations": Payload(), "actions": np.zeros((2, 9))}, allow_pickle=True)
    err = convert_error(capsys, "--source.type=franka_kitchen", f"--source.path={src}", f"--dataset.root={tmp_path / 'o'}")
    assert str(src) in err and "refused to unpickle" in err and "system" in err
    assert not (tmp_path / "pwned").exists()


@pytest.mark.parametrize("case,needle", [
    ("missing", "missing key(s) ['dones_float']"),
    ("length", "rewards has 9 entries but actions has 10"),
    ("truncated", "last transition is not marked done"),
])
def test_method_npy_bad_input(tmp_path, capsys, case, needle):
    src = tmp_path / "bad.npy"
    n = 10
    d = {"observations": {"state": np.zeros((n, 59), np.float32)}, "actions": np.zeros((n, 9), np.float32),
         "rewards": np.zeros(n, np.float32), "dones_float": np.r_[np.zeros(n - 1), 1.0]}
    if case == "missing":
        del d["dones_float"]
    elif case == "length":
        d["rewards"] = np.zeros(n - 1)
    elif case == "truncated":
        d["dones_float"] = np.zeros(n)
    np.save(src, d, allow_pickle=True)
    err = convert_error(capsys, "--source.type=franka_kitchen", f"--source.path={src}", f"--dataset.root={tmp_path / 'o'}")
    assert str(src) in err and needle in err, err


def test_meta_is_json():
    # the per-episode lists written by the converter are plain JSON (guard against numpy ints)
    from viva_lerobot.converters.franka_kitchen import FrankaKitchenSource

    extra = FrankaKitchenSource(task="slide").describe(10, 0.8, 1)
    json.dumps(extra)
    assert extra["paper_failures"] == 630 and extra["failures_requested"] == 10


# --- the value figures (benchmarks/kitchen_value.py) at toy size -------------------------------

@pytest.mark.slow
def test_kitchen_value_benchmark_end_to_end(tmp_path):
    """The whole value pipeline at toy size: data, video pre-training, fine-tuning and scratch runs,
    held-out expert successes, curves. Checks the figures' structure and that the runs trained, not
    their quality (that is the figure of docs/results.md)."""
    import importlib.util
    import sys

    from conftest import ROOT, shared_videos

    videos = shared_videos()
    data = {}
    for task in ("hinge", "slide"):
        data[task] = tmp_path / task
        convert("--source.type=franka_kitchen", f"--source.task={task}", "--source.failures=2",
                "--source.horizon=12", "--source.image_size=32", "--source.noise=0.3", "--source.num_workers=1",
                f"--dataset.repo_id=test/{task}", f"--dataset.root={data[task]}")
    spec = importlib.util.spec_from_file_location("kitchen_value", ROOT / "benchmarks" / "kitchen_value.py")
    bench = importlib.util.module_from_spec(spec)
    sys.modules["kitchen_value"] = bench  # its dataclasses look their module up
    spec.loader.exec_module(bench)
    out = tmp_path / "kv"
    cfg = bench.BenchConfig(hinge_data=data["hinge"], slide_data=data["slide"], videos=videos, output_dir=out,
                            pretrain_steps=20, finetune_steps=20, heldout=2, untrained_seeds=1)
    result = bench.run(cfg)
    for task in ("hinge", "slide"):
        r = result["tasks"][task]
        for key in ("with_video_pretraining", "without_video_pretraining"):
            rhos = r[key]["per_rollout"]
            assert len(rhos) == 2 and all(-1.0 <= x <= 1.0 for x in rhos)
        assert len(r["heldout"]["reset_seeds"]) == 2
        assert (out / f"curves_{task}.png").stat().st_size > 10_000
        curves = json.loads((out / f"curves_{task}.json").read_text())["curves"]
        lengths = r["heldout"]["lengths"]
        assert [len(v) for v in curves["video pre-trained + fine-tuned"]["values"]] == lengths
    assert (out / "runs" / "hinge_video_pretrained_finetuned" / "final" / "model.safetensors").exists()
    assert json.loads((out / "value_figures.json").read_text())["tasks"].keys() == {"hinge", "slide"}


def test_leaving_out_geoms_outside_the_view_gives_the_same_images():
    """KitchenRenderer culls geoms whose bounding sphere is wholly outside the fixed camera's frustum: the
    images are bit-equal to drawing everything, over random arm poses of both tasks, and some geoms are left
    out (the arm's base is never in view)."""
    from viva_lerobot.envs.kitchen.render import KitchenRenderer

    rng = np.random.default_rng(0)
    for task in ("hinge", "slide"):
        env = KitchenCabinetEnv(task, image_size=0)
        full, culled = KitchenRenderer(env.model, 64, cull=False), KitchenRenderer(env.model, 64)
        left_out = []
        for ep in range(2):
            env.reset(seed=ep)
            for _ in range(25):
                env.step(rng.uniform(-1, 1, 9))
                a, b = full.render(env.data), culled.render(env.data)
                np.testing.assert_array_equal(a, b)
                left_out.append(len(culled._outside_view(env.data)))
        assert min(left_out) >= 1, left_out
        assert env.model.geom_group.max() < 5  # the groups are put back after each frame
        full.close(), culled.close()
        env.close()
