"""The online RL runner: env protocol, prior relabelling, the ViVa reward, a learning run, resume."""

import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

from viva_lerobot import features as F
from viva_lerobot.data.index import EpisodeIndex
from viva_lerobot.errors import VivaError
from viva_lerobot.mazes import SUCCESS_RADIUS
from viva_lerobot.rl.config import RLConfig
from viva_lerobot.rl.envs import FlatMazeEnv, MazeEnvConfig
from viva_lerobot.rl.frozen_value import make_reward_fn
from viva_lerobot.rl.prior import goal_state, load_prior
from viva_lerobot.rl.runner import run


def test_env_protocol_start_goal_truncation():
    cfg = MazeEnvConfig(robot="point", maze="large", episode_length=25)
    env = FlatMazeEnv(cfg)
    grid = cfg.grid()
    obs, _ = env.reset(seed=0)
    assert obs.shape == (4,) and obs.dtype == np.float32
    assert tuple(grid.xy_to_cell(obs[:2])) == (1, 1)  # the paper's task: D4RL's reset cell to its goal cell
    np.testing.assert_allclose(cfg.goal_xy(), grid.cell_to_xy(np.array([7, 9])))
    for t in range(25):
        obs, r, term, trunc, _ = env.step(np.zeros(2, np.float32))
        assert r == 0.0 and not term
    assert trunc, "the time limit truncates (it is not a terminal)"
    # Started next to the goal, moving onto it ends the episode with reward 1 (a true terminal).
    env2 = FlatMazeEnv(MazeEnvConfig(robot="point", maze="large", episode_length=200,
                                     start_cell=[1, 9], goal_cell=[1, 10]))
    obs, _ = env2.reset(seed=0)
    for t in range(200):
        goal = env2.unwrapped.goal
        obs, r, term, trunc, info = env2.step(np.clip(3 * (goal - obs[:2]) - 0.5 * obs[2:], -1, 1))
        if term or trunc:
            break
    assert term and r == 1.0 and info["success"]
    assert np.linalg.norm(obs[:2] - goal) <= SUCCESS_RADIUS


class _GoalAt(MazeEnvConfig):
    """A maze task whose goal is an arbitrary xy (the tests' relabelling targets)."""

    def __init__(self, xy, **kw):
        super().__init__(**kw)
        self._xy = np.asarray(xy, np.float32)

    def goal_xy(self):
        return self._xy


def test_prior_relabelled_for_the_task(pointmaze_small):
    index = EpisodeIndex([pointmaze_small], keys=[F.OBS_STATE, F.ACTION])
    corr = index.metas[0]["extra"]["corruption"]
    # Against the removed goal there is no success in the prior data ...
    data, _ = load_prior(pointmaze_small, _GoalAt(corr["goal"]), index=index)
    assert data.rewards.sum() == 0 and (data.masks == 1).all()
    assert len(data) == index.num_frames - index.num_episodes  # the last frame of each episode has no successor
    # ... while a goal on a visited point gives terminals exactly where s' reaches it.
    visited = index.get(F.OBS_STATE, np.array([index.ep_start[0] + 30]))[0, :2]
    data2, _ = load_prior(pointmaze_small, _GoalAt(visited), index=index)
    hit = np.linalg.norm(data2.next_observations[:, :2] - visited, axis=1) <= SUCCESS_RADIUS
    np.testing.assert_array_equal(data2.rewards, hit.astype(np.float32))
    np.testing.assert_array_equal(data2.masks, 1 - hit)
    # The value's goal is a dataset state with its xy replaced by the goal's.
    g = goal_state(data.observations, np.array([1.5, -2.5], np.float32))
    assert g[:2].tolist() == [1.5, -2.5]
    assert any(np.allclose(g[2:], s[2:]) for s in data.observations)


def test_prior_in_d4rl_frame_is_refused(pointmaze_small, tmp_path):
    import shutil

    root = tmp_path / "d4rl_frame"
    shutil.copytree(pointmaze_small, root)
    meta_path = root / "meta" / "viva.json"
    meta = json.loads(meta_path.read_text())
    meta["extra"]["coordinates"] = "d4rl"
    meta_path.write_text(json.dumps(meta))
    with pytest.raises(VivaError, match="d4rl_frame.*D4RL's coordinate frame.*minari"):
        load_prior(root, MazeEnvConfig())


def test_viva_reward_terms_match_hand_computation():
    from viva_lerobot.icvf.config import MonolithicConfig
    from viva_lerobot.icvf.model import ICVFValue

    torch.manual_seed(0)
    value = ICVFValue(MonolithicConfig(obs_shape=[4], hidden_dims=[16, 16])).eval()
    goal = np.array([1.0, 2.0, 0.0, 0.0], np.float32)
    obs, nxt, r = torch.randn(6, 4), torch.randn(6, 4), torch.tensor([0, 0, 1, 0, 0, 0.0])
    g = torch.as_tensor(goal)[None].expand(6, 4)
    with torch.no_grad():
        v_s = value(obs, g, g).mean(0)
        v_n = value(nxt, g, g).mean(0)
    out = make_reward_fn(value, goal, beta=0.5, form="value", gamma=0.9, shift=-1.0)(obs, nxt, r)
    torch.testing.assert_close(out, r - 1 + 0.5 * v_s)
    out = make_reward_fn(value, goal, beta=0.5, form="potential", gamma=0.9, shift=-1.0)(obs, nxt, r)
    torch.testing.assert_close(out, r - 1 + 0.5 * (0.9 * v_n - v_s))
    out = make_reward_fn(None, None, beta=0.5, form="value", gamma=0.9, shift=-1.0)(obs, nxt, r)
    torch.testing.assert_close(out, r - 1)


def test_the_potential_of_a_terminal_state_is_zero():
    """Potential-based shaping, Ng et al. 1999: F = gamma * Phi(s') * (1 - done) - Phi(s). At a true terminal
    (mask 0) the bonus is -beta * V(s); elsewhere beta * (gamma * V(s') - V(s)); without masks, as before."""
    from viva_lerobot.rl.reward import viva_reward

    r = torch.tensor([0.0, 0.0, 1.0])
    v, v_next = torch.tensor([-5.0, -3.0, -1.5]), torch.tensor([-4.0, -2.0, -0.5])
    masks = torch.tensor([1.0, 1.0, 0.0])
    out = viva_reward(r, -1.0, beta=2.0, form="potential", gamma=0.9, v=v, v_next=v_next, masks=masks)
    torch.testing.assert_close(out, torch.tensor([-1 + 2 * (0.9 * -4 + 5), -1 + 2 * (0.9 * -2 + 3), 1 - 1 + 2 * 1.5]))
    old = viva_reward(r, -1.0, beta=2.0, form="potential", gamma=0.9, v=v, v_next=v_next)
    assert float(old[2]) == pytest.approx(1 - 1 + 2 * (0.9 * -0.5 + 1.5))
    # The value form does not read masks.
    torch.testing.assert_close(viva_reward(r, -1.0, 2.0, "value", 0.9, v, v_next, masks=masks), r - 1 + 2 * v)


def test_potential_gamma_one_removes_the_pay_for_standing_still():
    """With the agent's gamma the potential term pays beta * (1 - gamma) * |V(s)| a step for staying at s (V <= 0):
    most far from the goal, where it can cancel the -1 shift. potential_gamma=1 (the method's own code's
    variant) pays nothing for staying and exactly the value change for moving; the runner reads it from the config."""
    from viva_lerobot.rl.config import RLConfig
    from viva_lerobot.rl.reward import viva_reward

    v = torch.tensor([-30.0, -2.0, -30.0])
    v_next = torch.tensor([-30.0, -2.0, -29.0])  # stay far, stay near, one step of progress far away
    r = torch.zeros(3)
    cfg = RLConfig(beta=3.0, reward_form="potential")
    assert cfg.shaping_gamma() == cfg.agent.gamma == 0.99
    invariant = viva_reward(r, -1.0, cfg.beta, cfg.reward_form, cfg.shaping_gamma(), v, v_next)
    torch.testing.assert_close(invariant[:2], torch.tensor([-1 + 3 * 0.01 * 30, -1 + 3 * 0.01 * 2]))
    cfg = RLConfig(beta=3.0, reward_form="potential", potential_gamma=1.0)
    plain = viva_reward(r, -1.0, cfg.beta, cfg.reward_form, cfg.shaping_gamma(), v, v_next)
    torch.testing.assert_close(plain, torch.tensor([-1.0, -1.0, -1 + 3 * 1.0]))


def test_stored_values_give_the_same_rewards_as_computing_them_per_batch():
    """The runner stores V(s, g), V(s', g) per transition (prior data at load, online at the env step);
    the shaped rewards of a 50/50 batch equal those of the value computed on the batch."""
    from viva_lerobot.icvf.config import MonolithicConfig
    from viva_lerobot.icvf.model import ICVFValue
    from viva_lerobot.rl.frozen_value import state_values
    from viva_lerobot.rl.replay import NEXT_VALUES, REWARDS, VALUES, OfflineData, ReplayBuffer, sample_symmetric
    from viva_lerobot.rl.reward import viva_reward

    torch.manual_seed(0)
    value = ICVFValue(MonolithicConfig(obs_shape=[4], hidden_dims=[16, 16])).eval()
    goal = np.array([1.0, 2.0, 0.0, 0.0], np.float32)
    rng = np.random.default_rng(0)
    s, a, s2 = rng.normal(size=(50, 4)), rng.normal(size=(50, 2)), rng.normal(size=(50, 4))
    offline = OfflineData(s, a, rng.integers(0, 2, 50), s2, np.zeros(50), seed=1)
    offline.set_values(state_values(value, goal, offline.observations), state_values(value, goal, offline.next_observations))
    online = ReplayBuffer(4, 2, 100, seed=2, with_values=True)
    for t in range(30):
        o, o2 = rng.normal(size=4).astype(np.float32), rng.normal(size=4).astype(np.float32)
        online.insert(o, rng.normal(size=2), float(t % 2), o2, False, *state_values(value, goal, np.stack([o, o2])))
    with pytest.raises(ValueError, match="value"):
        online.insert(o, rng.normal(size=2), 0.0, o2, False)
    batch = sample_symmetric(online, offline, 16, 2)
    for form in ("value", "potential"):
        stored = viva_reward(batch[REWARDS], -1.0, 0.3, form, 0.9, batch[VALUES], batch[NEXT_VALUES])
        computed = make_reward_fn(value, goal, 0.3, form, 0.9, -1.0)(
            batch["observations"], batch["next_observations"], batch[REWARDS])
        torch.testing.assert_close(stored, computed)


def test_the_reward_fn_and_the_training_loop_agree_on_a_batch_with_a_terminal():
    """make_reward_fn (the value computed on the batch) and the training loop's batch_rewards (the values
    the runner stored) give the same rewards with the batch's masks and the run's potential_gamma: at a
    terminal the potential form's V(s') is 0 with terminal_potential (the default), kept without it, and
    the value form ignores masks."""
    from viva_lerobot.icvf.config import MonolithicConfig
    from viva_lerobot.icvf.model import ICVFValue
    from viva_lerobot.rl.frozen_value import batch_rewards, reward_fn_for, state_values
    from viva_lerobot.rl.replay import MASKS, REWARDS, ReplayBuffer

    torch.manual_seed(0)
    value = ICVFValue(MonolithicConfig(obs_shape=[4], hidden_dims=[16, 16])).eval()
    goal = np.array([1.0, 2.0, 0.0, 0.0], np.float32)
    rng = np.random.default_rng(0)
    replay = ReplayBuffer(4, 2, 16, seed=0, with_values=True)
    for t in range(16):
        o, o2 = rng.normal(size=4).astype(np.float32), rng.normal(size=4).astype(np.float32)
        end = t % 4 == 3  # every 4th transition ends its episode
        replay.insert(o, rng.normal(size=2), float(end), o2, end, *state_values(value, goal, np.stack([o, o2])))
    batch = replay.sample(64)
    assert (batch[MASKS] == 0).any() and (batch[MASKS] == 1).any()
    terminal = batch[MASKS] == 0
    settings = [(form, terminal_potential, potential_gamma) for form in ("value", "potential")
                for terminal_potential in (True, False) for potential_gamma in (None, 1.0)]
    for form, terminal_potential, potential_gamma in settings:
        cfg = RLConfig(method="viva", reward_form=form, beta=0.3, reward_shift=-1.0, reward_scale=2.0,
                       terminal_potential=terminal_potential, potential_gamma=potential_gamma)
        loop = batch_rewards(cfg, batch)
        fn = reward_fn_for(cfg, value, goal)(batch["observations"], batch["next_observations"], batch[REWARDS],
                                             batch[MASKS])
        torch.testing.assert_close(fn, loop)
        unmasked = reward_fn_for(cfg, value, goal)(batch["observations"], batch["next_observations"],
                                                   batch[REWARDS])  # no masks: nothing terminal
        torch.testing.assert_close(fn[~terminal], unmasked[~terminal])
        if form == "potential" and terminal_potential:
            v_next = torch.as_tensor(state_values(value, goal, batch["next_observations"].numpy()))
            torch.testing.assert_close(unmasked[terminal] - fn[terminal],
                                       2.0 * 0.3 * cfg.shaping_gamma() * v_next[terminal])
        else:
            torch.testing.assert_close(fn, unmasked)


def _easy(tmp_path, name, **kw):
    # One cell from start to goal: a random policy gets there in about 17% of 100-step episodes. The sparse reward
    # (1 once) is small beside the entropy term at RLPD's initial temperature 1.0, so the temperature starts at 0.1.
    # Measured over seeds 0-7 (AMD EPYC with avx512_bf16, 4,000 steps): 7 of 8 end at success >= 0.8 in float32 and
    # in bf16 (seed 5 never reaches the goal in training); seed 1 is above 0.8 from 500 steps on in both.
    cfg = RLConfig(method="sac", env=MazeEnvConfig(robot="point", maze="umaze", episode_length=100,
                                                    start_cell=[1, 1], goal_cell=[1, 2]),
                   steps=4000, start_training=300, eval_freq=500, eval_episodes=10, save_freq=1000,
                   output_dir=tmp_path / name, progress=False, seed=1)
    cfg.agent.num_critics, cfg.agent.hidden_dims, cfg.agent.batch_size = 2, (64, 64), 128
    cfg.agent.init_temperature = 0.1
    for k, v in kw.items():
        setattr(cfg, k, v)
    return cfg


@pytest.mark.precision
def test_short_run_learns_an_easy_task(tmp_path):
    """SAC from scratch on a short UMaze task: final success well above a random policy's."""
    cfg = _easy(tmp_path, "sac")
    env = FlatMazeEnv(cfg.env)
    rng = np.random.default_rng(0)
    random_success = []
    for e in range(30):
        env.reset(seed=e)
        while True:
            _, _, term, trunc, _ = env.step(rng.uniform(-1, 1, 2))
            if term or trunc:
                random_success.append(term)
                break
    result = run(cfg)
    base = float(np.mean(random_success))
    assert 0 < base < 0.4
    assert result["final_success"] >= base + 0.3, (result["final_success"], base)
    m = json.loads((tmp_path / "sac" / "metrics.json").read_text())
    assert m["steps"] == 4000 and [h["step"] for h in m["history"]] == list(range(500, 4001, 500))
    # Each evaluation says where its episodes ended and what the critic thought along the first one.
    last = m["history"][-1]
    assert len(last["final_xy"]) == 10 and all(np.isfinite([last["q_start"], last["q_mean"], last["q_end"]]))
    ends = np.linalg.norm(np.asarray(last["final_xy"]) - cfg.env.goal_xy(), axis=1)
    # success ends within SUCCESS_RADIUS of the env's goal, which gymnasium-robotics jitters inside the goal cell
    assert (ends <= 1.0).mean() >= last["success"] > 0


@pytest.mark.slow
def test_killed_run_resumes_to_the_same_step_count(tmp_path):
    out = tmp_path / "run"
    args = [sys.executable, "-m", "viva_lerobot.scripts.rl", "--method=sac", "--env.maze=umaze",
            "--env.episode_length=100", "--env.start_cell=[1,1]", "--env.goal_cell=[1,2]", "--steps=1600",
            "--start_training=200", "--eval_freq=200", "--eval_episodes=2", "--save_freq=400",
            "--agent.num_critics=2", "--agent.hidden_dims=[32,32]", "--agent.batch_size=64",
            f"--output_dir={out}", "--progress=false"]
    p = subprocess.Popen(args)
    deadline = time.time() + 240
    while not (out / "checkpoint" / "state.json").exists() or \
            json.loads((out / "checkpoint" / "state.json").read_text())["step"] < 800:
        assert time.time() < deadline and p.poll() is None
        time.sleep(0.5)
    p.send_signal(signal.SIGKILL)
    p.wait()
    assert not (out / "metrics.json").exists()
    before = json.loads((out / "checkpoint" / "state.json").read_text())["wall_s"]
    t0 = time.time()
    subprocess.run(args + ["--resume=true"], check=True, timeout=300)
    m = json.loads((out / "metrics.json").read_text())
    # the run's wall-clock is the checkpoint's plus the resumed process's, not the resumed part alone
    assert m["wall_s_complete"] and before > 0 and before < m["wall_s"] <= before + time.time() - t0 + 1
    steps = [h["step"] for h in m["history"]]
    assert m["steps"] == 1600 and steps == list(range(200, 1601, 200)), steps
    events = [json.loads(l) for l in (out / "log.jsonl").read_text().splitlines() if '"event"' in l]
    assert [e["step"] for e in events][0] == 0 and events[-1]["step"] >= 800


def test_release_free_memory_trims_the_heap_on_glibc():
    import platform

    from viva_lerobot.sysutil import release_free_memory

    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        pytest.skip("malloc_trim is glibc's")
    assert release_free_memory() is True


@pytest.mark.parametrize("name", ["rl_pointmaze_corrupt", "rl_antmaze_large_corrupt"])
def test_rl_recipes_load(name):
    from pathlib import Path

    import draccus

    from viva_lerobot.rl.agent import SACRLPDConfig

    recipe = Path(__file__).resolve().parents[1] / "recipes" / f"{name}.yaml"
    cfg = draccus.parse(RLConfig, config_path=recipe, args=[])
    assert cfg.method == "viva" and cfg.reward_shift == -1.0 and cfg.agent.num_critics == 10
    if name == "rl_antmaze_large_corrupt":  # the ViVa paper's AntMaze settings
        paper = SACRLPDConfig.antmaze()
        assert (cfg.agent.utd_ratio, tuple(cfg.agent.hidden_dims), cfg.agent.critic_subset, cfg.agent.backup_entropy) \
            == (paper.utd_ratio, tuple(paper.hidden_dims), paper.critic_subset, paper.backup_entropy)
        assert cfg.beta == 0.001 and cfg.env.robot == "ant" and cfg.env.episode_length == 1000
    else:
        assert cfg.env.robot == "point" and cfg.env.maze == "large"
    start, goal = cfg.env.cells()
    assert tuple(start) == (1, 1) and tuple(goal) == (7, 9)  # the paper's task


def test_the_method_codes_antmaze_reward_is_one_setting_of_the_formula():
    """The method's own AntMaze code's reward is (r + 0.001 * V(s', g)) * 10 - 1."""
    from viva_lerobot.rl.reward import viva_reward

    r = torch.tensor([0.0, 1.0, 0.0])
    v, v_next = torch.tensor([-50.0, -2.0, -300.0]), torch.tensor([-40.0, 0.0, -310.0])
    out = viva_reward(r, shift=-1.0, beta=0.001, form="value", v=v, v_next=v_next, scale=10.0, value_of="next_state")
    torch.testing.assert_close(out, torch.tensor([(0 - 0.040) * 10 - 1, (1 + 0.0) * 10 - 1, (0 - 0.310) * 10 - 1]))
    same_state = viva_reward(r, shift=-1.0, beta=0.001, form="value", v=v, v_next=v_next, scale=10.0)
    torch.testing.assert_close(same_state, torch.tensor([(0 - 0.050) * 10 - 1, (1 - 0.002) * 10 - 1, (0 - 0.300) * 10 - 1]))
