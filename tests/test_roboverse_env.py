"""The RoboVerse port on its own: registration, spaces, layouts, flags, scripted policies, packaging."""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile

import gymnasium as gym
import numpy as np
import pytest

import viva_lerobot.envs.roboverse as rv
from viva_lerobot.envs.roboverse.collect import collect_trajectory
from viva_lerobot.envs.roboverse.policies import add_noise, make_policy

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]
PAPER_IDS = ("Widow250PickTray-v0", "Widow250DrawerOpenGrasp-v0", "Widow250DoubleDrawerOpenGraspNeutral-v0",
             "Widow250DoubleDrawerCloseOpenGraspNeutral-v0", "Widow250DoubleDrawerPickPlaceOpenGraspNeutral-v0")


@pytest.fixture
def pick_tray():
    env = gym.make("viva/Widow250PickTray-v0")
    yield env
    env.close()


@pytest.mark.parametrize("env_id", PAPER_IDS)
def test_registered_ids_reset_to_valid_observations(env_id):
    env = gym.make(f"viva/{env_id}")
    try:
        assert env.spec.max_episode_steps == rv.task_of(env_id).horizon
        obs, info = env.reset(seed=0)
        assert env.observation_space.contains(obs)
        assert obs["image"].shape == (48, 48, 3) and obs["image"].dtype == np.uint8
        assert obs["image"].std() > 10  # a rendered scene, not a blank frame
        assert obs["state"].shape == (10,) and obs["state"][9] == 1.0  # the gripper starts open
        assert info["success"] is False and "grasp_success_target" in info
        obs, reward, terminated, truncated, info = env.step(np.zeros(8))
        assert reward == float(info["success"]) and not terminated and not truncated
    finally:
        env.close()


def test_time_limit_and_check_env(pick_tray):
    from gymnasium.utils.env_checker import check_env

    check_env(pick_tray.unwrapped, skip_render_check=True)
    pick_tray.reset(seed=1)
    truncated = [pick_tray.step(np.zeros(8))[3] for _ in range(40)]
    assert truncated == [False] * 39 + [True]


def test_seeded_layouts_and_fixed_options(pick_tray):
    a, _ = pick_tray.reset(seed=4)
    lay = pick_tray.unwrapped.layout
    b, _ = pick_tray.reset(seed=4)
    np.testing.assert_array_equal(a["image"], b["image"])
    assert pick_tray.unwrapped.layout == lay
    pick_tray.reset(seed=5)
    assert pick_tray.unwrapped.layout != lay
    # RoboVerse's object range (x in [0.49, 0.75], y in [0.18, 0.27]) at least 0.11 m from the tray
    for seed in range(8):
        pick_tray.reset(seed=seed)
        x, y, z = pick_tray.unwrapped.layout["object_positions"][0]
        assert 0.49 <= x <= 0.75 and 0.18 <= y <= 0.27 and z == -0.30
        assert np.hypot(x - 0.5, y - 0.25) > 0.11
    pick_tray.reset(options={"object_positions": [0.7, 0.2, -0.3]})
    assert pick_tray.unwrapped.layout["object_positions"] == [[0.7, 0.2, -0.3]]
    with pytest.raises(ValueError, match="unknown reset option"):
        pick_tray.reset(options={"object_position": [0.7, 0.2, -0.3]})
    with pytest.raises(ValueError, match="NaN"):
        pick_tray.step(np.full(8, np.nan))


def test_drawer_layout_and_flags():
    env = gym.make("viva/Widow250DoubleDrawerCloseOpenGraspNeutral-v0")
    try:
        _, info = env.reset(seed=0, options={"drawer_slide_steps": [58, 59, 60]})
        lay = env.unwrapped.layout
        assert lay["drawer_slide_steps"] == [58, 59, 60]
        assert 0.79 <= lay["blocking_object_position"][0] <= 0.81
        # the top drawer starts half open (blocking), the bottom one closed
        assert 0.3 < info["drawer_top_opened_percentage"] < 0.7 and not info["drawer_top_closed_success"]
        assert abs(info["drawer_opened_percentage"]) < 0.05 and not info["drawer_opened_success"]
        with pytest.raises(ValueError, match="needs 3 numbers"):
            env.reset(options={"drawer_slide_steps": [58, 59]})
    finally:
        env.close()


def test_pick_and_place_policy_puts_the_object_in_the_tray(pick_tray):
    """Noise-free scripted pick-and-place on a fixed layout ends with the shed in the tray (the reward)."""
    rng = np.random.default_rng(0)
    policy = make_policy("pickplace", pick_tray, rng)
    traj, success = collect_trajectory(pick_tray, policy, 40, 0.0, "place_success_target", rng,
                                       options={"object_positions": [0.65, 0.22, -0.3]})
    assert success and traj["rewards"][-1] == 1.0 and sum(traj["rewards"]) < 40
    heights = [o["object_position"][2] for o in traj["observations"]]
    assert max(heights) > heights[0] + 0.01  # lifted and carried, not pushed
    assert traj["observations"][0]["image"].shape == (48, 48, 3)
    assert set(traj["observations"][0]) == {"image", "state", "object_position", "object_orientation"}
    assert "success" not in traj["env_infos"][0]  # RoboVerse's own flags only


def test_drawer_policy_opens_the_drawer():
    env = gym.make("viva/Widow250DoubleDrawerOpenGraspNeutral-v0")
    try:
        rng = np.random.default_rng(0)
        traj, success = collect_trajectory(env, make_policy("drawer_open", env, rng), 50, 0.0,
                                           "drawer_opened_success", rng, seed=2)
        assert success and traj["agent_infos"][-1]["done"]  # stops once open and back to neutral
        assert len(traj["actions"]) < 50
    finally:
        env.close()


def test_noise_convention():
    rng = np.random.default_rng(0)
    a = add_noise(np.array([0.0, 0, 0, 0, 0, 0, -0.7, 0.95]), rng, 0.1)
    assert a.max() <= 0.9 and a.min() >= -0.9
    many = np.stack([add_noise(np.zeros(8), rng, 0.1) for _ in range(2000)])
    assert abs(many.std() - 0.1) < 0.01 and abs(many.mean()) < 0.01
    with pytest.raises(ValueError, match="unknown scripted policy"):
        make_policy("fly", None)


@pytest.mark.slow
def test_installed_wheel_carries_the_assets(tmp_path):
    """`pip install` gives a working simulator: a built wheel, unpacked away from the checkout, runs the env."""
    src = tmp_path / "src"  # a copy, so that the build leaves nothing in the checkout
    for d in ("viva_lerobot", "converters", "recipes"):  # pyproject.toml maps the last two into the package
        shutil.copytree(ROOT / d, src / d, ignore=shutil.ignore_patterns("__pycache__"))
    for f in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / f, src / f)
    wheels = tmp_path / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "-w",
                    str(wheels), str(src)], check=True, capture_output=True, cwd=tmp_path)
    site = tmp_path / "site"
    with zipfile.ZipFile(next(wheels.glob("*.whl"))) as z:
        z.extractall(site)
    code = ("import gymnasium as gym, viva_lerobot.envs.roboverse as rv, numpy as np;"
            f"assert str(rv.scene.ASSETS).startswith({str(site)!r});"
            "e = gym.make('viva/Widow250DoubleDrawerOpenGraspNeutral-v0'); o, _ = e.reset(seed=0);"
            "o = e.step(np.zeros(8))[0]; print(o['image'].std())")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True,
                         env={"PYTHONPATH": str(site), "PATH": "/usr/bin:/bin"}, cwd=tmp_path)
    assert float(out.stdout.strip().splitlines()[-1]) > 10


def test_an_evaluation_reports_the_partial_progress_a_zero_return_hides(pick_tray):
    """viva-rl's evaluation logs, per boolean *success* flag of the env's info, the share of episodes in which it
    held at some step: the scripted grasp grasps (ever_grasp_success > 0) and never places (return 0, the task's
    score), a policy that does nothing does neither."""
    from viva_lerobot.envs.roboverse.policies import Grasp
    from viva_lerobot.rl.evaluation import evaluate

    class Scripted:  # evaluate's policy is obs -> action; the scripted grasp resets at each episode's first step
        def __init__(self):
            self.p, self.t = Grasp(pick_tray, np.random.default_rng(0)), 0

        def __call__(self, obs):
            if self.t % pick_tray.spec.max_episode_steps == 0:
                self.p.reset(obs, {})
            self.t += 1
            return self.p(obs, {})[0]

    grasp = evaluate(Scripted(), pick_tray, 2, seed=0)
    idle = evaluate(lambda obs: np.zeros(8, np.float32), pick_tray, 2, seed=0)
    assert grasp["ever_grasp_success"] > 0 and grasp["return"] == 0 and grasp["ever_place_success"] == 0
    assert idle["ever_grasp_success"] == 0 and idle["return"] == 0
    assert "ever_success" not in grasp  # the task's own flag is `success` already
