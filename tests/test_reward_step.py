"""The `viva_reward` processor step in LeRobot's own processor pipeline, and `viva-relabel`.

The step runs inside lerobot 0.6.1's `DataProcessorPipeline` after its `VanillaObservationProcessorStep`
(what gym_manipulator's env pipeline does to an env's observation), on episodes of real datasets
replayed as env transitions (`create_transition`), and inside the pipeline lerobot's own
`make_processors` builds for gym-hil (that branch needs no simulator). The expected rewards are
`viva_reward` (the formula viva-rl uses) of `ICVFValue.value` on the same frames, computed apart
from the step. The relabelled dataset is read back by `LeRobotDataset`.
(tests/test_reward_step_gym_hil.py runs the same on gym-hil itself.)
"""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest
import torch
from conftest import FOREIGN_CAMERA
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.processor import (
    AddBatchDimensionProcessorStep,
    DataProcessorPipeline,
    ProcessorStepRegistry,
    TimeLimitProcessorStep,
    TransitionKey,
    VanillaObservationProcessorStep,
    create_transition,
    identity_transition,
)

import viva_lerobot.rewards  # noqa: F401  (registers viva_icvf and viva_reward)
from viva_lerobot import features as F
from viva_lerobot.data.index import EpisodeIndex
from viva_lerobot.errors import VivaError
from viva_lerobot.icvf.model import ICVFValue
from viva_lerobot.rewards.lerobot_rl import (
    EpisodeLog,
    make_processors_with_viva_reward,
    patch_episode_log,
    patch_lerobot_rl,
)
from viva_lerobot.rewards.reward_step import (
    INFO_ENV_REWARD,
    INFO_VALUE,
    STEP_NAME,
    VivaRewardProcessorStep,
    VivaRewardStepConfig,
    insert_viva_reward_step,
)
from viva_lerobot.rl.reward import viva_reward

BETA, GAMMA, SHIFT, SCALE = 0.5, 0.9, -1.0, 2.0


@pytest.fixture(scope="module")
def pm(pointmaze_small):
    index = EpisodeIndex([pointmaze_small], keys=[F.OBS_STATE, F.REWARD, F.DONE], progress=False)
    goal = index.get(F.OBS_STATE, np.array([index.ep_end[2] - 1]))[0]
    return index, goal


def _pipeline(step, max_steps=None):
    """gym_manipulator's env pipeline for gym-hil, with the step where the classifier goes."""
    steps = [VanillaObservationProcessorStep()]
    if max_steps:
        steps.append(TimeLimitProcessorStep(max_episode_steps=max_steps))
    steps += [step, AddBatchDimensionProcessorStep()]
    return DataProcessorPipeline(steps=steps, to_transition=identity_transition, to_output=identity_transition)


def _replay(pipeline, states, rewards, terminated_at_end=False):
    """One episode as lerobot.rl feeds its env pipeline: reset (pipeline.reset(), then the first
    observation), then one transition per step carrying s' and r (as `step_env_and_process_transition`)."""
    pipeline.reset()
    first = pipeline(create_transition(observation={"agent_pos": states[0]}))
    out = []
    for t in range(len(states) - 1):
        last = t == len(states) - 2
        out.append(pipeline(create_transition(observation={"agent_pos": states[t + 1]}, reward=float(rewards[t]),
                                              done=bool(last and terminated_at_end))))
    return first, out


def test_the_step_is_viva_reward_for_every_form(pointmaze_value, pm):
    index, goal = pm
    value = ICVFValue.from_pretrained(pointmaze_value)
    assert ProcessorStepRegistry.get(STEP_NAME) is VivaRewardProcessorStep
    for form, value_of, terminal in (("value", "state", True), ("value", "next_state", True),
                                     ("potential", "state", True), ("potential", "state", False)):
        step = VivaRewardProcessorStep(value_path=str(pointmaze_value), goal_state=goal.tolist(), beta=BETA,
                                       reward_form=form, gamma=GAMMA, reward_shift=SHIFT, reward_scale=SCALE,
                                       value_of=value_of, terminal_potential=terminal)
        pipeline = _pipeline(step)
        for e in (0, 3):  # two episodes through the same pipeline: the state is reset in between
            rows = np.arange(index.ep_start[e], index.ep_end[e])
            states = index.get(F.OBS_STATE, rows)
            r_env = index.get(F.REWARD, rows).reshape(-1)[:-1]
            first, out = _replay(pipeline, states, r_env, terminated_at_end=True)
            assert first[TransitionKey.REWARD] == 0.0  # the first observation has no transition into it
            v = value.value(states, goal[None]).float()
            masks = torch.ones(len(out))
            masks[-1] = 0.0  # the last transition terminated
            expected = viva_reward(torch.from_numpy(r_env), SHIFT, BETA, form, GAMMA, v[:-1], v[1:], SCALE, value_of,
                                   masks if terminal else None)
            got = np.array([o[TransitionKey.REWARD] for o in out])
            assert all(isinstance(o[TransitionKey.REWARD], float) for o in out)  # as lerobot.rl's rewards are
            np.testing.assert_allclose(got, expected.numpy(), rtol=1e-5, atol=1e-5)
            np.testing.assert_allclose([o[TransitionKey.INFO][INFO_ENV_REWARD] for o in out], r_env, atol=1e-6)
            assert np.std(got) > 0
            # The observation passes through untouched and gets its batch dimension after the step.
            assert out[0][TransitionKey.OBSERVATION][F.OBS_STATE].shape == (1, 4)


def test_truncation_resets_the_episode_and_keeps_v_next(pointmaze_value, pm):
    """TimeLimitProcessorStep (before the step, as in gym_manipulator) truncates: V(s') is kept (no
    terminal), and the next transition starts a new episode even without pipeline.reset()."""
    index, goal = pm
    value = ICVFValue.from_pretrained(pointmaze_value)
    step = VivaRewardProcessorStep(value_path=str(pointmaze_value), goal_state=goal.tolist(), beta=BETA,
                                   reward_form="potential", gamma=GAMMA, reward_shift=0.0)
    pipeline = _pipeline(step, max_steps=5)
    states = index.get(F.OBS_STATE, np.arange(index.ep_start[1], index.ep_start[1] + 9))
    pipeline.reset()
    pipeline(create_transition(observation={"agent_pos": states[0]}))
    got = [pipeline(create_transition(observation={"agent_pos": states[t + 1]})) for t in range(8)]
    truncated = [bool(o[TransitionKey.TRUNCATED]) for o in got]
    assert truncated.index(True) == 3  # lerobot's time limit counts the reset's transition too
    v = value.value(states, goal[None]).float().numpy()
    for t in range(4):  # the truncated transition's V(s') is not zeroed: truncation is no terminal
        assert got[t][TransitionKey.REWARD] == pytest.approx(BETA * (GAMMA * v[t + 1] - v[t]), abs=1e-5)
    # After the truncation the step starts over: the next observation is an episode's first.
    assert got[4][TransitionKey.REWARD] == 0.0


def test_pipeline_save_and_load_rebuild_the_step(pointmaze_value, pm, tmp_path):
    index, goal = pm
    step = VivaRewardProcessorStep(value_path=str(pointmaze_value), goal_state=goal.tolist(), beta=BETA,
                                   reward_form="potential", gamma=GAMMA, reward_shift=SHIFT)
    pipeline = _pipeline(step, max_steps=50)
    pipeline.save_pretrained(tmp_path / "env_processor")
    saved = json.loads(next((tmp_path / "env_processor").glob("*.json")).read_text())
    entry = next(s for s in saved["steps"] if s.get("registry_name") == STEP_NAME)
    assert entry["config"]["value_path"] == str(pointmaze_value) and entry["config"]["beta"] == BETA
    loaded = DataProcessorPipeline.from_pretrained(tmp_path / "env_processor", config_filename=
                                                   next((tmp_path / "env_processor").glob("*.json")).name,
                                                   to_transition=identity_transition, to_output=identity_transition)
    assert isinstance(loaded.steps[2], VivaRewardProcessorStep) and loaded.steps[2].reward_form == "potential"
    rows = np.arange(index.ep_start[0], index.ep_end[0])
    states, r = index.get(F.OBS_STATE, rows), index.get(F.REWARD, rows).reshape(-1)
    a = [o[TransitionKey.REWARD] for o in _replay(pipeline, states, r)[1]]
    b = [o[TransitionKey.REWARD] for o in _replay(loaded, states, r)[1]]
    np.testing.assert_allclose(a, b, rtol=0, atol=0)


def test_lerobots_make_processors_gets_the_step_where_the_classifier_goes(pointmaze_value):
    """lerobot's gym-hil env pipeline (its own make_processors), with the step by the helper and by the
    patch viva-hilserl applies to lerobot.rl's actor and gym_manipulator."""
    import lerobot.rl.gym_manipulator as gm
    from lerobot.envs.configs import HILSerlProcessorConfig, HILSerlRobotEnvConfig, ResetConfig
    from lerobot.rl import actor

    cfg = HILSerlRobotEnvConfig(name="gym_hil", task="PandaPickCube-v0", fps=10,
                                processor=HILSerlProcessorConfig(reset=ResetConfig(control_time_s=2.0)))
    viva = VivaRewardStepConfig(value_path=str(pointmaze_value), goal_state=[0.0] * 4, beta=BETA)
    env_p, _ = make_processors_with_viva_reward(None, None, cfg, "cpu", viva=viva)
    names = [type(s).__name__ for s in env_p.steps]
    assert names == ["GymHILAdapterProcessorStep", "Numpy2TorchActionProcessorStep", "VanillaObservationProcessorStep",
                     "TimeLimitProcessorStep", "VivaRewardProcessorStep", "AddBatchDimensionProcessorStep",
                     "DeviceProcessorStep"]
    with pytest.raises(VivaError, match="already has"):
        insert_viva_reward_step(env_p, VivaRewardProcessorStep(**viva.settings()))
    original = gm.make_processors
    restore = patch_lerobot_rl(viva)
    try:
        assert actor.make_processors is gm.make_processors and gm.make_processors is not original
        env_p, _ = actor.make_processors(None, None, cfg, "cpu")
        assert [type(s).__name__ for s in env_p.steps] == names
        restore_twice = patch_lerobot_rl(viva)  # patching again still gives one step
        assert sum(isinstance(s, VivaRewardProcessorStep) for s in gm.make_processors(None, None, cfg)[0].steps) == 1
        restore_twice()
    finally:
        restore()
    assert gm.make_processors is original and actor.make_processors is original


def test_viva_hilserl_command_line(pointmaze_value, capsys):
    from viva_lerobot.scripts import hilserl

    ours, theirs = hilserl.split_args(["--config_path=x.json", "--viva_reward.beta=0.3", "--value.path",
                                       "v", "--policy.device=cpu"])
    assert ours == ["--beta=0.3", "--value_path", "v"] and theirs == ["--config_path=x.json", "--policy.device=cpu"]
    with pytest.raises(SystemExit) as e:
        hilserl.main(["learner"])
    assert e.value.code == 2 and "one of actor, gym_manipulator" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        hilserl.main(["actor", "--viva_reward.beta=0.3"])
    assert e.value.code == 2 and "--value.path" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        hilserl.main(["actor", f"--value.path={pointmaze_value}", "--viva_reward.reward_form=squared"])
    assert e.value.code == 2 and "reward_form" in capsys.readouterr().err


def _transition(reward, env_reward=None, done=False, truncated=False, value=None):
    info = {} if env_reward is None else {INFO_ENV_REWARD: env_reward}
    if value is not None:
        info[INFO_VALUE] = value
    return {TransitionKey.REWARD: reward, TransitionKey.INFO: info, TransitionKey.DONE: done,
            TransitionKey.TRUNCATED: truncated}


def test_episode_log_gives_the_envs_own_return_whatever_reward_the_learner_got(tmp_path, capsys):
    path = tmp_path / "log" / "episodes.jsonl"
    log = EpisodeLog(path)
    # A shaped episode that succeeds at its third step, then one that runs out of time; then one without the step.
    for t in [_transition(-0.7, 0.0, value=-9.0), _transition(-0.5, 0.0, value=-4.0),
              _transition(0.4, 1.0, done=True, value=-1.5),
              _transition(-0.9, 0.0, value=-8.0), _transition(-0.8, 0.0, truncated=True, value=-7.5)]:
        log.record(t)
    log = EpisodeLog(path)  # a resumed actor goes on counting
    log.record(_transition(0.0))
    log.record(_transition(1.0, done=True))
    lines = [json.loads(line) for line in path.read_text().splitlines()]
    assert [(e["episode"], e["env_steps"], e["length"], e["success"]) for e in lines] == [
        (0, 3, 3, True), (1, 5, 2, False), (2, 7, 2, True)]
    assert [e["env_return"] for e in lines] == [1.0, 0.0, 1.0]
    np.testing.assert_allclose([e["reward_return"] for e in lines], [-0.8, -1.7, 1.0])
    assert [(e.get("value_first"), e.get("value_last")) for e in lines] == [(-9.0, -1.5), (-8.0, -7.5), (None, None)]

    from lerobot.rl import actor, gym_manipulator

    before = gym_manipulator.step_env_and_process_transition
    restore = patch_episode_log(tmp_path / "patched.jsonl")
    assert actor.step_env_and_process_transition is gym_manipulator.step_env_and_process_transition is not before
    assert actor.step_env_and_process_transition.__wrapped__ is before
    restore()
    assert actor.step_env_and_process_transition is gym_manipulator.step_env_and_process_transition is before

    from viva_lerobot.scripts import hilserl

    assert hilserl.split_episode_log(["--a=1", "--episode_log", "e.jsonl", "--b=2"]) == ("e.jsonl", ["--a=1", "--b=2"])
    assert hilserl.split_episode_log(["--episode_log=e.jsonl"]) == ("e.jsonl", [])
    with pytest.raises(SystemExit) as e:
        hilserl.split_episode_log(["--episode_log", "--b=2"])
    assert e.value.code == 2 and "--episode_log needs a file" in capsys.readouterr().err


def _tree_hash(root):
    h = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        if p.is_file():
            h.update(str(p.relative_to(root)).encode() + p.read_bytes())
    return h.hexdigest()


def test_relabel_writes_a_new_dataset_lerobot_reads(pointmaze_value, pointmaze_small, pm, tmp_path, capsys):
    from viva_lerobot.scripts.relabel import main

    index, goal = pm
    before = _tree_hash(pointmaze_small)
    out = tmp_path / "pm_viva"
    args = [f"--dataset.root={pointmaze_small}", f"--output.root={out}", f"--value.path={pointmaze_value}",
            f"--viva_reward.goal_state={json.dumps(goal.tolist())}", f"--viva_reward.beta={BETA}",
            "--viva_reward.reward_form=potential", f"--viva_reward.gamma={GAMMA}", f"--viva_reward.reward_shift={SHIFT}"]
    main(args)
    assert f"relabelled {index.num_frames} frames ({index.num_episodes} episodes)" in capsys.readouterr().out
    assert _tree_hash(pointmaze_small) == before  # the source is never changed
    ds = LeRobotDataset("test/pm_viva", root=out)
    got = np.asarray(ds.hf_dataset.with_format("numpy")[F.REWARD], np.float32).reshape(-1)
    # The expected reward: viva-rl's formula on the frames as viva-rl reads them; an episode's last frame
    # is its own successor, and next.done (true there) makes it terminal.
    n = index.num_frames
    value = ICVFValue.from_pretrained(pointmaze_value)
    v = value.value(index.get(F.OBS_STATE, np.arange(n)), goal[None]).float()
    nxt = np.arange(n) + 1
    nxt[index.dones] -= 1
    done = index.get(F.DONE, np.arange(n)).reshape(-1)
    expected = viva_reward(torch.from_numpy(index.get(F.REWARD, np.arange(n)).reshape(-1)), SHIFT, BETA, "potential",
                           GAMMA, v, v[nxt], masks=torch.from_numpy((~done).astype(np.float32)))
    order = np.asarray(ds.hf_dataset.with_format("numpy")["index"]).reshape(-1)
    np.testing.assert_allclose(got, expected.numpy()[order], rtol=1e-5, atol=1e-5)
    # Everything else as it was; the statistics of next.reward are the new rewards'.
    src = LeRobotDataset("test/pm_small", root=pointmaze_small)
    np.testing.assert_array_equal(ds[100][F.OBS_STATE].numpy(), src[100][F.OBS_STATE].numpy())
    assert ds.meta.total_episodes == src.meta.total_episodes and ds.meta.features == src.meta.features
    assert ds.meta.stats[F.REWARD]["mean"][0] == pytest.approx(float(got.mean()), abs=1e-5)
    assert ds.meta.stats[F.REWARD]["max"][0] == pytest.approx(float(got.max()), abs=1e-6)
    import pandas as pd  # per-episode statistics (lerobot's loader leaves the stats/ columns out)

    eps = pd.concat([pd.read_parquet(p) for p in sorted((out / "meta" / "episodes").rglob("*.parquet"))])
    ep3 = eps[eps["episode_index"] == 3].iloc[0]
    s, t = int(ep3["dataset_from_index"]), int(ep3["dataset_to_index"])
    assert ep3[f"stats/{F.REWARD}/mean"][0] == pytest.approx(float(got[s:t].mean()), abs=1e-5)
    assert ep3[f"stats/{F.REWARD}/count"][0] == t - s
    np.testing.assert_array_equal(src.meta.stats[F.OBS_STATE]["mean"], ds.meta.stats[F.OBS_STATE]["mean"])
    record = json.loads((out / "meta" / "viva_relabel.json").read_text())
    assert record["reward"]["reward_form"] == "potential" and record["source"]["root"] == str(pointmaze_small.resolve())
    # An existing output is refused without --overwrite, replaced with it; the source cannot be the output.
    with pytest.raises(SystemExit) as e:
        main(args)
    assert e.value.code == 2 and "--overwrite=true" in capsys.readouterr().err
    main([*args, "--overwrite=true", "--viva_reward.reward_form=value"])
    ds = LeRobotDataset("test/pm_viva", root=out)
    got = np.asarray(ds.hf_dataset.with_format("numpy")[F.REWARD], np.float32).reshape(-1)
    expected = viva_reward(torch.from_numpy(index.get(F.REWARD, np.arange(n)).reshape(-1)), SHIFT, BETA, "value",
                           GAMMA, v, v[nxt])
    np.testing.assert_allclose(got, expected.numpy()[order], rtol=1e-5, atol=1e-5)
    with pytest.raises(SystemExit) as e:
        main([*args[:1], f"--output.root={pointmaze_small}", *args[2:], "--overwrite=true"])
    assert e.value.code == 2 and "never changed" in capsys.readouterr().err
    assert _tree_hash(pointmaze_small) == before
    assert not list(tmp_path.glob(".pm_viva.*"))  # no temporary folder left


def test_image_value_step_and_relabel_of_a_dataset_without_rewards(foreign_dataset, foreign_image_value, tmp_path):
    """An image value on a camera of a dataset lerobot wrote (no next.reward, no next.done): the step reads
    the camera as VanillaObservationProcessorStep makes it (float (1, 3, H, W) in [0, 1]); the relabelled
    dataset gains next.reward (r = 0 plus the value term)."""
    from viva_lerobot.rewards.relabel import relabel_dataset

    key = FOREIGN_CAMERA
    viva = VivaRewardStepConfig(value_path=str(foreign_image_value), goal_dataset_root=str(foreign_dataset),
                                goal_episode=1, beta=BETA, reward_shift=SHIFT)
    index = EpisodeIndex([foreign_dataset], keys=[key], cache_dir=tmp_path / "cache", progress=False)
    frames = index.get(key, np.arange(index.ep_start[0], index.ep_end[0]))
    goal = index.get(key, np.array([index.ep_end[1] - 1]))[0]
    value = ICVFValue.from_pretrained(foreign_image_value)
    v = value.value(frames, goal[None]).float()
    step = VivaRewardProcessorStep(**viva.settings())
    pipeline = DataProcessorPipeline(steps=[VanillaObservationProcessorStep(), step, AddBatchDimensionProcessorStep()],
                                     to_transition=identity_transition, to_output=identity_transition)
    pipeline.reset()
    pipeline(create_transition(observation={"pixels": {"front": frames[0]}}))
    got = [pipeline(create_transition(observation={"pixels": {"front": f}}))[TransitionKey.REWARD] for f in frames[1:]]
    np.testing.assert_allclose(got, (SHIFT + BETA * v[:-1]).numpy(), rtol=1e-5, atol=1e-5)

    relabelled = tmp_path / "foreign_viva"
    relabel_dataset(foreign_dataset, relabelled, viva)
    ds = LeRobotDataset("test/foreign_viva", root=relabelled)
    assert ds.meta.features[F.REWARD] == {"dtype": "float32", "shape": (1,), "names": None}
    item = ds[index.ep_start[0] + 2]
    assert item[F.REWARD].shape == () and float(item[F.REWARD]) == pytest.approx(SHIFT + BETA * float(v[2]), abs=1e-5)
    assert item[key].shape == (3, 48, 64)  # the videos came along
    all_v = value.value(index.get(key, np.arange(index.num_frames)), goal[None]).float().numpy()
    order = np.asarray(ds.hf_dataset.with_format("numpy")["index"]).reshape(-1)
    np.testing.assert_allclose(np.asarray(ds.hf_dataset.with_format("numpy")[F.REWARD]).reshape(-1),
                               (SHIFT + BETA * all_v)[order], rtol=1e-5, atol=1e-5)


def test_the_goal_settings_have_one_place():
    """The step and the reward model read one definition of the goal's settings (GoalSettings), and the step
    hands every one of them to the reward model's config."""
    import dataclasses

    from viva_lerobot.rewards.configuration_viva_icvf import GoalSettings, VivaICVFConfig
    from viva_lerobot.rewards.reward_step import VivaRewardStepConfig

    goal_fields = {f.name for f in dataclasses.fields(GoalSettings)}
    assert issubclass(VivaICVFConfig, GoalSettings) and issubclass(VivaRewardStepConfig, GoalSettings)
    assert len(goal_fields) == 8 and goal_fields <= {f.name for f in dataclasses.fields(VivaICVFConfig)}
    step = VivaRewardStepConfig(value_path="v", goal_dataset_root="d", goal_episode=3, goal_frame=5, device="cpu")
    model_cfg = step.reward_model_config()
    assert model_cfg.goal_settings() == step.goal_settings() and model_cfg.goal_sources() == ["goal_dataset"]
