"""The Minari source on a real local Minari dataset recorded here with minari's DataCollector."""

import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from viva_lerobot import features as F
from viva_lerobot.data.card import read_viva_meta
from viva_lerobot.scripts.convert import main as convert_main

minari = pytest.importorskip("minari", reason="the minari extra is not installed")


@pytest.fixture
def minari_pointmaze(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    return record_minari_pointmaze()


def record_minari_pointmaze():
    """Three random-action PointMaze episodes stored as a local Minari dataset (under $MINARI_DATASETS_PATH).

    Recorded with the real env and written with minari's own `create_dataset_from_buffers`
    (its DataCollector would need jax, which this project does not install).
    """
    import gymnasium as gym
    import gymnasium_robotics
    from minari.data_collector.episode_buffer import EpisodeBuffer

    gym.register_envs(gymnasium_robotics)
    env = gym.make("PointMaze_Medium-v3", continuing_task=True, max_episode_steps=40)
    buffers = []
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        env.action_space.seed(seed)
        rows, actions, rewards, terms, truncs = [obs], [], [], [], []
        for _ in range(40):
            a = env.action_space.sample()
            obs, r, term, trunc, _ = env.step(a)
            rows.append(obs)
            actions.append(a)
            rewards.append(r)
            terms.append(term)
            truncs.append(trunc)
            if term or trunc:
                break
        buffers.append(EpisodeBuffer(
            id=seed, observations={k: np.stack([o[k] for o in rows]) for k in rows[0]},
            actions=np.stack(actions), rewards=np.asarray(rewards), terminations=np.asarray(terms),
            truncations=np.asarray(truncs), infos={}))
    ds = minari.create_dataset_from_buffers("test/pointmaze-medium-v0", buffers, env=env, algorithm_name="random")
    env.close()
    return ds


def test_minari_roundtrip(minari_pointmaze, tmp_path):
    out = tmp_path / "pm_minari"
    convert_main(["--source.type=minari", "--source.dataset_id=test/pointmaze-medium-v0", "--source.robot=point",
                  "--source.maze=medium", "--dataset.repo_id=test/pm_minari", f"--dataset.root={out}", "--progress=false"])
    ds = LeRobotDataset("test/pm_minari", root=out)
    eps = list(minari_pointmaze.iterate_episodes())
    assert ds.meta.total_episodes == 3 and ds.meta.total_frames == sum(len(e.actions) for e in eps)
    states = np.asarray(ds.hf_dataset.with_format("numpy")[F.OBS_STATE])
    np.testing.assert_allclose(states, np.concatenate([e.observations["observation"][:-1] for e in eps]), rtol=1e-6)
    actions = np.asarray(ds.hf_dataset.with_format("numpy")[F.ACTION])
    np.testing.assert_allclose(actions, np.concatenate([e.actions for e in eps]), rtol=1e-6)
    assert read_viva_meta(out)["extra"]["minari_id"] == "test/pointmaze-medium-v0"


def test_minari_unknown_dataset_is_a_clear_error(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "empty"))
    with pytest.raises(SystemExit) as e:
        convert_main(["--source.type=minari", "--source.dataset_id=D4RL/antmaze/large-diverse-v1",
                      f"--dataset.root={tmp_path / 'x'}"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "minari:D4RL/antmaze/large-diverse-v1" in err and "not installed locally" in err
    assert not (tmp_path / "x").exists()
