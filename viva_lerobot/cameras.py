"""A value over several cameras: their frames side by side, read one way everywhere.

`--dataset.obs_key='[observation.images.front, observation.images.wrist]'` trains a value that reads both cameras:
its observation key is the cameras' keys joined by `+` (`join`), and its observation is the cameras' uint8
frames placed side by side, left to right in the order given, top-aligned, each camera's own size (the shorter
ones padded with zeros below: `side_by_side`). The value splits them apart again (`split_frames`) and gives each
camera an encoder of its own, their latents concatenated, as the method's multi-camera encoders are
(icvf/model.py). Every reader of a dataset or a LeRobot batch assembles the same array from the cameras' own keys
(`read`): the data index (viva-train, viva-progress, viva-relabel), the reward model `viva_icvf` and the
`viva_reward` step, so the report card and LeRobot's RL see what training saw.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import torch

from viva_lerobot.errors import VivaError
from viva_lerobot.features import is_image_key

SEP = "+"


def join(keys: Sequence[str]) -> str:
    """One observation key for several cameras (a single key stays itself)."""
    keys = list(keys)
    if not keys:
        raise VivaError("--dataset.obs_key: give at least one key")
    if len(set(keys)) != len(keys):
        raise VivaError(f"--dataset.obs_key names a camera twice: {keys}")
    if len(keys) > 1:
        bad = [k for k in keys if not is_image_key(k) or SEP in k]
        if bad:
            raise VivaError(f"--dataset.obs_key: several keys must all be cameras (observation.image or "
                            f"observation.images.<name>); not {bad}")
    return SEP.join(keys)


def split(key: str) -> list[str]:
    """The cameras' keys of an observation key (one key: itself)."""
    return key.split(SEP) if SEP in key else [key]


def is_composite(key: str | None) -> bool:
    return key is not None and SEP in key


def layout(shapes: Sequence[Sequence[int]]) -> tuple[list[int], list[int]]:
    """(the side-by-side frame's shape (H, sum W, 3), each camera's x offset) of cameras with `shapes` (H, W, 3)."""
    shapes = [list(s) for s in shapes]
    if not shapes or any(len(s) != 3 or s[2] != 3 for s in shapes):
        raise VivaError(f"cameras must be (H, W, 3) frames, got {shapes}")
    offsets = list(np.cumsum([0] + [s[1] for s in shapes[:-1]]))
    return [max(s[0] for s in shapes), sum(s[1] for s in shapes), 3], [int(o) for o in offsets]


def side_by_side(frames: Sequence):
    """The cameras' frames (..., H_i, W_i, 3), numpy or torch, as one (..., max H, sum W, 3) array (zero padding)."""
    frames = list(frames)
    if len(frames) == 1:
        return frames[0]
    height = max(f.shape[-3] for f in frames)
    if isinstance(frames[0], torch.Tensor):
        padded = [f if f.shape[-3] == height else torch.nn.functional.pad(f, (0, 0, 0, 0, 0, height - f.shape[-3]))
                  for f in frames]
        return torch.cat(padded, dim=-2)
    padded = [f if f.shape[-3] == height else
              np.pad(f, [(0, 0)] * (f.ndim - 3) + [(0, height - f.shape[-3]), (0, 0), (0, 0)]) for f in frames]
    return np.concatenate(padded, axis=-2)


def split_frames(frames, shapes: Sequence[Sequence[int]]) -> list:
    """The side-by-side frames (..., H, W, 3) cut back into each camera's (..., H_i, W_i, 3)."""
    _, offsets = layout(shapes)
    return [frames[..., : s[0], o: o + s[1], :] for s, o in zip(shapes, offsets)]


def has(mapping: Mapping, key: str) -> bool:
    return all(k in mapping for k in split(key))


def read(mapping: Mapping, key: str):
    """mapping[key], or for several cameras their frames side by side (each already uint8 (..., H, W, 3))."""
    if not is_composite(key):
        return mapping[key]
    missing = [k for k in split(key) if k not in mapping]
    if missing:
        raise KeyError(missing[0])
    return side_by_side([mapping[k] for k in split(key)])
