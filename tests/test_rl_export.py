"""What an online run leaves (rl/online_recorder.py, rl/hub_policy.py, rl/saved_agent.py): its training episodes as a LeRobot dataset read back by
lerobot's own `LeRobotDataset`, the agent in the hub's folder format (`from_pretrained`, `push_to_hub`,
the hub intercepted at HfApi as in test_value_card.py), and `viva-eval-policy` evaluating it alone.

The runs are short ones on the toy task `viva/PixelReach-v0` (3-step episodes)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from huggingface_hub import HfApi, ModelCard
from test_rl_visual import TINY_PIXELS, reach_env, reach_prior  # noqa: F401  (reach_prior: a fixture)

from viva_lerobot import features as F
from viva_lerobot.errors import VivaError
from viva_lerobot.refs import DatasetRef, ValueRef
from viva_lerobot.rl import hub_policy, online_recorder, runner
from viva_lerobot.rl.agent import SACRLPDConfig
from viva_lerobot.rl.config import RLConfig
from viva_lerobot.rl.hub_policy import SACRLPDPolicy
from viva_lerobot.rl.online_recorder import NEXT_VALUE, VALUE, VIVA_REWARD
from viva_lerobot.rl.prior import GoalConfig
from viva_lerobot.rl.runner import run
from viva_lerobot.rl.saved_agent import evaluate_policy


def _cfg(out: Path, **kw) -> RLConfig:
    cfg = RLConfig(method="sac", env=reach_env(policy_obs="state"), steps=300, start_training=100, eval_freq=150,
                   eval_episodes=10, save_freq=10_000, output_dir=out, progress=False, seed=0,
                   reward_shift=0.0, record_dataset=True, keep_replay=True)
    cfg.agent = SACRLPDConfig(num_critics=2, critic_subset=2, hidden_dims=(32, 32), batch_size=32, precision="no")
    for k, v in kw.items():
        setattr(cfg, k, v)
    return cfg


def _read(root: Path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("viva-rl/online", root=root)
    cols = ds.hf_dataset.with_format("numpy")
    return ds, {k: np.asarray(cols[k]) for k in ds.hf_dataset.column_names if k != "observation.image"}


@pytest.fixture(scope="module")
def viva_run(tmp_path_factory, reach_prior):  # noqa: F811
    """A viva run (a tiny state value, the goal a held-out frame) with recording on; the live agent kept."""
    from viva_lerobot.scripts.train import main as train

    tmp = tmp_path_factory.mktemp("export")
    train([f"--dataset.root={reach_prior}", f"--output_dir={tmp / 'value'}", "--dataset.obs_key=observation.state",
           "--model.type=monolithic", "--model.hidden_dims=[32,32]", "--steps=20", "--log_freq=10",
           "--optimizer.batch_size=32", "--tracker=none", "--num_workers=0", "--mixed_precision=no",
           f"--dataset.cache_dir={tmp / 'cache'}"])
    held_out = shutil.copytree(reach_prior, tmp / "held_out")
    cfg = _cfg(tmp / "viva", method="viva", dataset=DatasetRef(reach_prior), value=ValueRef(tmp / "value" / "final"), beta=0.5,
               goal=GoalConfig(dataset=DatasetRef(held_out), episode=0, frame=-1))
    live = {}
    save = runner.save_agent

    def keep(out, agent, *args, **kw):
        live["agent"] = agent
        return save(out, agent, *args, **kw)

    mp = pytest.MonkeyPatch()
    mp.setattr(runner, "save_agent", keep)
    try:
        result = run(cfg)
    finally:
        mp.undo()
    return cfg, result, live["agent"]


def test_the_online_episodes_are_a_lerobot_dataset_of_what_the_run_stored(viva_run):
    cfg, result, _ = viva_run
    out = Path(cfg.output_dir)
    assert not (out / online_recorder.EPISODES_DIR).exists()  # the work folder is gone once the dataset is written
    ds, cols = _read(out / online_recorder.DATASET_DIR)
    episodes = result["history"][-1]["episodes"]  # finished training episodes by the last step
    assert ds.num_episodes == episodes > 50
    with np.load(out / "replay.npz") as z:
        replay = {k: z[k] for k in z.files}
    n = ds.num_frames
    assert 300 - 3 < n <= 300  # every step of every finished episode (the last one may be cut by the budget)
    # One frame per env step, in the order the replay buffer got them.
    np.testing.assert_array_equal(cols[F.OBS_STATE], replay["observations"][:n])
    np.testing.assert_array_equal(cols[F.ACTION], replay["actions"][:n])
    np.testing.assert_array_equal(cols[F.REWARD].reshape(-1), replay["rewards"][:n])
    np.testing.assert_array_equal(cols[VALUE].reshape(-1), replay["values"][:n])
    np.testing.assert_array_equal(cols[NEXT_VALUE].reshape(-1), replay["next_values"][:n])
    np.testing.assert_array_equal(1 - cols[F.TERMINAL].reshape(-1).astype(np.float32), replay["masks"][:n])
    # The reward the agent trained on: the value form, r + beta V(s, g) + shift (scale 1, shift 0 here).
    np.testing.assert_allclose(cols[VIVA_REWARD].reshape(-1), replay["rewards"][:n] + 0.5 * replay["values"][:n],
                               rtol=1e-6, atol=1e-6)
    # Episodes: 1 to 3 steps, the last frame done, success exactly where the env rewarded.
    ep = cols["episode_index"]
    lengths = np.bincount(ep)
    assert len(lengths) == episodes and lengths.min() >= 1 and lengths.max() <= 3
    done = cols[F.DONE].reshape(-1)
    assert done.sum() == episodes and np.all(done[np.cumsum(lengths) - 1])
    np.testing.assert_array_equal(cols[F.SUCCESS].reshape(-1), cols[F.REWARD].reshape(-1) > 0)
    assert cols[F.SUCCESS].any() and ds.meta.tasks.index.tolist() == ["viva/PixelReach-v0"]
    # A frame as LeRobotDataset gives it to a trainer.
    frame = ds[int(np.cumsum(lengths)[0])]
    assert frame["episode_index"] == 1 and frame["frame_index"] == 0
    meta = json.loads((out / online_recorder.DATASET_DIR / "meta" / "viva.json").read_text())
    assert meta["extra"]["method"] == "viva" and meta["config"]["beta"] == 0.5


def test_the_agent_is_saved_in_the_hub_format_and_acts_as_the_run_left_it(viva_run):
    cfg, result, agent = viva_run
    folder = Path(cfg.output_dir) / hub_policy.AGENT_DIR
    assert {"model.safetensors", "config.json", "README.md"} <= {p.name for p in folder.iterdir()}
    assert not (Path(cfg.output_dir) / "agent_final.pt").exists()
    policy = SACRLPDPolicy.from_pretrained(folder)
    with np.load(Path(cfg.output_dir) / "replay.npz") as z:
        obs = z["observations"]
    np.testing.assert_array_equal(policy.act(obs), agent.act(obs, deterministic=True))
    np.testing.assert_array_equal(SACRLPDPolicy.from_pretrained(folder).agent.act(obs[:5], deterministic=True),
                                  agent.act(obs[:5], deterministic=True))
    live = {f"actor.{k}": v for k, v in agent.actor.state_dict().items()}
    live |= {f"critic.{k}": v for k, v in agent.critic.state_dict().items()}
    loaded = policy.state_dict()
    assert all(torch.equal(loaded[k], v) for k, v in live.items())
    assert torch.equal(loaded["log_alpha"], agent.log_alpha.detach())
    config = json.loads((folder / "config.json").read_text())
    assert config["obs_shape"] == [2] and config["action_dim"] == 2 and config["run"]["method"] == "viva"
    card = ModelCard.load(folder / "README.md")
    assert card.data.to_dict()["library_name"] == "viva-lerobot"
    assert f"success {result['final_success']:.3f}" in card.text and "viva-eval-policy" in card.text


def test_eval_policy_alone_gives_the_runs_final_evaluation(viva_run, tmp_path, capsys):
    from viva_lerobot.scripts.eval_policy import main

    cfg, result, _ = viva_run
    main([f"--policy.path={Path(cfg.output_dir) / hub_policy.AGENT_DIR}", f"--output_dir={tmp_path}"])
    got = json.loads((tmp_path / "eval_metrics.json").read_text())
    final = result["history"][-1]
    assert (got["success"], got["return"], got["length"]) == (final["success"], final["return"], final["length"])
    assert got["episodes"] == cfg.eval_episodes and got["seed"] == 10_000 + cfg.steps
    assert f"success {final['success']:.3f}" in capsys.readouterr().out
    # Other seeds: another evaluation of the same agent.
    main([f"--policy.path={Path(cfg.output_dir) / hub_policy.AGENT_DIR}", "--eval_episodes=3", "--seed=5"])
    assert "3 episodes from seed 5" in capsys.readouterr().out


def test_push_to_hub_uploads_the_saved_folder(viva_run, monkeypatch):
    cfg, _, _ = viva_run
    policy = SACRLPDPolicy.from_pretrained(Path(cfg.output_dir) / hub_policy.AGENT_DIR)
    uploaded = {}

    def create_repo(self, repo_id, **kwargs):
        from huggingface_hub import RepoUrl

        return RepoUrl(f"https://huggingface.co/{repo_id}")

    def upload_folder(self, *, repo_id, folder_path, **kwargs):
        uploaded["repo_id"] = repo_id
        uploaded["files"] = {p.name: p.read_bytes() for p in Path(folder_path).rglob("*") if p.is_file()}
        uploaded["folder"] = Path(folder_path)
        shutil.copytree(folder_path, uploaded["folder"].parent / "copy")  # what a download would give
        return "https://huggingface.co/commit/x"

    monkeypatch.setattr(HfApi, "create_repo", create_repo)
    monkeypatch.setattr(HfApi, "upload_folder", upload_folder)
    policy.push_to_hub("me/reach_agent")
    files = uploaded["files"]
    assert uploaded["repo_id"] == "me/reach_agent" and {"model.safetensors", "config.json", "README.md"} <= set(files)
    readme = files["README.md"].decode()
    assert readme.count("# me/reach_agent") == 1 and "SACRLPDPolicy.from_pretrained('me/reach_agent')" in readme
    assert json.loads(files["config.json"])["run"]["method"] == "viva"


def test_push_to_hub_offline_fails_with_a_clear_message(viva_run):
    cfg, _, _ = viva_run
    policy = SACRLPDPolicy.from_pretrained(Path(cfg.output_dir) / hub_policy.AGENT_DIR)
    with pytest.raises(VivaError, match=r"push_to_hub\('me/x'\) failed: .*agent_final"):
        policy.push_to_hub("me/x")


def test_a_pixel_agent_round_trips_and_its_images_are_recorded(tmp_path):
    cfg = _cfg(tmp_path / "pix", env=reach_env(policy_obs="image"), steps=60, start_training=60, eval_freq=60,
               eval_episodes=3)
    cfg.agent.pixels = TINY_PIXELS
    result = run(cfg)
    ds, cols = _read(tmp_path / "pix" / online_recorder.DATASET_DIR)
    assert ds.num_episodes == result["history"][-1]["episodes"] and VALUE not in cols
    with np.load(tmp_path / "pix" / "replay.npz") as z:
        frames, index = z["frames"], z["obs_index"]
    first = ds[0]["observation.image"]  # lerobot's reader: float CHW in [0, 1]
    assert first.shape == (3, 16, 16)
    np.testing.assert_array_equal((first.permute(1, 2, 0).numpy() * 255).round().astype(np.uint8), frames[index[0]])
    assert ds.meta.features["observation.state"]["shape"] == (2,)  # the env's state is recorded beside the image
    policy = SACRLPDPolicy.from_pretrained(tmp_path / "pix" / hub_policy.AGENT_DIR)
    assert policy.agent.is_pixel
    images = frames[index[:8]]
    again = SACRLPDPolicy.from_pretrained(tmp_path / "pix" / hub_policy.AGENT_DIR)
    np.testing.assert_array_equal(policy.act(images), again.act(images))
    assert {k for k in policy.state_dict() if k.startswith("encoders.")}


def test_resume_records_each_episode_once(tmp_path, monkeypatch):
    """Killed after a checkpoint: the resumed run drops the episodes recorded after it and runs them again."""
    cfg = _cfg(tmp_path / "r", save_freq=100)
    calls = {"n": 0}
    insert = runner.ReplayBuffer.insert

    def dies_at_step_250(self, *args, **kw):
        calls["n"] += 1
        if calls["n"] == 250:
            raise KeyboardInterrupt
        return insert(self, *args, **kw)

    monkeypatch.setattr(runner.ReplayBuffer, "insert", dies_at_step_250)
    with pytest.raises(KeyboardInterrupt):
        run(cfg)
    ck = json.loads((tmp_path / "r" / "checkpoint" / "state.json").read_text())
    recorded = sorted((tmp_path / "r" / online_recorder.EPISODES_DIR).glob("episode_*.npz"))
    assert ck["step"] == 200 and len(recorded) > ck["episodes"]  # episodes after the checkpoint were written
    monkeypatch.setattr(runner.ReplayBuffer, "insert", insert)
    cfg.resume = True
    result = run(cfg)
    ds, cols = _read(tmp_path / "r" / online_recorder.DATASET_DIR)
    assert ds.num_episodes == result["history"][-1]["episodes"]
    with np.load(tmp_path / "r" / "replay.npz") as z:
        actions = z["actions"]
    # Every recorded step is a step of the replay buffer, each once and in order (the replay also holds the
    # steps of the episode the kill cut short, which the dataset does not).
    where = {a.tobytes(): i for i, a in enumerate(actions)}
    rows = [where[a.tobytes()] for a in cols[F.ACTION]]
    assert len(rows) == len(set(rows)) and rows == sorted(rows)
    assert len(actions) - 6 <= len(rows) <= len(actions)


def test_loading_what_is_not_a_saved_agent_is_one_clear_error(tmp_path):
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "agent_final.pt").write_bytes(b"")
    with pytest.raises(VivaError, match="not a saved viva-rl agent.*old pickle format"):
        SACRLPDPolicy.from_pretrained(tmp_path / "old")
    with pytest.raises(VivaError, match="cannot load a viva-rl agent from 'nobody/none'"):
        SACRLPDPolicy.from_pretrained("nobody/none")


def test_a_maze_run_records_its_states_and_evaluates_again_alone(tmp_path):
    """PointMaze (MuJoCo): the env's fps in the dataset, and the same final evaluation from the saved agent."""
    from viva_lerobot.rl.envs import MazeEnvConfig

    env = MazeEnvConfig(robot="point", maze="umaze", episode_length=100, start_cell=[1, 1], goal_cell=[1, 2])
    cfg = _cfg(tmp_path / "maze", env=env, steps=300, start_training=200, eval_freq=300, eval_episodes=2,
               reward_shift=-1.0)
    result = run(cfg)
    ds, cols = _read(tmp_path / "maze" / online_recorder.DATASET_DIR)
    with np.load(tmp_path / "maze" / "replay.npz") as z:
        states = z["observations"]
    assert ds.num_episodes == result["history"][-1]["episodes"] >= 2
    np.testing.assert_array_equal(cols[F.OBS_STATE], states[:ds.num_frames])
    assert ds.fps == 100  # one MuJoCo step of 0.01 s a frame, as in the converters' PointMaze datasets
    ev = evaluate_policy(SACRLPDPolicy.from_pretrained(tmp_path / "maze" / hub_policy.AGENT_DIR))
    final = result["history"][-1]
    assert (ev["success"], ev["return"], ev["length"]) == (final["success"], final["return"], final["length"])
