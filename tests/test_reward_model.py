"""`viva_icvf`, a value trained by `viva-train`, through LeRobot's own reward-model factory.

Everything goes through lerobot 0.6.1's public functions: `make_reward_model_config`,
`make_reward_model`, `make_reward_pre_post_processors`, `get_reward_model_class`, the batch
format of its `LeRobotDataset` + DataLoader (with `resolve_delta_timestamps` for [s, s']), and
`load_plugin` (what `--reward_model.discover_packages_path` runs). The values are real: trained
for a few steps by the real trainer on real LeRobot datasets; the expected rewards are computed
from `ICVFValue.value` and the frames `EpisodeIndex` reads, independently of the reward model.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import torch
from conftest import FOREIGN_CAMERA, ROOT
from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.rewards import (
    PreTrainedRewardModel,
    get_reward_model_class,
    make_reward_model,
    make_reward_model_config,
    make_reward_pre_post_processors,
)
from torch.utils.data import DataLoader

import viva_lerobot.rewards  # noqa: F401  (registers viva_icvf)
from viva_lerobot import features as F
from viva_lerobot.data.index import EpisodeIndex
from viva_lerobot.errors import VivaError
from viva_lerobot.icvf.model import ICVFValue
from viva_lerobot.rewards import VivaICVFConfig, VivaICVFRewardModel
from viva_lerobot.rl.reward import viva_reward

BETA, GAMMA = 0.5, 0.9


def _batch(root, cfg, batch_size=16, shuffle=True):
    meta = LeRobotDataset("test/x", root=root).meta
    ds = LeRobotDataset("test/x", root=root, delta_timestamps=resolve_delta_timestamps(cfg, meta))
    return next(iter(DataLoader(ds, batch_size=batch_size, shuffle=shuffle, generator=torch.Generator().manual_seed(0))))


def _rewards(cfg, batch):
    model = make_reward_model(cfg)
    pre, post = make_reward_pre_post_processors(cfg)
    return model, post(model.compute_reward(pre(batch)))


@pytest.fixture(scope="module")
def pm_goal(pointmaze_small):
    index = EpisodeIndex([pointmaze_small], keys=[F.OBS_STATE, F.REWARD])
    return index, index.get(F.OBS_STATE, np.array([index.ep_end[2] - 1]))[0]  # the last state of episode 2


def test_factory_builds_viva_icvf_value_form(pointmaze_value, pointmaze_small, pm_goal):
    index, goal = pm_goal
    cfg = make_reward_model_config("viva_icvf", value_path=str(pointmaze_value), goal_state=goal.tolist(),
                                   beta=BETA, reward_shift=0.0, device="cpu")
    assert isinstance(cfg, VivaICVFConfig) and cfg.type == "viva_icvf"
    assert get_reward_model_class("viva_icvf") is VivaICVFRewardModel
    batch = _batch(pointmaze_small, cfg)
    assert batch[F.OBS_STATE].shape == (16, 4)  # the value form needs no s'
    model, r = _rewards(cfg, batch)
    assert isinstance(model, PreTrainedRewardModel) and not model.is_trainable
    value = ICVFValue.from_pretrained(pointmaze_value)
    idx = batch["index"].numpy()
    v = value.value(index.get(F.OBS_STATE, idx), goal[None])  # the frames as the index reads them
    expected = index.arrays[F.REWARD][idx, 0] + BETA * v.numpy()
    assert r.shape == (16,) and r.dtype == torch.float32 and r.device.type == "cpu"
    np.testing.assert_allclose(r.numpy(), expected, rtol=1e-5, atol=1e-5)
    assert r.std() > 0  # the value term varies over the batch
    # Row by row: another reward column moves each reward by exactly its change.
    bumped = {**batch, F.REWARD: batch[F.REWARD] + torch.arange(16.0)}
    np.testing.assert_allclose(_rewards(cfg, bumped)[1].numpy(), expected + np.arange(16.0), rtol=1e-5, atol=1e-5)
    # The value term alone when no reward is read:
    cfg0 = make_reward_model_config("viva_icvf", value_path=str(pointmaze_value), goal_state=goal.tolist(),
                                    beta=BETA, reward_shift=0.0, reward_key=None, device="cpu")
    np.testing.assert_allclose(_rewards(cfg0, batch)[1].numpy(), BETA * v.numpy(), rtol=1e-5, atol=1e-5)


def test_potential_form_reads_s_next_from_lerobots_delta_indices(pointmaze_value, pointmaze_small, pm_goal):
    index, goal = pm_goal
    cfg = make_reward_model_config("viva_icvf", value_path=str(pointmaze_value), goal_state=goal.tolist(), beta=BETA,
                                   reward_form="potential", gamma=GAMMA, reward_shift=-1.0, device="cpu")
    assert cfg.observation_delta_indices == [0, 1]
    batch = _batch(pointmaze_small, cfg, batch_size=32)
    assert batch[F.OBS_STATE].shape == (32, 2, 4)  # [s, s'] stacked by lerobot's dataset
    _, r = _rewards(cfg, batch)
    idx = batch["index"].numpy()
    ep_end = index.ep_end[index.episode_index[idx]]
    nxt = np.minimum(idx + 1, ep_end - 1)  # lerobot pads past the episode's end with its last frame
    value = ICVFValue.from_pretrained(pointmaze_value)
    v, v1 = (value.value(index.get(F.OBS_STATE, i), goal[None]).numpy() for i in (idx, nxt))
    expected = viva_reward(torch.from_numpy(index.arrays[F.REWARD][idx, 0]), -1.0, BETA, "potential", GAMMA,
                           torch.from_numpy(v), torch.from_numpy(v1))
    np.testing.assert_allclose(r.numpy(), expected.numpy(), rtol=1e-5, atol=1e-5)
    # The same reward from lerobot.rl-style transitions (state / next_state dicts):
    model = make_reward_model(cfg)
    tb = VivaICVFRewardModel.transition_batch({F.OBS_STATE: torch.from_numpy(index.get(F.OBS_STATE, idx))},
                                              {F.OBS_STATE: torch.from_numpy(index.get(F.OBS_STATE, nxt))},
                                              torch.from_numpy(index.arrays[F.REWARD][idx, 0]))
    np.testing.assert_allclose(model.compute_reward(tb).numpy(), expected.numpy(), rtol=1e-5, atol=1e-5)
    with pytest.raises(VivaError, match="needs s'"):
        model.compute_reward({F.OBS_STATE: batch[F.OBS_STATE][:, 0]})


def test_save_pretrained_round_trip_and_value_folder_as_pretrained_path(pointmaze_value, pointmaze_small, pm_goal,
                                                                        tmp_path):
    _, goal = pm_goal
    cfg = make_reward_model_config("viva_icvf", value_path=str(pointmaze_value), goal_state=goal.tolist(), beta=BETA,
                                   device="cpu")
    batch = _batch(pointmaze_small, cfg)
    model, r = _rewards(cfg, batch)
    model.save_pretrained(tmp_path / "rm")
    # A saved reward model needs neither the value folder nor the goal: both are in it.
    loaded = make_reward_model(make_reward_model_config("viva_icvf", pretrained_path=str(tmp_path / "rm"),
                                                        beta=BETA, device="cpu"))
    torch.testing.assert_close(loaded.goal, model.goal)
    torch.testing.assert_close(loaded.compute_reward(batch), r)
    # viva-train's own output folder works as pretrained_path too.
    direct = make_reward_model(make_reward_model_config("viva_icvf", pretrained_path=str(pointmaze_value),
                                                        goal_state=goal.tolist(), beta=BETA, device="cpu"))
    torch.testing.assert_close(direct.compute_reward(batch), r)
    # A new goal given with a saved model replaces the saved one.
    other = make_reward_model(make_reward_model_config("viva_icvf", pretrained_path=str(tmp_path / "rm"),
                                                       goal_state=[0.0, 0.0, 0.0, 0.0], beta=BETA, device="cpu"))
    assert not torch.allclose(other.compute_reward(batch), r)


def test_bad_configs_are_one_clear_error(pointmaze_value, tmp_path):
    with pytest.raises(VivaError, match="needs a goal"):
        make_reward_model(make_reward_model_config("viva_icvf", value_path=str(pointmaze_value), device="cpu"))
    with pytest.raises(VivaError, match="goal_state has 2 values"):
        make_reward_model(make_reward_model_config("viva_icvf", value_path=str(pointmaze_value), goal_state=[1, 2],
                                                   device="cpu"))
    with pytest.raises(VivaError, match="one goal"):
        make_reward_model(make_reward_model_config("viva_icvf", value_path=str(pointmaze_value), goal_state=[1.0],
                                                   goal_image="x.png", device="cpu"))
    with pytest.raises(VivaError, match="reward_form"):
        make_reward_model(make_reward_model_config("viva_icvf", value_path=str(pointmaze_value), goal_state=[1.0],
                                                   reward_form="squared", device="cpu"))
    with pytest.raises(VivaError, match="needs value_path"):
        make_reward_model(make_reward_model_config("viva_icvf", goal_state=[1.0], device="cpu"))


def test_image_value_with_a_dataset_frame_or_an_image_file_as_goal(foreign_dataset, foreign_image_value, tmp_path):
    """An image value on a camera of a dataset lerobot wrote (not this toolkit); LeRobot batches hold
    that camera as float (3, H, W) in [0, 1], the pre-processor makes it the value's uint8 (H, W, 3)."""
    from PIL import Image

    key = FOREIGN_CAMERA
    value_dir = foreign_image_value
    cfg = make_reward_model_config("viva_icvf", value_path=str(value_dir), goal_dataset_root=str(foreign_dataset),
                                   goal_episode=1, goal_frame=-1, beta=BETA, reward_shift=0.0, reward_key=None,
                                   device="cpu")
    batch = _batch(foreign_dataset, cfg, batch_size=12)
    assert batch[key].shape == (12, 3, 48, 64) and batch[key].dtype == torch.float32
    model, r = _rewards(cfg, batch)
    index = EpisodeIndex([foreign_dataset], keys=[key], cache_dir=tmp_path / "cache")
    goal = index.get(key, np.array([index.ep_end[1] - 1]))[0]
    np.testing.assert_array_equal(model.goal.numpy(), goal)  # the goal frame, as the trainer's index reads it
    value = ICVFValue.from_pretrained(value_dir)
    expected = BETA * value.value(index.get(key, batch["index"].numpy()), goal[None]).numpy()
    np.testing.assert_allclose(r.numpy(), expected, rtol=1e-4, atol=1e-5)
    # The same frame saved as an image file gives the same goal and rewards.
    Image.fromarray(goal).save(tmp_path / "goal.png")
    cfg_img = make_reward_model_config("viva_icvf", value_path=str(value_dir), goal_image=str(tmp_path / "goal.png"),
                                       beta=BETA, reward_shift=0.0, reward_key=None, device="cpu")
    np.testing.assert_allclose(_rewards(cfg_img, batch)[1].numpy(), r.numpy(), rtol=1e-5, atol=1e-6)
    Image.fromarray(np.zeros((50, 50, 3), np.uint8)).save(tmp_path / "square.png")
    with pytest.raises(VivaError, match="another aspect"):
        make_reward_model(make_reward_model_config("viva_icvf", value_path=str(value_dir),
                                                   goal_image=str(tmp_path / "square.png"), device="cpu"))


def test_registration_needs_only_the_import_or_lerobots_plugin_loader(pointmaze_value):
    """In a fresh interpreter: unknown to lerobot before, known after `load_plugin` (what
    `--reward_model.discover_packages_path=viva_lerobot.rewards` runs in lerobot's parser)."""
    code = f"""
from lerobot.rewards import make_reward_model, make_reward_model_config
try:
    make_reward_model_config("viva_icvf")
except ValueError:
    print("unknown before")
from lerobot.configs.parser import load_plugin
load_plugin("viva_lerobot.rewards")
m = make_reward_model(make_reward_model_config("viva_icvf", value_path={str(pointmaze_value)!r},
                                               goal_state=[0.0, 0.0, 0.0, 0.0], device="cpu"))
print("built", type(m).__name__)
"""
    res = subprocess.run([sys.executable, "-c", code], check=False, capture_output=True, text=True, cwd=ROOT, timeout=300,
                         env={**__import__("os").environ, "PYTHONPATH": str(ROOT)})
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.split() == ["unknown", "before", "built", "VivaICVFRewardModel"]
