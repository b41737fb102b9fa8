"""A value over several cameras (`--dataset.obs_key='[front, wrist]'`, viva_lerobot/cameras.py): the frames side by
side, one encoder per camera with its own crop and resize, latents concatenated; the data index, viva-progress and
the report card (LeRobot's batches through the reward model) all read it the same way."""

from __future__ import annotations

import json
import logging

import numpy as np
import pandas as pd
import pytest
import torch
from conftest import FOREIGN_SIZE, TINY_IMAGE_VALUE

from viva_lerobot import cameras
from viva_lerobot.data.index import EpisodeIndex
from viva_lerobot.errors import VivaError
from viva_lerobot.icvf.encoders import CameraEncoders
from viva_lerobot.icvf.model import ICVFValue

FRONT, WRIST = "observation.images.front", "observation.images.wrist"


def test_side_by_side_and_back():
    rng = np.random.default_rng(0)
    a = rng.integers(0, 256, (2, 5, 7, 3), dtype=np.uint8)
    b = rng.integers(0, 256, (2, 3, 4, 3), dtype=np.uint8)
    both = cameras.side_by_side([a, b])
    assert both.shape == (2, 5, 11, 3) and (both[:, 3:, 7:] == 0).all()  # the shorter camera padded below
    back = cameras.split_frames(both, [[5, 7, 3], [3, 4, 3]])
    assert np.array_equal(back[0], a) and np.array_equal(back[1], b)
    t = cameras.side_by_side([torch.from_numpy(a), torch.from_numpy(b)])
    assert torch.equal(t, torch.from_numpy(both))
    assert cameras.join([FRONT, WRIST]) == f"{FRONT}+{WRIST}" and cameras.split(FRONT) == [FRONT]
    with pytest.raises(VivaError, match="must all be cameras"):
        cameras.join([FRONT, "observation.state"])
    with pytest.raises(VivaError, match="twice"):
        cameras.join([FRONT, FRONT])


def test_a_two_camera_value_trains_and_reads_the_same_frames_everywhere(foreign_dataset, tmp_path):
    from viva_lerobot.scripts import progress as P
    from viva_lerobot.scripts import report_card as RC
    from viva_lerobot.scripts.train import main

    out = tmp_path / "run"
    main([*TINY_IMAGE_VALUE, f"--dataset.root={foreign_dataset}", f"--dataset.obs_key=[{FRONT},{WRIST}]",
          f"--dataset.cache_dir={tmp_path / 'cache'}", f"--output_dir={out}",
          "--model.crop=[0,0,48,48,4,8,40,48]", "--model.resize=[32,32]"])
    value = ICVFValue.from_pretrained(out / "final").eval()
    key = f"{FRONT}+{WRIST}"
    h, w = FOREIGN_SIZE
    assert value.config.obs_key == key and value.config.obs_shape == [h, 2 * w, 3]
    assert value.config.camera_shapes == [[h, w, 3], [h, w, 3]]
    enc = value.encoder
    assert isinstance(enc, CameraEncoders) and len(enc.encoders) == 2
    assert enc.transforms[0].crop == [0, 0, 48, 48] and enc.transforms[1].crop == [4, 8, 40, 48]
    w0 = next(enc.encoders[0].parameters())
    assert not torch.equal(w0, next(enc.encoders[1].parameters()))  # each camera its own encoder, trained apart
    index = EpisodeIndex([foreign_dataset], keys=[key], progress=False)
    frames = index.get(key, np.arange(index.num_frames))
    front, wrist = index.get(FRONT, np.arange(index.num_frames)), index.get(WRIST, np.arange(index.num_frames))
    assert np.array_equal(frames, np.concatenate([front, wrist], axis=2))
    with torch.no_grad():  # the latent is each camera's encoder on its own transformed frame, concatenated
        e = value.embed(torch.from_numpy(frames[:4]))
        by_hand = torch.cat([enc.encoders[i](enc.transforms[i](torch.from_numpy(f[:4]))) for i, f in
                             enumerate((front, wrist))], dim=-1)
    torch.testing.assert_close(e, by_hand)
    goal = frames[-1:]
    v = value.value(torch.from_numpy(frames), torch.from_numpy(goal)).numpy()
    # viva-progress: the same V, through the data index
    p = tmp_path / "p.parquet"
    P.main([f"--value={out}", f"--dataset.root={foreign_dataset}", f"--goal.dataset.root={foreign_dataset}",
            f"--goal.episode={index.num_episodes - 1}", f"--output_path={p}", "--normalise=dataset"])
    prog = pd.read_parquet(p)["progress_sparse"].to_numpy()
    np.testing.assert_allclose(prog, (v - v.min()) / (v.max() - v.min()), atol=1e-4)
    # the report card: LeRobot's float (3, H, W) batches of both cameras through viva_icvf's pre-processor
    RC.main([f"--value.path={out}", f"--goal.dataset.root={foreign_dataset}", f"--goal.episode={index.num_episodes - 1}",
             f"--dataset.root={foreign_dataset}", "--success_episodes=[1]", f"--output_dir={tmp_path / 'card'}"])
    from viva_lerobot.rewards.configuration_viva_icvf import VivaICVFConfig
    from viva_lerobot.rewards.modeling_viva_icvf import resolve_goal
    with pytest.raises(VivaError, match="one picture but the value reads 2 cameras"):
        resolve_goal(VivaICVFConfig(goal_image=str(tmp_path / "goal.png")), value, key)
    card = json.loads((tmp_path / "card" / "report_card.json").read_text())
    for e_, (s, t) in enumerate(zip(index.ep_start, index.ep_end)):
        np.testing.assert_allclose(card["episodes"][str(e_)]["scores"], v[s:t], rtol=1e-4, atol=1e-4)


def test_a_state_value_of_a_dataset_with_cameras_says_so(foreign_dataset, tmp_path, caplog):
    from viva_lerobot.icvf.data import resolve_obs_key

    index = EpisodeIndex([foreign_dataset], progress=False)
    with caplog.at_level(logging.WARNING):
        assert resolve_obs_key(index, None) == "observation.state"
    assert FRONT in caplog.text and WRIST in caplog.text and "--dataset.obs_key=<camera>" in caplog.text
    with pytest.raises(VivaError, match="has no feature 'observation.images.top'"):
        resolve_obs_key(index, [FRONT, "observation.images.top"])
