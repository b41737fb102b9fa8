"""Training a value on LeRobot datasets this toolkit did not write (docs/training.md, "Your own robot data").

The datasets are written by lerobot itself (`LeRobotDataset.create / add_frame / save_episode /
finalize`, tests/conftest.py `write_foreign_dataset`): two cameras (`front` as video, `wrist`
as PNG images), a state, with or without actions, no `meta/viva.json`. Each walk-through step
runs the real `viva-train` command.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from conftest import TINY_IMAGE_VALUE, write_foreign_dataset
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from viva_lerobot.data.index import EpisodeIndex
from viva_lerobot.errors import VivaError
from viva_lerobot.icvf.model import ICVFValue
from viva_lerobot.scripts.train import main as train_main

FRONT, WRIST = "observation.images.front", "observation.images.wrist"
TINY_IMAGE = TINY_IMAGE_VALUE
TINY_STATE = ["--model.type=monolithic", "--model.hidden_dims=[32,32]", "--steps=4", "--log_freq=2", "--save_freq=4", "--eval.every=0",
              "--tracker=none", "--num_workers=0", "--torch_threads=1", "--mixed_precision='no'",
              "--optimizer.batch_size=16"]


@pytest.fixture(scope="module")
def no_actions(tmp_path_factory):
    """A second foreign dataset, action-free (as a video dataset is), same cameras and state."""
    return write_foreign_dataset(tmp_path_factory.mktemp("foreign_b") / "so100_watch", "someone/so100_watch",
                                 episodes=2, length=12, actions=False, seed=1)


def test_each_camera_trains_a_value_and_matches_lerobots_frames(foreign_dataset, tmp_path):
    lerobot_ds = LeRobotDataset("someone/so100_slide", root=foreign_dataset)
    for key in (FRONT, WRIST):  # video-stored and image-stored cameras
        out = tmp_path / key.rsplit(".", 1)[1]
        metrics = train_main_metrics([f"--dataset.root={foreign_dataset}", f"--dataset.obs_key={key}",
                                      f"--dataset.cache_dir={tmp_path / 'cache'}", f"--output_dir={out}", *TINY_IMAGE],
                                     out)
        assert metrics["obs_key"] == key and metrics["steps"] == 4
        value = ICVFValue.from_pretrained(out / "final")
        assert value.config.obs_key == key and list(value.config.obs_shape) == [48, 64, 3]
        # The frames the trainer read are lerobot's own decode of that camera.
        index = EpisodeIndex([foreign_dataset], keys=[key], cache_dir=tmp_path / "cache")
        for i in (0, 17, index.num_frames - 1):
            theirs = (lerobot_ds[i][key] * 255).round().to(torch.uint8).permute(1, 2, 0).numpy()
            np.testing.assert_array_equal(index.get(key, np.array([i]))[0], theirs)
    # Two cameras and a state: without --dataset.obs_key the state is chosen.
    out = tmp_path / "state"
    assert train_main_metrics([f"--dataset.root={foreign_dataset}", f"--output_dir={out}", *TINY_STATE],
                              out)["obs_key"] == "observation.state"


def test_mixed_datasets_with_and_without_actions_and_weights(foreign_dataset, no_actions, tmp_path):
    # The index keeps what both datasets have: both cameras and the state, not the actions.
    index = EpisodeIndex([foreign_dataset, no_actions], cache_dir=tmp_path / "cache")
    assert sorted(index.keys) == sorted([FRONT, WRIST, "observation.state"])
    assert index.num_frames == 3 * 16 + 2 * 12 and index.num_episodes == 5
    with pytest.raises(VivaError, match="so100_watch: dataset has no feature"):
        EpisodeIndex([foreign_dataset, no_actions], keys=["action"], cache_dir=tmp_path / "cache")
    out = tmp_path / "mixed"
    train_main_metrics([f"--dataset.root=[{foreign_dataset},{no_actions}]", "--dataset.weights=[0.7,0.3]",
                        f"--dataset.obs_key={FRONT}", f"--dataset.cache_dir={tmp_path / 'cache'}",
                        f"--output_dir={out}", *TINY_IMAGE], out)
    card = json.loads((out / "final" / "value_card.json").read_text())
    assert [(d["root"], d["frames"], d["weight"]) for d in card["datasets"]] == [
        (str(foreign_dataset), 48, 0.7), (str(no_actions), 24, 0.3)]
    assert all(d["converter"] is None for d in card["datasets"])  # not written by viva-convert
    assert "not viva-convert" in (out / "final" / "README.md").read_text()


def test_hub_repo_id_reads_lerobots_local_copy_and_fails_clearly_offline(foreign_dataset, tmp_path, monkeypatch,
                                                                          capsys):
    import shutil

    import lerobot.utils.constants as C

    home = tmp_path / "lerobot_home"
    shutil.copytree(foreign_dataset, home / "someone" / "so100_slide")
    monkeypatch.setattr(C, "HF_LEROBOT_HOME", home)
    out = tmp_path / "hub"
    metrics = train_main_metrics(["--dataset.repo_id=someone/so100_slide", f"--output_dir={out}", *TINY_STATE], out)
    assert metrics["obs_key"] == "observation.state"
    card = json.loads((out / "final" / "value_card.json").read_text())
    assert card["datasets"][0]["repo_id"] == "someone/so100_slide"
    # Not there and the hub unreachable (HF_HUB_OFFLINE=1): one line naming the dataset, exit 2.
    with pytest.raises(SystemExit) as exit_info:
        train_main(["--dataset.repo_id=someone/not_downloaded", f"--output_dir={tmp_path / 'x'}", *TINY_STATE])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("viva-train: error: dataset 'someone/not_downloaded' is not in") and "--dataset.root" in err


def train_main_metrics(args: list[str], out) -> dict:
    train_main(args)
    return json.loads((out / "metrics.json").read_text())
