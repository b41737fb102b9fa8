"""The value trainer's image augmentation: a random crop with edge padding (`--crop_padding`)."""

from __future__ import annotations

import numpy as np


def random_crop(images: np.ndarray, padding: int, rng: np.random.Generator) -> np.ndarray:
    """Random crop with edge padding, an independent offset per image: (B, H, W, C) -> same shape."""
    b, h, w, _ = images.shape
    padded = np.pad(images, ((0, 0), (padding, padding), (padding, padding), (0, 0)), mode="edge")
    dy, dx = rng.integers(0, 2 * padding + 1, size=(2, b))
    rows = dy[:, None] + np.arange(h)  # (B, H)
    cols = dx[:, None] + np.arange(w)  # (B, W)
    return padded[np.arange(b)[:, None, None], rows[:, :, None], cols[:, None, :]]
