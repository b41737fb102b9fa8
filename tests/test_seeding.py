"""A run's --seed seeds everything random in it (rl/seeding.py): two seeds give different agents and actions,
the same seed twice gives the same run, bit for bit, and metrics.json records every part's seed."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from viva_lerobot.errors import VivaError
from viva_lerobot.rl.agent import SACRLPD
from viva_lerobot.rl.hub_policy import SACRLPDPolicy
from viva_lerobot.rl.seeding import SEEDING_VERSION, STREAMS, check_seed, derive, run_seeds
from viva_lerobot.rl.sweep_tables import seeding_note
from viva_lerobot.scripts.rl import main as viva_rl


def test_streams_are_distinct_deterministic_and_given_seeds_win():
    a, b = run_seeds(1), run_seeds(2)
    assert a == run_seeds(1)
    assert len({a[s] for s in STREAMS}) == len(STREAMS), "each part draws from its own stream"
    assert all(a[s] != b[s] for s in STREAMS), "a new --seed changes every part"
    assert run_seeds(1, agent_seed=7)["agent"] == 7 and run_seeds(1, agent_seed=7)["env"] == a["env"]
    assert derive(0, "agent") != 0  # version 1 seeded every agent 0
    for bad in (-5, 2**32, 1.5, "3", True):
        with pytest.raises(VivaError, match="--seed must be an integer from 0"):
            check_seed(bad)


def test_replay_and_prior_streams_are_not_the_same_draws():
    """With one integer for both (seeding version 1) the online and prior halves of a batch were drawn at the
    same relative positions; derived streams are unrelated."""
    s = run_seeds(3)
    on = np.random.default_rng(s["replay"]).integers(0, 1000, 256)
    off = np.random.default_rng(s["prior"]).integers(0, 1000, 256)
    same = np.random.default_rng(3).integers(0, 1000, 256)
    assert (np.random.default_rng(3).integers(0, 1000, 256) == same).all()  # what version 1 did
    assert abs(np.corrcoef(on, off)[0, 1]) < 0.2


def _run(tmp_path, name: str, seed: int) -> tuple[SACRLPD, dict]:
    out = tmp_path / name
    viva_rl(["--method=sac", "--env.type=gym", "--env.id=viva/PixelReach-v0", "--env.policy_obs=state",
             "--steps=40", "--start_training=1000", f"--seed={seed}", "--eval_freq=40", "--eval_episodes=1",
             "--agent.num_critics=2", "--agent.hidden_dims=[16,16]", "--agent.precision=no", "--torch_threads=1",
             f"--output_dir={out}", "--progress=false"])
    return SACRLPDPolicy.from_pretrained(out / "agent_final").agent, json.loads((out / "metrics.json").read_text())


def _random_tensors(agent: SACRLPD) -> dict[str, torch.Tensor]:
    """The agent's randomly initialised tensors: those whose elements are not all one value at init
    (LayerNorm scales start at 1 and biases at 0 in every seed)."""
    tensors = {f"actor.{k}": v for k, v in agent.actor.state_dict().items()}
    tensors |= {f"critic.{k}": v for k, v in agent.critic.state_dict().items()}
    return {k: v for k, v in tensors.items() if v.numel() > 1 and v.unique().numel() > 1}


def test_two_seeds_differ_in_weights_and_first_actions_and_one_seed_repeats_bit_for_bit(tmp_path):
    a1, m1 = _run(tmp_path, "a", 1)
    a2, m2 = _run(tmp_path, "b", 2)
    a1_again, m1_again = _run(tmp_path, "c", 1)
    t1, t2, t1_again = _random_tensors(a1), _random_tensors(a2), _random_tensors(a1_again)
    assert len(t1) >= 6, sorted(t1)
    equal = [k for k in t1 if torch.equal(t1[k], t2[k])]
    assert not equal, f"tensors equal across seeds 1 and 2: {equal}"
    assert all(torch.equal(t1[k], t1_again[k]) for k in t1), "the same seed gives the same agent"
    obs = np.zeros(a1.obs_dim, np.float32)
    first = [a.act(obs) for a in (a1, a2, a1_again)]  # each agent's first sampled action
    assert not np.array_equal(first[0], first[1]) and np.array_equal(first[0], first[2])
    # The recorded seeds, and the runs' figures, repeat exactly for one seed
    assert m1["seeding"] == SEEDING_VERSION and m1["seeds"] == run_seeds(1) and m2["seeds"] == run_seeds(2)
    assert m1["seeds"]["agent"] != m2["seeds"]["agent"]
    strip = lambda m: [{k: v for k, v in h.items() if k not in ("wall_s", "steps_per_s")} for h in m["history"]]
    assert strip(m1) == strip(m1_again)


def test_the_sweep_names_tables_made_with_the_shared_agent_seed():
    new = {"seeding": SEEDING_VERSION, "method": "viva"}
    old = {"method": "viva"}  # runs of version 1 recorded no `seeding`
    assert seeding_note({"viva": [new, new]}) == ""
    note = seeding_note({"viva": [old, old], "rlpd": [old]})
    assert "3 of 3 runs" in note and "same initial agent" in note and "MIXES" not in note
    mixed = seeding_note({"viva": [old, new], "rlpd": [new]})
    assert "1 of 3 runs" in mixed and "MIXES seeding versions within viva" in mixed
    # DreamerV2 was seeded by --seed (sheeprl) before version 2 too: old, but not a shared agent
    dreamer = seeding_note({"dreamerv2": [{"method": "dreamerv2"}]})
    assert "same initial agent" not in dreamer and "before seeding version" in dreamer
