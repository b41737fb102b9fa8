"""An image value's crop and resize (`--model.crop`, `--model.resize`): LeRobot's crop_dataset_roi convention, kept
in the value, so every consumer gives it the camera's own frames and they are seen the same way."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import torch
import torchvision.transforms.v2.functional as TF
from conftest import FOREIGN_CAMERA, FOREIGN_SIZE, TINY_IMAGE_VALUE

from viva_lerobot.data.index import EpisodeIndex
from viva_lerobot.errors import VivaError
from viva_lerobot.icvf.config import D4PGEncoderConfig, MonolithicConfig
from viva_lerobot.icvf.encoders import ImageTransform
from viva_lerobot.icvf.model import ICVFValue

CROP, RESIZE = [4, 8, 40, 48], [32, 32]  # top, left, height, width of the 48x64 camera; then 32x32


def test_the_transform_is_lerobots_crop_then_resize():
    """The same numbers as crop_dataset_roi's own steps on LeRobot's float [0, 1] (3, H, W) frames: torchvision's
    crop and resize, clamped; ours returns them as uint8, so they agree to the 1/255 rounding."""
    frames = torch.randint(0, 256, (5, *FOREIGN_SIZE, 3), generator=torch.Generator().manual_seed(0), dtype=torch.uint8)
    ours = ImageTransform([*FOREIGN_SIZE, 3], CROP, RESIZE)(frames)
    assert ours.shape == (5, *RESIZE, 3) and ours.dtype == torch.uint8
    lerobot = TF.resize(TF.crop(frames.permute(0, 3, 1, 2).float() / 255, *CROP), RESIZE).clamp(0, 1)
    assert (ours.permute(0, 3, 1, 2).float() / 255 - lerobot).abs().max() <= 0.5 / 255 + 1e-6
    crop_only = ImageTransform([*FOREIGN_SIZE, 3], CROP, None)(frames)
    assert torch.equal(crop_only, frames[:, 4:44, 8:56])  # a crop alone moves no pixel value
    assert torch.equal(ImageTransform([*FOREIGN_SIZE, 3], None, None)(frames), frames)
    with pytest.raises(ValueError, match="reaches outside"):
        ImageTransform([*FOREIGN_SIZE, 3], [10, 10, 48, 10], None)


def test_a_value_with_a_crop_and_resize_reads_the_cameras_frames_everywhere(foreign_dataset, tmp_path):
    """viva-train on the camera's 48x64 frames with --model.crop / --model.resize: the value keeps the camera's
    shape as its input and the transform in config.json; its V of the camera's frames is V of the transformed
    frames through the same encoder, in viva-progress too."""
    from viva_lerobot.scripts import progress as P
    from viva_lerobot.scripts.train import main

    out = tmp_path / "run"
    main([*TINY_IMAGE_VALUE, f"--dataset.root={foreign_dataset}", f"--dataset.obs_key={FOREIGN_CAMERA}",
          f"--dataset.cache_dir={tmp_path / 'cache'}", f"--output_dir={out}", f"--model.crop={CROP}",
          f"--model.resize={RESIZE}"])
    value = ICVFValue.from_pretrained(out / "final").eval()
    assert value.config.obs_shape == [*FOREIGN_SIZE, 3] and value.config.crop == CROP and value.config.resize == RESIZE
    index = EpisodeIndex([foreign_dataset], keys=[FOREIGN_CAMERA], progress=False)
    frames = torch.from_numpy(np.ascontiguousarray(index.get(FOREIGN_CAMERA, np.arange(index.num_frames))))
    goal = frames[-1:]
    v = value.value(frames, goal).numpy()
    # by hand: the transform, then the encoder and heads of a copy of the value that has no transform
    plain = ICVFValue(MonolithicConfig(**{**value.config.__dict__, "obs_shape": [*RESIZE, 3], "crop": None,
                                          "resize": None}))
    plain.load_state_dict(value.state_dict())
    t = ImageTransform([*FOREIGN_SIZE, 3], CROP, RESIZE)
    np.testing.assert_allclose(plain.eval().value(t(frames), t(goal)).numpy(), v, rtol=1e-5, atol=1e-5)
    # viva-progress reads the camera's frames and hands them to the value as they are
    p = tmp_path / "p.parquet"
    P.main([f"--value.path={out}", f"--dataset.root={foreign_dataset}", f"--goal.dataset.root={foreign_dataset}",
            f"--goal.episode={index.num_episodes - 1}", f"--output_path={p}"])
    prog = pd.read_parquet(p)["progress_sparse"].to_numpy()
    np.testing.assert_allclose(prog, (v - v.min()) / (v.max() - v.min()), atol=1e-4)


def test_transform_settings_are_checked():
    with pytest.raises(VivaError, match="for image values"):
        ICVFValue(MonolithicConfig(obs_shape=[4], obs_key="observation.state", resize=[8, 8]))
    with pytest.raises(VivaError, match=r"\[top, left, height, width\]"):
        ICVFValue(MonolithicConfig(encoder=D4PGEncoderConfig(), obs_shape=[48, 64, 3],
                                   obs_key=FOREIGN_CAMERA, crop=[0, 0, 10]))
