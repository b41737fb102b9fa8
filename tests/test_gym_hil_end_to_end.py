"""The whole way on data LeRobot's own recorder wrote (issue 43 item 6; docs/lerobot.md "From LeRobot's recorder
to a value, end to end"): gym-hil's pick-cube recorded by lerobot 0.6.1's `gym_manipulator --mode=record`
(through `viva-hilserl`, which only registers the scripted operator here: no value, the env's own reward), with
a scripted operator that succeeds and fails (viva_lerobot/envs/gym_hil_operator.py); an image value trained on
its front camera through a crop and a resize; the report card with its PNG, its labels read from what the
recorder wrote (`next.reward` > 0); the progress file with lerobot's RA-BC weights over it; the dataset
relabelled with the ViVa reward and read by lerobot's learner (`ReplayBuffer.from_lerobot_dataset`, as
`lerobot.rl.learner.initialize_offline_replay_buffer` reads its offline data).

Needs the `hil` extra (gym-hil, mujoco < 3.9); `make test` runs it with the project's gym-hil overlay."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
import torch
from conftest import TINY_IMAGE_VALUE, gym_hil_skip_reason

pytestmark = pytest.mark.skipif(gym_hil_skip_reason() is not None, reason=gym_hil_skip_reason() or "")

from lerobot.datasets.lerobot_dataset import LeRobotDataset

from viva_lerobot import features as F
from viva_lerobot.icvf.model import ICVFValue

FRONT = "observation.images.front"
FPS, CONTROL_S, EPISODES = 10, 3.0, 6  # 30 steps at most: the operator lifts the cube in about 20


def _column(ds, key):
    return np.asarray(ds.hf_dataset.with_format("numpy")[key])


def test_from_lerobots_recorder_to_a_value_a_report_card_progress_and_relabelled_rewards(tmp_path, capsys):
    from lerobot.rl.buffer import ReplayBuffer

    from viva_lerobot.scripts import hilserl, relabel
    from viva_lerobot.scripts import progress as P
    from viva_lerobot.scripts import report_card as RC
    from viva_lerobot.scripts.train import main as train

    # 1. LeRobot's recorder, the scripted operator at the controls.
    root = tmp_path / "pick"
    episode_log = tmp_path / "episodes.jsonl"
    hilserl.main(["gym_manipulator", "--env.name=gym_hil", "--env.task=PandaPickCubeScripted-v0", f"--env.fps={FPS}",
                  f"--env.processor.reset.control_time_s={CONTROL_S}", "--mode=record", "--dataset.repo_id=test/pick",
                  f"--dataset.root={root}", "--dataset.task=pick up the cube",
                  f"--dataset.num_episodes_to_record={EPISODES}", f"--episode_log={episode_log}"])
    assert "no --value.path" in capsys.readouterr().err
    ds = LeRobotDataset("test/pick", root=root)
    assert ds.meta.total_episodes == EPISODES
    assert {FRONT, "observation.images.wrist", F.OBS_STATE, F.ACTION, F.REWARD, F.DONE} <= set(ds.meta.features)
    assert ds.meta.features[FRONT]["dtype"] == "video"
    reward, episode = _column(ds, F.REWARD).reshape(-1), _column(ds, "episode_index")
    lengths = np.bincount(episode, minlength=EPISODES)
    succeeded = np.array([reward[episode == e].max() > 0 for e in range(EPISODES)])
    assert succeeded.any() and not succeeded.all(), succeeded  # successes and failures
    # A success ends at the step that lifted the cube; a failure runs out of time: lerobot's TimeLimitProcessorStep
    # counts the reset as one of its control_time_s * fps steps, so an episode holds at most that many - 1.
    limit = int(CONTROL_S * FPS) - 1
    for e in range(EPISODES):
        r = reward[episode == e]
        if succeeded[e]:
            assert lengths[e] < limit and r[-1] == 1.0 and (r[:-1] == 0).all()
        else:
            assert lengths[e] == limit and (r == 0).all()
    # viva-hilserl's episode log, written as the env stepped, says what the recorder wrote.
    logged = [json.loads(line) for line in episode_log.read_text().splitlines()]
    assert [e["success"] for e in logged] == succeeded.tolist()
    assert [e["length"] for e in logged] == lengths.tolist()
    assert [e["env_steps"] for e in logged] == np.cumsum(lengths).tolist()
    assert [e["env_return"] for e in logged] == [float(reward[episode == e].sum()) for e in range(EPISODES)]
    # The operator's actions, as the recorder took them from gym-hil's intervention contract: the gripper closes.
    action = _column(ds, F.ACTION)
    assert action.shape[1] == 4 and (action[:, 3] == 2.0).any() and np.abs(action[:, :3]).max() <= 1.0

    # 2. An image value on the front camera, seen through a crop and a resize.
    out = tmp_path / "value"
    train([*TINY_IMAGE_VALUE, f"--dataset.root={root}", f"--dataset.obs_key={FRONT}", f"--output_dir={out}",
           f"--dataset.cache_dir={tmp_path / 'cache'}", "--model.crop=[8,8,112,112]", "--model.resize=[64,64]"])
    value = ICVFValue.from_pretrained(out / "final")
    assert value.config.crop == [8, 8, 112, 112] and value.config.resize == [64, 64]
    first_success = int(np.flatnonzero(succeeded)[0])

    # 3. The report card: the goal where the first successful episode succeeded, labels from next.reward > 0.
    card_dir = tmp_path / "card"
    RC.main([f"--value={out}", f"--goal.dataset.root={root}", "--goal.episode=-1", "--goal.at_success=true",
             f"--dataset.root={root}", f"--output_dir={card_dir}"])
    card = json.loads((card_dir / "report_card.json").read_text())
    assert [card["episodes"][str(e)]["success"] for e in range(EPISODES)] == succeeded.tolist()
    assert card["labels"].startswith(F.REWARD) and card["num_success"] == succeeded.sum()
    assert (card_dir / "report_card.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    ends = np.cumsum(lengths)
    goal_frame = ends[first_success] - 1  # the success step is the episode's last: the frame it reached is itself
    assert card["reward_model"]["goal"] == {"goal_dataset_root": str(root), "goal_episode": first_success,
                                            "goal_frame": int(goal_frame - ends[first_success] + lengths[first_success])}

    # 4. The progress file under the defaults (task goal from the labels, normalised across the dataset), read
    # by lerobot's RA-BC weighting.
    from lerobot.policies.act.configuration_act import ACTConfig
    from lerobot.utils.sample_weighting import SampleWeightingConfig, make_sample_weighter
    from torch.utils.data import DataLoader

    p = tmp_path / "progress.parquet"
    P.main([f"--value={out}", f"--dataset.root={root}", f"--output_path={p}"])
    prov = P.read_provenance(p)
    start = int(ends[first_success] - lengths[first_success])
    assert prov["goal"]["source"] == "task_success" and prov["goal"]["label"] == f"{F.REWARD} > 0"
    assert (prov["goal"]["episode"], prov["goal"]["frame"]) == (first_success, int(goal_frame) - start)
    df = pd.read_parquet(p)
    assert len(df) == ds.meta.total_frames and df["progress_sparse"].between(0, 1).all()
    frames = np.stack([np.asarray(ds[i][FRONT]) for i in range(len(ds))])
    frames = torch.from_numpy((frames * 255).round().astype(np.uint8)).movedim(1, -1)
    with torch.no_grad():
        v = value.value(frames, frames[goal_frame:goal_frame + 1]).float().numpy()
    np.testing.assert_allclose(df["progress_sparse"], (v - v.min()) / (v.max() - v.min()), atol=2e-3)
    policy = type("Policy", (), {"config": ACTConfig(chunk_size=4, n_action_steps=4)})()
    weighter = make_sample_weighter(SampleWeightingConfig(type="rabc", progress_path=str(p)), policy,
                                    torch.device("cpu"))
    batch = next(iter(DataLoader(ds, batch_size=len(ds), shuffle=False)))
    w = weighter.compute_batch_weights(batch)[0].numpy()
    assert w.shape == (len(ds),) and np.isfinite(w).all() and abs(w.sum() - len(ds)) < 1e-2

    # 5. Relabelled with the ViVa reward (value form) and read by lerobot's learner's offline buffer.
    relabelled = tmp_path / "pick_viva"
    relabel.main([f"--dataset.root={root}", f"--output.root={relabelled}", f"--value.path={out / 'final'}",
                  f"--viva_reward.goal_dataset_root={root}", f"--viva_reward.goal_episode={first_success}",
                  "--viva_reward.beta=0.5", "--viva_reward.reward_form=value"])
    rl = LeRobotDataset("test/pick_viva", root=relabelled)
    new_reward = _column(rl, F.REWARD).reshape(-1)
    from viva_lerobot.rl.reward import DEFAULT_REWARD_SHIFT

    np.testing.assert_allclose(new_reward, reward + DEFAULT_REWARD_SHIFT + 0.5 * v, rtol=1e-4, atol=2e-3)
    buffer = ReplayBuffer.from_lerobot_dataset(rl, device="cpu", state_keys=[FRONT, F.OBS_STATE], optimize_memory=True)
    assert len(buffer) == len(rl)
    np.testing.assert_allclose(buffer.rewards[:len(rl)].numpy(), new_reward, rtol=1e-6)
