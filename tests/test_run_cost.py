"""What a whole RL run costs, cut without changing what it learns (benchmarks/rl_run_cost.py measures it):

- every env has the `render_images` switch, and a run whose policy and value read no image never calls
  the renderer (RoboVerse's pybullet camera, counted at the real function);
- the evaluation schedule: the tables' two points (halfway, final) with `eval_episodes`, curve points
  with `curve_episodes` from `eval_from` on;
- the frozen value's goal is encoded once, and V is the same as encoding it with every state;
- the same seed gives the same training transitions and the same agent whatever the evaluation schedule.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from test_rl_visual import reach_prior  # noqa: F401  (a fixture: expert PixelReach rollouts as a LeRobot dataset)

from viva_lerobot.refs import DatasetRef, ValueRef
from viva_lerobot.rl.config import RLConfig
from viva_lerobot.rl.evaluation import eval_episodes_at
from viva_lerobot.rl.runner import run


@pytest.fixture
def count_roboverse_renders(monkeypatch):
    """Counts calls of the RoboVerse port's real camera function (it still renders)."""
    from viva_lerobot.envs.roboverse import scene

    calls = {"n": 0}
    real = scene.render

    def counted(*a, **k):
        calls["n"] += 1
        return real(*a, **k)

    monkeypatch.setattr(scene, "render", counted)
    return calls


def test_roboverse_env_renders_only_when_asked(count_roboverse_renders):
    from viva_lerobot.envs.roboverse import Widow250Env

    env = Widow250Env("pick_tray")
    obs, _ = env.reset(seed=0)
    assert obs["image"].shape == (48, 48, 3) and count_roboverse_renders["n"] == 1
    env.render_images = False
    obs, *_ = env.step(np.zeros(8, np.float32))
    assert "image" not in obs and count_roboverse_renders["n"] == 1
    assert obs["state"].shape == (10,) and obs["object_position"].shape == (3,)
    env.render_images = True
    obs, *_ = env.step(np.zeros(8, np.float32))
    assert obs["image"].shape == (48, 48, 3) and count_roboverse_renders["n"] == 2
    env.close()


def _make_env(name: str):
    if name == "toy":
        from viva_lerobot.envs.toy import PixelReach

        return PixelReach(size=16)
    if name == "roboverse":
        from viva_lerobot.envs.roboverse import Widow250Env

        return Widow250Env("pick_tray")
    pytest.importorskip("gymnasium_robotics")
    from viva_lerobot.envs.kitchen.env import KitchenCabinetEnv

    return KitchenCabinetEnv("slide", image_size=16, horizon=3)


@pytest.mark.parametrize("name", ["toy", "roboverse", "kitchen"])
def test_every_toolkit_env_has_the_one_render_switch(name):
    """The three envs share RenderSwitch: off, neither the space nor the observations hold "image";
    on again, the space is the one the env started with."""
    from viva_lerobot.envs.render_switch import RenderSwitch

    env = _make_env(name)
    assert isinstance(env, RenderSwitch) and type(env).render_images is RenderSwitch.render_images
    start = env.observation_space
    assert env.render_images is True and "image" in start.spaces
    env.render_images = 0  # any falsy value: stored as a bool
    assert env.render_images is False and "image" not in env.observation_space.spaces
    obs, _ = env.reset(seed=0)
    assert set(obs) == set(env.observation_space.spaces) and "image" not in obs
    env.render_images = True
    obs, _ = env.reset(seed=0)
    assert env.observation_space == start and obs["image"].shape == start["image"].shape
    env.close()


def test_a_state_run_on_roboverse_never_renders(tmp_path, count_roboverse_renders):
    from viva_lerobot.rl.agent import SACRLPDConfig
    from viva_lerobot.rl.envs import RoboverseEnvConfig

    cfg = RLConfig(method="sac", env=RoboverseEnvConfig(episode_length=10), steps=40, start_training=20,
                   eval_freq=20, eval_episodes=1, output_dir=tmp_path / "sac", progress=False, reward_shift=0.0,
                   agent=SACRLPDConfig(num_critics=2, critic_subset=2, hidden_dims=(32, 32), batch_size=16,
                                       precision="no"))
    result = run(cfg)
    assert len(result["history"]) == 2  # halfway and final: the schedule ran its evaluations
    assert count_roboverse_renders["n"] == 0


def test_the_evaluation_schedule():
    cfg = RLConfig(steps=6000, eval_freq=1000, eval_episodes=10, curve_episodes=3, eval_from=1500)
    points = {s: eval_episodes_at(cfg, s) for s in range(1, cfg.steps + 1) if eval_episodes_at(cfg, s)}
    assert points == {2000: 3, 3000: 10, 4000: 3, 5000: 3, 6000: 10}
    old = RLConfig(steps=6000, eval_freq=500, eval_episodes=5)  # the defaults keep the old rule
    assert [s for s in range(1, 6001) if eval_episodes_at(old, s)] == list(range(500, 6001, 500))
    assert all(eval_episodes_at(old, s) == 5 for s in range(500, 6001, 500))


def test_the_goal_is_encoded_once_and_gives_the_same_values(tmp_path):
    from viva_lerobot.icvf.config import D4PGEncoderConfig, MLPEncoderConfig, MonolithicConfig
    from viva_lerobot.icvf.model import ICVFValue
    from viva_lerobot.rl.frozen_value import FrozenValue

    for encoder in ("mlp", "d4pg"):
        if encoder == "mlp":
            cfg = MonolithicConfig(encoder=MLPEncoderConfig(hidden_dims=[32, 32]), hidden_dims=[32, 32],
                                   obs_shape=[7], obs_key="observation.state")
        else:
            cfg = MonolithicConfig(encoder=D4PGEncoderConfig(channels=[8, 8], latent_dim=16), hidden_dims=[32, 32],
                                   obs_shape=[16, 16, 3], obs_key="observation.image")
        torch.manual_seed(0)
        model = ICVFValue(cfg)
        model.save_pretrained(tmp_path / encoder)
        fv = FrozenValue(tmp_path / encoder)
        rng = np.random.default_rng(0)
        if encoder == "mlp":
            obs, goal = rng.normal(size=(33, 7)).astype(np.float32), rng.normal(size=7).astype(np.float32)
        else:
            obs, goal = (rng.integers(0, 256, (33, 16, 16, 3), dtype=np.uint8),
                         rng.integers(0, 256, (16, 16, 3), dtype=np.uint8))
        calls = {"n": 0}
        real_embed = fv.model.embed

        def counted(x, real_embed=real_embed):
            calls["n"] += len(x)
            return real_embed(x)

        fv.model.embed = counted
        v_once = np.concatenate([fv.values(obs[i:i + 1], goal) for i in range(len(obs))])
        assert calls["n"] == len(obs) + 1  # every state once, the goal once for all 33 calls
        fv.model.embed = real_embed
        # the goal encoded with every state (expanded to the batch): the same V
        v_each = np.concatenate([model.value(torch.as_tensor(obs[i:i + 1]), torch.as_tensor(goal)[None]).numpy()
                                 for i in range(len(obs))])
        np.testing.assert_allclose(v_once, v_each, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(fv.values(obs, goal), v_each, rtol=1e-5, atol=1e-5)  # a batch, one goal
        # Another goal replaces the kept one.
        np.testing.assert_allclose(fv.values(obs, goal[::-1].copy()),
                                   model.value(torch.as_tensor(obs), torch.as_tensor(goal[::-1].copy())[None]).numpy(),
                                   rtol=1e-5, atol=1e-5)


def test_the_evaluation_schedule_leaves_the_training_transitions_and_updates_unchanged(tmp_path, reach_prior):
    """viva on PixelReach with a state value and the goal from a held-out dataset: the old evaluation schedule
    (a point every 50 steps, 4 episodes each) against the new one (the tables' two points with 4, curve points with
    1), same seed: the same replay buffer and the same agent, bit for bit."""
    from test_rl_visual import _cfg

    from viva_lerobot.rl.prior import GoalConfig
    from viva_lerobot.scripts.train import main as train

    train([f"--dataset.root={reach_prior}", f"--output_dir={tmp_path / 'value'}", "--dataset.obs_key=observation.state",
           "--model.type=monolithic", "--model.hidden_dims=[32,32]", "--steps=20", "--log_freq=10", "--optimizer.batch_size=32", "--tracker=none",
           "--num_workers=0", "--mixed_precision=no", f"--dataset.cache_dir={tmp_path / 'cache'}"])
    value_dir = tmp_path / "value" / "final"
    import shutil

    held_out = tmp_path / "held_out"
    shutil.copytree(reach_prior, held_out)
    state = _cfg(tmp_path, "x").env
    state.policy_obs = "state"
    common = dict(method="viva", env=state, dataset=DatasetRef(reach_prior), value=ValueRef(value_dir), steps=300, start_training=100,
                  beta=0.1, goal=GoalConfig(dataset=DatasetRef(held_out), episode=0, frame=-1), keep_replay=True)
    old = run(_cfg(tmp_path, "old", eval_freq=50, eval_episodes=4, **common))
    new = run(_cfg(tmp_path, "new", eval_freq=50, eval_episodes=4, curve_episodes=1, eval_from=200, **common))
    assert [h["step"] for h in old["history"]] == list(range(50, 301, 50))
    assert [(h["step"], h["eval_episodes"]) for h in new["history"]] == [(150, 4), (200, 1), (250, 1), (300, 4)]
    # The tables' points are the same evaluations.
    assert old["halfway_success"] == new["halfway_success"] and old["final_success"] == new["final_success"]
    with np.load(tmp_path / "old" / "replay.npz") as a, np.load(tmp_path / "new" / "replay.npz") as b:
        assert sorted(a.files) == sorted(b.files) and int(a["size"]) == 300
        for k in a.files:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    from safetensors.torch import load_file

    flat_a, flat_b = (load_file(tmp_path / run / "agent_final" / "model.safetensors") for run in ("old", "new"))
    assert flat_a.keys() == flat_b.keys() and flat_a
    for k in flat_a:
        assert torch.equal(flat_a[k], flat_b[k]), k


def test_the_gpu_check_runs_dry_on_the_cpu():
    """benchmarks/gpu_check.sh --dry: the GPU check's commands at tiny sizes on the CPU, so the script is known
    to work before a GPU machine is at hand (its time there is short)."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    p = subprocess.run(["bash", str(root / "benchmarks" / "gpu_check.sh"), "--dry"], capture_output=True, text=True,
                       timeout=600, env=dict(os.environ, PY=sys.executable, OMP_NUM_THREADS="1"), cwd=root)
    assert p.returncode == 0, p.stderr[-3000:]
    last = p.stdout.strip().splitlines()[-1]
    assert '"failed": ""' in last and "rl_updates rl_updates_pixels icvf_throughput rl_run_cost_cog" in last, last
