"""The `viva_reward` step on gym-hil (LeRobot's HIL-SERL simulator: MuJoCo Panda pick-cube) through
LeRobot's own env pipeline, and `viva-relabel` on the episodes it recorded.

Everything runs through lerobot 0.6.1's code: `make_robot_env` / `make_processors` (gym_manipulator's
gym-hil branch), `reset_and_build_transition` / `step_env_and_process_transition` (what the actor
runs), its `control_loop` recorder (via `viva-hilserl gym_manipulator --mode=record`) and
`LeRobotDataset` to read back. The value is trained by `viva-train` on gym-hil episodes recorded
here; the expected rewards are `viva_reward` (viva-rl's formula) of `ICVFValue.value` on the same
frames, computed apart from the step.

Needs the `hil` extra (gym-hil, and mujoco < 3.9, which gym-hil 0.1.14 requires) and an OpenGL
for offscreen rendering (MUJOCO_GL=egl, conftest.py's default).
"""

from __future__ import annotations

import gc

import numpy as np
import pytest
import torch
from conftest import ROOT, TINY_STATE_VALUE, gym_hil_skip_reason

pytestmark = pytest.mark.skipif(gym_hil_skip_reason() is not None, reason=gym_hil_skip_reason() or "")

from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.processor import TransitionKey

import viva_lerobot.rewards  # noqa: F401  (registers viva_icvf and viva_reward)
from viva_lerobot import features as F
from viva_lerobot.icvf.model import ICVFValue
from viva_lerobot.rewards.reward_step import VivaRewardProcessorStep, VivaRewardStepConfig
from viva_lerobot.rl.reward import viva_reward

FPS, STEPS = 10, 6  # each episode: lerobot's time limit at control_time_s * fps steps
BETA, GAMMA, SHIFT = 0.5, 0.9, -1.0
FRONT = "observation.images.front"


def _env_config(control_time_s: float = STEPS / FPS):
    from lerobot.envs.configs import GripperConfig, HILSerlProcessorConfig, HILSerlRobotEnvConfig, ResetConfig

    return HILSerlRobotEnvConfig(name="gym_hil", task="PandaPickCube-v0", fps=FPS, processor=HILSerlProcessorConfig(
        reset=ResetConfig(control_time_s=control_time_s), gripper=GripperConfig(use_gripper=True)))


def _make_env(cfg):
    """gym-hil through lerobot's make_robot_env, its renderer's shadows and reflections off (software
    rendering: about 1.5 s a step of two cameras with them here, 0.2 s without; the physics is the same)."""
    import mujoco
    from lerobot.rl.gym_manipulator import make_robot_env

    env, teleop = make_robot_env(cfg)
    scene = env.unwrapped._viewer.scene
    scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
    scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
    return env, teleop


def _features(state_dim: int, image_shape):
    """What gym_manipulator's control_loop records."""
    return {F.OBS_STATE: {"dtype": "float32", "shape": (state_dim,), "names": None},
            FRONT: {"dtype": "video", "shape": tuple(image_shape), "names": ["channels", "height", "width"]},
            F.ACTION: {"dtype": "float32", "shape": (4,), "names": ["delta_x", "delta_y", "delta_z", "gripper"]},
            F.REWARD: {"dtype": "float32", "shape": (1,), "names": None},
            F.DONE: {"dtype": "bool", "shape": (1,), "names": None}}


def _run(env, env_processor, action_processor, episodes: int, seed: int, root=None, env_reward_before=None):
    """Episodes of random actions the way lerobot.rl's actor steps them; optionally recorded as
    gym_manipulator's control_loop records (frame t: s_t, a_t, next.reward, next.done = terminated or
    truncated). `env_reward_before`: the index of a step of the env pipeline; the reward reaching
    it (the env's, before the ViVa step) is kept by one of the pipeline's before-step hooks."""
    from lerobot.rl.gym_manipulator import reset_and_build_transition, step_env_and_process_transition

    rng = np.random.default_rng(seed)
    seen = {}
    if env_reward_before is not None:
        env_processor.before_step_hooks.append(
            lambda i, tr: seen.__setitem__("r", float(tr[TransitionKey.REWARD])) if i == env_reward_before else None)
    ds, log = None, []
    for e in range(episodes):
        tr = reset_and_build_transition(env, env_processor, action_processor)
        first_state = tr[TransitionKey.OBSERVATION][F.OBS_STATE].squeeze(0).clone()
        steps = []
        while True:
            obs = {k: v.squeeze(0).cpu() for k, v in tr[TransitionKey.OBSERVATION].items()}
            action = torch.tensor([*rng.uniform(-1, 1, 3), rng.choice([0.0, 1.0, 2.0])], dtype=torch.float32)
            new = step_env_and_process_transition(env, tr, action, env_processor, action_processor)
            done, trunc = bool(new[TransitionKey.DONE]), bool(new[TransitionKey.TRUNCATED])
            if root is not None:
                if ds is None:
                    ds = LeRobotDataset.create("test/gym_hil", FPS, root=root, use_videos=True,
                                               features=_features(obs[F.OBS_STATE].shape[0], obs[FRONT].shape))
                r_record = seen.get("r", float(new[TransitionKey.REWARD]))
                ds.add_frame({F.OBS_STATE: obs[F.OBS_STATE], FRONT: obs[FRONT], F.ACTION: action,
                              F.REWARD: np.array([r_record], np.float32), F.DONE: np.array([done or trunc]),
                              "task": "pick the cube"})
            steps.append({"state": new[TransitionKey.OBSERVATION][F.OBS_STATE].squeeze(0).clone(),
                          "reward": new[TransitionKey.REWARD], "env_reward": seen.get("r"), "done": done,
                          "truncated": trunc})
            tr = new
            if done or trunc:
                break
        if ds is not None:
            ds.save_episode()
        log.append({"first_state": first_state, "steps": steps})
    if ds is not None:
        ds.finalize()
    return log


@pytest.fixture(scope="module")
def hil_value(tmp_path_factory):
    """gym-hil episodes of random actions (no ViVa step), and a tiny state value trained on them by viva-train."""
    from lerobot.rl.gym_manipulator import make_processors

    from viva_lerobot.scripts.train import main as train

    base = tmp_path_factory.mktemp("gym_hil")
    cfg = _env_config()
    env, teleop = _make_env(cfg)
    try:
        env_p, act_p = make_processors(env, teleop, cfg, "cpu")
        _run(env, env_p, act_p, episodes=3, seed=0, root=base / "random")
    finally:
        env.close()
    out = base / "value"
    train([f"--config_path={ROOT / 'recipes' / 'icvf_pointmaze_corrupt.yaml'}", f"--dataset.root={base / 'random'}",
           f"--dataset.cache_dir={base / 'cache'}", f"--output_dir={out}", *TINY_STATE_VALUE])
    return base, out / "final"


def _goal(base) -> np.ndarray:
    ds = LeRobotDataset("test/gym_hil", root=base / "random")
    return ds[int(ds.meta.episodes[0]["dataset_to_index"]) - 1][F.OBS_STATE].numpy()


def test_gym_hil_online_rewards_are_viva_rl_s_and_relabelling_gives_the_same(hil_value, tmp_path):
    """The step (potential form, terminal masks) in lerobot's gym-hil env pipeline: every transition's reward
    is viva_reward of V on the same states; the episodes recorded on the way, relabelled offline with the
    same settings, carry the same rewards frame by frame (the last frame of an episode, which has no
    recorded successor, is its own)."""
    from viva_lerobot.rewards.lerobot_rl import make_processors_with_viva_reward
    from viva_lerobot.rewards.relabel import relabel_dataset

    base, value_dir = hil_value
    goal = _goal(base)
    viva = VivaRewardStepConfig(value_path=str(value_dir), goal_state=goal.tolist(), beta=BETA, reward_form="potential",
                                gamma=GAMMA, reward_shift=SHIFT)
    cfg = _env_config()
    env, teleop = _make_env(cfg)
    try:
        env_p, act_p = make_processors_with_viva_reward(env, teleop, cfg, "cpu", viva=viva)
        at = next(i for i, s in enumerate(env_p.steps) if isinstance(s, VivaRewardProcessorStep))
        log = _run(env, env_p, act_p, episodes=2, seed=1, root=tmp_path / "online", env_reward_before=at)
    finally:
        env.close()
    value = ICVFValue.from_pretrained(value_dir)
    online = []
    for ep in log:
        states = torch.stack([ep["first_state"], *(s["state"] for s in ep["steps"])])
        v = value.value(states, goal[None]).float()
        r_env = torch.tensor([s["env_reward"] for s in ep["steps"]])
        masks = torch.tensor([0.0 if s["done"] else 1.0 for s in ep["steps"]])
        expected = viva_reward(r_env, SHIFT, BETA, "potential", GAMMA, v[:-1], v[1:], masks=masks)
        got = np.array([s["reward"] for s in ep["steps"]])
        np.testing.assert_allclose(got, expected.numpy(), rtol=1e-5, atol=1e-5)
        assert len(got) >= 2 and np.std(got) > 0
        assert ep["steps"][-1]["done"] or ep["steps"][-1]["truncated"]
        online.append((got, v, r_env, states))

    relabel_dataset(tmp_path / "online", tmp_path / "online_viva", viva)
    ds = LeRobotDataset("test/gym_hil_viva", root=tmp_path / "online_viva")
    assert ds.meta.total_episodes == 2
    rewards = np.asarray(ds.hf_dataset.with_format("numpy")[F.REWARD], np.float32).reshape(-1)
    recorded = np.asarray(ds.hf_dataset.with_format("numpy")[F.OBS_STATE], np.float32)
    for e, (got, v, r_env, states) in enumerate(online):
        ep = ds.meta.episodes[e]
        s, t = int(ep["dataset_from_index"]), int(ep["dataset_to_index"])
        assert t - s == len(got)
        np.testing.assert_allclose(rewards[s:t - 1], got[:-1], rtol=1e-5, atol=1e-5)
        last = viva_reward(r_env[-1:], SHIFT, BETA, "potential", GAMMA, v[-2:-1], v[-2:-1], masks=torch.zeros(1))
        assert rewards[t - 1] == pytest.approx(float(last), abs=1e-5)  # next.done: terminal, V(s') = 0
        np.testing.assert_array_equal(recorded[s:t], states[:-1].numpy())  # the same frames: s_t at frame t


def test_viva_hilserl_records_gym_hil_with_lerobots_own_recorder(hil_value, tmp_path):
    """`viva-hilserl gym_manipulator --mode=record`: lerobot's gym_manipulator.main and control_loop (neutral
    actions: the robot holds still, the sparse task reward is 0) record next.reward = the ViVa reward
    (value form: shift + beta * V(s_t, g))."""
    from viva_lerobot.scripts.hilserl import main

    base, value_dir = hil_value
    goal = _goal(base)
    root = tmp_path / "recorded"
    main(["gym_manipulator", "--env.name=gym_hil", "--env.task=PandaPickCube-v0", f"--env.fps={FPS}",
          "--env.processor.reset.control_time_s=0.4", "--mode=record", "--dataset.repo_id=test/recorded",
          f"--dataset.root={root}", "--dataset.task=hold still", "--dataset.num_episodes_to_record=1",
          f"--value.path={value_dir}", f"--viva_reward.goal_state={list(map(float, goal))}",
          f"--viva_reward.beta={BETA}", f"--viva_reward.reward_shift={SHIFT}"])
    gc.collect()  # lerobot's control_loop leaves finalizing the dataset to its writer's __del__
    ds = LeRobotDataset("test/recorded", root=root)
    assert ds.meta.total_episodes == 1 and ds.meta.total_frames >= 2
    states = torch.from_numpy(np.asarray(ds.hf_dataset.with_format("numpy")[F.OBS_STATE], np.float32))
    rewards = np.asarray(ds.hf_dataset.with_format("numpy")[F.REWARD], np.float32).reshape(-1)
    v = ICVFValue.from_pretrained(value_dir).value(states, goal[None]).float()
    expected = viva_reward(torch.zeros(len(rewards)), SHIFT, BETA, "value", GAMMA, v)
    np.testing.assert_allclose(rewards, expected.numpy(), rtol=1e-5, atol=1e-5)
    import lerobot.rl.gym_manipulator as gm

    assert not hasattr(gm.make_processors, "viva_reward")  # lerobot's own function is back
