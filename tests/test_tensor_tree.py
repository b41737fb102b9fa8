"""Tensor trees (viva_lerobot/tensor_tree.py): the checkpoints' optimiser and RNG states in safetensors + JSON,
read back exactly, and crafted files refused with one error naming the file."""

from __future__ import annotations

import json
import random

import numpy as np
import pytest
import torch

from viva_lerobot.errors import VivaError
from viva_lerobot.tensor_tree import load_tree, save_tree, tree_files


def _trained_adam(seed=0):
    torch.manual_seed(seed)
    net = torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.LayerNorm(4), torch.nn.Linear(4, 1))
    opt = torch.optim.Adam(net.parameters(), lr=1e-2)
    x = torch.randn(16, 3)
    for _ in range(3):
        opt.zero_grad()
        net(x).pow(2).mean().backward()
        opt.step()
    return net, opt, x


def test_an_optimiser_state_comes_back_exactly_and_the_next_step_agrees(tmp_path):
    net, opt, x = _trained_adam()
    state = opt.state_dict()
    assert all(isinstance(k, int) for k in state["state"])  # the int keys a JSON object could not keep
    save_tree({"net": net.state_dict(), "opt": state}, tmp_path / "t")
    back = load_tree(tmp_path / "t")
    assert set(back["opt"]["state"]) == set(state["state"])
    assert back["opt"]["param_groups"][0]["betas"] == state["param_groups"][0]["betas"]  # a tuple stays a tuple
    assert isinstance(back["opt"]["param_groups"][0]["betas"], tuple)

    net2, opt2, _ = _trained_adam(seed=1)  # other weights and moments, then the saved ones loaded over them
    net2.load_state_dict(back["net"])
    opt2.load_state_dict(back["opt"])
    for o, n in ((opt, net), (opt2, net2)):
        o.zero_grad()
        n(x).pow(2).mean().backward()
        o.step()
    for a, b in zip(net.parameters(), net2.parameters()):
        torch.testing.assert_close(a, b, rtol=0, atol=0)


def test_rng_states_come_back_and_draw_the_same_numbers(tmp_path):
    from viva_lerobot.icvf.checkpoint import capture_rng_state, restore_rng_state

    random.seed(3), np.random.seed(3), torch.manual_seed(3)
    np.random.normal()  # a cached gauss in numpy's legacy state
    save_tree(capture_rng_state(), tmp_path / "rng")
    expected = (random.random(), np.random.normal(), torch.rand(3))
    random.seed(9), np.random.seed(9), torch.manual_seed(9)
    restore_rng_state(load_tree(tmp_path / "rng"))
    got = (random.random(), np.random.normal(), torch.rand(3))
    assert got[0] == expected[0] and got[1] == expected[1]
    torch.testing.assert_close(got[2], expected[2], rtol=0, atol=0)


def test_shared_memory_tensors_and_special_floats_are_kept(tmp_path):
    base = torch.arange(6.0)
    tree = {"a": base[:3], "b": base.view(2, 3), "inf": float("inf"), "none": None, "$odd": 1, 5: [True, "s"]}
    save_tree(tree, tmp_path / "t")
    back = load_tree(tmp_path / "t")
    torch.testing.assert_close(back["a"], base[:3])
    torch.testing.assert_close(back["b"], base.view(2, 3))
    assert back["inf"] == float("inf") and back["none"] is None and back["$odd"] == 1 and back[5] == [True, "s"]


def test_what_cannot_be_saved_is_refused_with_where_it_is(tmp_path):
    with pytest.raises(TypeError, match=r"tree\.x\[1\]: a ndarray"):
        save_tree({"x": [1, np.zeros(2)]}, tmp_path / "t")
    with pytest.raises(TypeError, match="dict key of type"):
        save_tree({(1, 2): 0}, tmp_path / "t")


@pytest.mark.parametrize("case", ["missing_json", "junk_tensors", "short_tensors", "junk_json", "deep_json",
                                  "unknown_tensor", "odd_form", "bad_pair"])
def test_crafted_files_are_one_error_naming_the_file(tmp_path, case):
    net, opt, _ = _trained_adam()
    tensors, structure = save_tree(opt.state_dict(), tmp_path / "opt")
    bad = structure
    if case == "missing_json":
        structure.unlink()
    elif case == "junk_tensors":
        tensors.write_bytes(b"\xff" * 64)
        bad = tensors
    elif case == "short_tensors":
        tensors.write_bytes(tensors.read_bytes()[:-10])
        bad = tensors
    elif case == "junk_json":
        structure.write_bytes(b"\x80\x04\x95 not json")
    elif case == "deep_json":
        structure.write_text("[" * 100_000 + "]" * 100_000)
    elif case == "unknown_tensor":
        structure.write_text(json.dumps({"w": {"$tensor": "999"}}))
    elif case == "odd_form":
        structure.write_text(json.dumps({"w": {"$eval": "print(1)"}}))
    elif case == "bad_pair":
        structure.write_text(json.dumps({"$items": [[{"k": 1}, 2]]}))
    with pytest.raises(VivaError) as e:
        load_tree(tmp_path / "opt")
    assert str(bad) in str(e.value), e.value
    assert tree_files(tmp_path / "opt") == (tensors, structure)


def test_checkpoints_hold_no_pickle_and_an_earlier_versions_is_refused_in_one_line(tmp_path):
    """Both trainers' checkpoints: no file starts like a pickle or a torch.save zip; a folder with the earlier
    agent.pt / optimizer.pt is one line saying what it is."""
    from viva_lerobot.features import OBS_STATE
    from viva_lerobot.icvf import checkpoint as icvf_ck
    from viva_lerobot.icvf.config import MonolithicConfig, TrainConfig
    from viva_lerobot.icvf.model import ICVFValue
    from viva_lerobot.rl import checkpoint as rl_ck
    from viva_lerobot.rl.agent import SACRLPD, SACRLPDConfig
    from viva_lerobot.rl.replay import ReplayBuffer

    agent = SACRLPD(3, 2, SACRLPDConfig(num_critics=2, hidden_dims=(4, 4), batch_size=4))
    replay = ReplayBuffer(3, 2, 8, seed=0)
    rl_ck.save_checkpoint(tmp_path / "rl", agent, replay, {"step": 5})
    model = ICVFValue(MonolithicConfig(obs_key=OBS_STATE, obs_shape=[3], hidden_dims=[8]))
    target = ICVFValue(model.config)
    opt = torch.optim.Adam(model.parameters())
    ck = icvf_ck.save_checkpoint(tmp_path / "icvf", 7, model, target, opt, TrainConfig())
    for folder in (tmp_path / "rl" / "checkpoint", ck):
        for f in folder.iterdir():
            if f.suffix == ".npz":  # numpy's zip of .npy arrays, read with allow_pickle=False
                import zipfile

                assert all(n.endswith(".npy") for n in zipfile.ZipFile(f).namelist()), f
                continue
            head = f.read_bytes()[:2]
            assert head not in (b"\x80\x02", b"\x80\x04", b"\x80\x05", b"PK"), f
    back, state = rl_ck.load_checkpoint(tmp_path / "rl", ReplayBuffer(3, 2, 8, seed=0), "cpu")
    assert state == {"step": 5}
    for a, b in zip(agent.critic.parameters(), back.critic.parameters()):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    step, _, _, optim_state, _ = icvf_ck.load_checkpoint(ck)
    assert step == 7 and optim_state["param_groups"][0]["params"] == opt.state_dict()["param_groups"][0]["params"]

    for f in ("agent.json", "agent.safetensors"):
        (tmp_path / "rl" / "checkpoint" / f).unlink()
    (tmp_path / "rl" / "checkpoint" / "agent.pt").write_bytes(b"\x80\x04old")
    with pytest.raises(VivaError, match="agent.pt, a torch pickle, which this version does not load"):
        rl_ck.load_checkpoint(tmp_path / "rl", replay, "cpu")
    for f in ("optimizer.json", "optimizer.safetensors", icvf_ck.CHECKSUMS_FILE):
        (ck / f).unlink()
    (ck / "optimizer.pt").write_bytes(b"\x80\x04old")
    with pytest.raises(VivaError, match=r"optimizer.pt and rng.pt, torch pickles") as e:
        icvf_ck.load_checkpoint(ck)
    assert "\n" not in str(e.value) and str(ck) in str(e.value)
