"""The ICVF trainer end to end on a chain MDP held in memory (ArrayIndex): learning, outputs,
kill + resume, non-finite loss, init_from, the batch stream and crop augmentation."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.stats import spearmanr

from viva_lerobot.errors import VivaError
from viva_lerobot.features import OBS_IMAGE, OBS_STATE
from viva_lerobot.icvf.augment import random_crop
from viva_lerobot.icvf.batches import BatchStream, make_loader
from viva_lerobot.icvf.config import (
    ICVFConfig,
    MLPEncoderConfig,
    MonolithicConfig,
    OptimizerConfig,
    PretrainedValueConfig,
    TrainConfig,
)
from viva_lerobot.icvf.data import ArrayIndex
from viva_lerobot.icvf.model import ICVFValue
from viva_lerobot.icvf.sampler import ICVFSampler
from viva_lerobot.icvf.trainer import NonFiniteLossError, train
from viva_lerobot.scripts.train import main

CHAIN_LEN = 16


def chain_index(episodes: int = 100, seed: int = 0) -> ArrayIndex:
    """States 0..L-1 on a line (one-hot); every episode starts somewhere left and walks right to L-1."""
    rng = np.random.default_rng(seed)
    positions, dones = [], []
    for _ in range(episodes):
        traj = np.arange(rng.integers(0, CHAIN_LEN // 2), CHAIN_LEN)
        positions.append(traj)
        dones.append(np.arange(len(traj)) == len(traj) - 1)
    obs = np.eye(CHAIN_LEN, dtype=np.float32)[np.concatenate(positions)]
    return ArrayIndex({OBS_STATE: obs}, np.concatenate(dones), name="chain")


def chain_config(output_dir, **changes) -> TrainConfig:
    fields = {
        "model": MonolithicConfig(hidden_dims=[64, 64]),
        # The method's goal mix; a fast target (tau 0.05) so a few hundred steps propagate 16 states.
        "icvf": ICVFConfig(discount=0.95, tau=0.05, p_trajgoal=0.8, p_randomgoal=0.1, p_currgoal=0.1,
                           intent_sametraj=True),
        "optimizer": OptimizerConfig(lr=1e-3, batch_size=128),
        "steps": 600, "log_freq": 50, "save_freq": 300, "output_dir": str(output_dir), "tracker": "none",
        "num_workers": 0, "torch_threads": 1,
    }
    fields.update(changes)
    return TrainConfig(**fields)


@pytest.fixture(autouse=True)
def _restore_threads():
    threads = torch.get_num_threads()
    yield
    torch.set_num_threads(threads)


def _log(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]


@pytest.mark.precision
@pytest.mark.parametrize("mixed_precision", ["no", "bf16", "auto"])
def test_chain_mdp_value_orders_states_by_distance(tmp_path, mixed_precision):
    out = tmp_path / "run"
    metrics = train(chain_config(out, mixed_precision=mixed_precision), chain_index())

    model = ICVFValue.from_pretrained(out / "final")
    eye = torch.eye(CHAIN_LEN)
    values, distances = [], []
    for goal in range(2, CHAIN_LEN):  # every reachable (state, goal) pair: states left of the goal
        values.append(model.value(eye[: goal + 1], eye[goal]).numpy())
        distances.append(goal - np.arange(goal + 1))
    rho = spearmanr(np.concatenate(values), -np.concatenate(distances)).statistic
    assert rho > 0.9, f"Spearman(V, -distance) = {rho:.3f}"

    assert metrics["steps"] == 600 and metrics["final_loss"] < _log(out)[0]["loss_avg"]
    saved = json.loads((out / "metrics.json").read_text())
    assert saved["steps"] == 600 and saved["steps_per_s"] > 0 and saved["wall_time_s"] > 0
    from viva_lerobot.precision import resolve

    assert saved["precision"] == resolve(mixed_precision, "cpu").label  # under VIVA_AUTO_PRECISION too
    assert saved["cpu"] and model.card_info["precision"] == saved["precision"]  # the value's card records it
    assert [r["step"] for r in _log(out)] == list(range(50, 601, 50))
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == ["000000300", "000000600", "last"]
    assert (out / "checkpoints" / "last").resolve().name == "000000600"


# The training run that the resume test kills: the same run, killed with SIGKILL right after
# step KILL_AT (after the checkpoint at 100, before the one at 200).
KILL_AT = 130
_KILLED_RUN = f"""
import os, signal, sys
sys.path.insert(0, {str(Path(__file__).parent)!r})
import test_icvf_trainer as t
from viva_lerobot.icvf import trainer
real_update, calls = trainer.polyak_update, [0]
def update_then_maybe_die(*args):
    real_update(*args)
    calls[0] += 1
    if calls[0] == {KILL_AT} + 1:  # during step KILL_AT + 1, after step KILL_AT was logged
        os.kill(os.getpid(), signal.SIGKILL)
trainer.polyak_update = update_then_maybe_die
trainer.train(t.chain_config(sys.argv[1], steps=200, log_freq=10, save_freq=100), t.chain_index())
"""


def test_killed_run_resumes_to_the_same_step_count_and_loss_curve(tmp_path):
    out = tmp_path / "killed"
    proc = subprocess.run([sys.executable, "-c", _KILLED_RUN, str(out)], stdout=subprocess.DEVNULL,
                          stderr=subprocess.PIPE, text=True, timeout=120, check=False)
    assert proc.returncode == -signal.SIGKILL, proc.stderr[-2000:]
    assert not (out / "final").exists()
    assert (out / "checkpoints" / "last").resolve().name == "000000100"
    before_kill = _log(out)
    assert before_kill[-1]["step"] == KILL_AT

    metrics = train(chain_config(out, steps=200, log_freq=10, save_freq=100, resume=True), chain_index())
    assert metrics["steps"] == 200 and metrics["start_step"] == 100
    resumed = _log(out)
    assert [r["step"] for r in resumed] == list(range(10, 201, 10))  # continues, no gap, no repeat

    # The resumed run redoes steps 101..130 exactly as the killed run did them ...
    for r_before, r_after in zip(before_kill[10:], resumed[10:13]):
        assert r_before["step"] == r_after["step"]
        assert r_after["loss"] == pytest.approx(r_before["loss"], rel=1e-4)
    # ... and its whole curve is the one of a run that was never interrupted.
    reference_dir = tmp_path / "reference"
    train(chain_config(reference_dir, steps=200, log_freq=10, save_freq=100), chain_index())
    reference = _log(reference_dir)
    np.testing.assert_allclose([r["loss"] for r in resumed], [r["loss"] for r in reference], rtol=1e-4)
    torch.testing.assert_close(ICVFValue.from_pretrained(out / "final").value(torch.eye(CHAIN_LEN), torch.eye(CHAIN_LEN)),
                               ICVFValue.from_pretrained(reference_dir / "final").value(torch.eye(CHAIN_LEN), torch.eye(CHAIN_LEN)),
                               rtol=1e-4, atol=1e-5)


def test_non_finite_loss_stops_with_the_step_and_keeps_the_last_checkpoint(tmp_path):
    out = tmp_path / "diverged"
    # A learning rate of 1e30 makes the first update blow the value up: the loss of step 2 is inf.
    cfg = chain_config(out, steps=50, save_freq=1, log_freq=1, optimizer=OptimizerConfig(lr=1e30, batch_size=64))
    with pytest.raises(NonFiniteLossError, match=r"non-finite loss \(\w+\) at step 2\b.*checkpoints/000000001") as err:
        train(cfg, chain_index())
    assert err.value.step == 2
    assert (out / "checkpoints" / "last").resolve().name == "000000001"
    assert not (out / "final").exists() and not (out / "metrics.json").exists()


def test_cli_reports_a_missing_dataset_root_and_exits_non_zero(tmp_path, capsys):
    missing = tmp_path / "no_such_dataset"
    with pytest.raises(SystemExit) as exit_info:
        main([f"--dataset.root={missing}", f"--output_dir={tmp_path / 'out'}", "--tracker=none"])
    assert exit_info.value.code != 0
    assert str(missing) in capsys.readouterr().err


def test_refuses_to_overwrite_a_run_or_resume_nothing(tmp_path):
    out = tmp_path / "run"
    train(chain_config(out, steps=20, save_freq=10, log_freq=10), chain_index())
    with pytest.raises(VivaError, match="resume"):
        train(chain_config(out, steps=20), chain_index())
    with pytest.raises(VivaError, match="does not exist"):
        train(chain_config(tmp_path / "empty", resume=True), chain_index())


def test_init_from_fine_tunes_and_reset_heads_keeps_only_the_encoder(tmp_path):
    pre = tmp_path / "pre"
    cfg = chain_config(pre, steps=20, log_freq=10, save_freq=20,
                       model=MonolithicConfig(hidden_dims=[32], encoder=MLPEncoderConfig(hidden_dims=[8])))
    train(cfg, chain_index())
    pretrained = ICVFValue.from_pretrained(pre / "final").state_dict()

    frozen = OptimizerConfig(lr=0.0, batch_size=64)  # lr 0: the fine-tuned weights are what it started from
    train(chain_config(tmp_path / "ft", steps=1, optimizer=frozen, value=PretrainedValueConfig(str(pre / "final"))), chain_index())
    kept = ICVFValue.from_pretrained(tmp_path / "ft" / "final").state_dict()
    assert all(torch.equal(kept[k], pretrained[k]) for k in pretrained)

    train(chain_config(tmp_path / "reset", steps=1, optimizer=frozen, value=PretrainedValueConfig(str(pre / "final")),
                       reset_heads=True), chain_index())
    reset = ICVFValue.from_pretrained(tmp_path / "reset" / "final").state_dict()
    assert all(torch.equal(reset[k], pretrained[k]) for k in pretrained if k.startswith("encoder."))
    assert not torch.equal(reset["heads.mlp.linears.0.weight"], pretrained["heads.mlp.linears.0.weight"])


def test_batch_stream_is_a_function_of_the_step_with_any_number_of_workers():
    index = chain_index(episodes=20)
    sampler = ICVFSampler(index.dones, ICVFConfig())
    stream = BatchStream(index, sampler, OBS_STATE, batch_size=32, seed=3, start_step=5)
    with_workers = iter(make_loader(stream, num_workers=2, pin_memory=False))
    for step in range(6, 10):
        batch = next(with_workers)
        assert batch["step"] == step
        expected = stream.batch_at(step)
        torch.testing.assert_close(batch["frames"], expected["frames"])
        torch.testing.assert_close(batch["reward_intent"], expected["reward_intent"])
    assert batch["frames"].shape == (4 * 32, CHAIN_LEN)  # [s; s'; s+; z]


def test_random_crop_is_an_edge_padded_window_per_image():
    rng = np.random.default_rng(0)
    images = rng.integers(0, 256, size=(64, 8, 8, 3), dtype=np.uint8)
    cropped = random_crop(images, padding=2, rng=np.random.default_rng(1))
    assert cropped.shape == images.shape and cropped.dtype == np.uint8
    padded = np.pad(images, ((0, 0), (2, 2), (2, 2), (0, 0)), mode="edge")
    offsets = []
    for b in range(len(images)):
        match = [(dy, dx) for dy in range(5) for dx in range(5)
                 if np.array_equal(cropped[b], padded[b, dy:dy + 8, dx:dx + 8])]
        assert match, f"image {b} is not a window of its padded input"
        offsets.append(match[0])
    assert len(set(offsets)) > 10  # independent offsets per image
    np.testing.assert_array_equal(random_crop(images, 0, rng), images)


def test_image_training_runs_with_crop_augmentation(tmp_path):
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, size=(60, 16, 16, 3), dtype=np.uint8)
    dones = np.arange(60) % 20 == 19
    index = ArrayIndex({OBS_IMAGE: frames}, dones, name="tiny-video")
    from viva_lerobot.icvf.config import D4PGEncoderConfig

    cfg = chain_config(tmp_path / "img", steps=4, log_freq=2, save_freq=4, crop_padding=2,
                       model=MonolithicConfig(encoder=D4PGEncoderConfig(channels=[8, 8]), hidden_dims=[16]),
                       optimizer=OptimizerConfig(lr=1e-3, batch_size=8))
    metrics = train(cfg, index)
    assert metrics["obs_key"] == OBS_IMAGE and np.isfinite(metrics["final_loss"])
    model = ICVFValue.from_pretrained(tmp_path / "img" / "final")
    assert model.value(frames[:5], frames[5]).shape == (5,)
