"""DrQ-RLPD's pixel pieces (RLPD's pixel variant, Ball et al. 2023): the random-shift augmentation, the
conv trunk the critic owns, and the latent heads of the critic and the actor.

- Encoder (D4PG style): convs of (32, 64, 128, 256) features, 3x3, stride 2, VALID padding, ReLU;
  uint8 / 255 once. Then per network a head: flatten -> Linear(50) -> LayerNorm -> tanh.
- The critic's loss trains the trunk and the critic's head; the actor reads the trunk's features
  with the gradient stopped and trains only its own head. The target critic keeps its own
  Polyak-averaged trunk and head.
- Augmentation: 4-pixel edge padding and a random crop back to the size, an independent shift per
  sample, separate draws for observations and next observations.

Images stay uint8 until the trunk (the replay buffer stores uint8), channels last (B, H, W, 3).

One frame, no frame stack: a labelled departure from RLPD's own pixel code, whose env wrapper
(`rlpd/wrappers/pixels.py`, `wrap_pixels(num_stack=3)`) stacks the last 3 frames on the channel axis for
its V-D4RL / DMC tasks. The ViVa paper's table for COG and Franka Kitchen lists no frame stack, and
the value V(s, g) reads one frame, so the agent here reads one frame too (the same observation key as the
prior data, which stores single frames). A stack of 3 would triple the replay's image memory and the
trunk's first-layer input.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import nn

LAYER_NORM_EPS = 1e-6  # flax's default, as in the reference code


@dataclass
class PixelConfig:
    """The paper's COG / Franka settings (the ViVa paper's table)."""

    channels: list[int] = field(default_factory=lambda: [32, 64, 128, 256])
    kernel_size: int = 3
    stride: int = 2
    latent_dim: int = 50
    shift_pad: int = 4  # random-shift augmentation: pixels of edge padding (0: off)


def random_shift(images: torch.Tensor, pad: int, generator: torch.Generator | None = None) -> torch.Tensor:
    """Pad by `pad` pixels (edge replication) and crop back at an independent random offset per image.

    images: uint8 (B, H, W, C). Edge padding followed by a crop at offset (dy, dx) is the same as
    reading row clamp(y + dy - pad) and column clamp(x + dx - pad) of the original, so this is one
    gather on the uint8 batch (no padded copy, no float conversion, no per-image loop): an
    `index_select` of whole pixels by their flat index, 4.5x faster than the same read written as
    advanced indexing `images[b, rows, cols]` (23 against 106 ms for 256 images of 48x48, one thread)."""
    if pad <= 0:
        return images
    b, h, w, _ = images.shape
    dev = images.device
    dy = torch.randint(0, 2 * pad + 1, (b, 1), generator=generator, device=generator.device if generator else dev)
    dx = torch.randint(0, 2 * pad + 1, (b, 1), generator=generator, device=generator.device if generator else dev)
    rows = (dy.to(dev) - pad + torch.arange(h, device=dev)).clamp_(0, h - 1)  # (B, H)
    cols = (dx.to(dev) - pad + torch.arange(w, device=dev)).clamp_(0, w - 1)  # (B, W)
    flat = torch.arange(b, device=dev)[:, None, None] * (h * w) + rows[:, :, None] * w + cols[:, None, :]
    c = images.shape[-1]
    return images.reshape(b * h * w, c).index_select(0, flat.reshape(-1)).reshape(b, h, w, c)


class ConvTrunk(nn.Module):
    """uint8 (B, H, W, 3) -> flat conv features (B, D): D4PG convs with VALID padding and ReLU."""

    def __init__(self, image_shape: tuple[int, int, int], cfg: PixelConfig):
        super().__init__()
        h, w, c = image_shape
        layers: list[nn.Module] = []
        for out in cfg.channels:
            layers += [nn.Conv2d(c, out, cfg.kernel_size, cfg.stride, padding=0), nn.ReLU()]
            c = out
            h, w = (h - cfg.kernel_size) // cfg.stride + 1, (w - cfg.kernel_size) // cfg.stride + 1
            if h < 1 or w < 1:
                raise ValueError(f"images of {image_shape} are too small for {len(cfg.channels)} stride-"
                                 f"{cfg.stride} convs")
        self.net = nn.Sequential(*layers)
        self.out_dim = c * h * w
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.xavier_uniform_(m.weight)  # the reference's default init
                nn.init.zeros_(m.bias)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        if images.dtype != torch.uint8:
            raise TypeError(f"the conv trunk takes uint8 images (it scales them itself), got {images.dtype}")
        x = images.permute(0, 3, 1, 2).float().div_(255.0).contiguous(memory_format=torch.channels_last)
        return self.net(x).flatten(1)


class LatentHead(nn.Module):
    """Conv features -> Linear(latent) -> LayerNorm -> tanh (one per network: critic, actor, target)."""

    def __init__(self, in_dim: int, latent_dim: int):
        super().__init__()
        self.linear = nn.Linear(in_dim, latent_dim)
        self.norm = nn.LayerNorm(latent_dim, eps=LAYER_NORM_EPS)
        nn.init.xavier_uniform_(self.linear.weight)
        nn.init.zeros_(self.linear.bias)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.norm(self.linear(features)))


class PixelEncoders(nn.Module):
    """The critic's trunk and head, and the actor's head (the actor has no trunk of its own)."""

    def __init__(self, image_shape: tuple[int, int, int], cfg: PixelConfig):
        super().__init__()
        self.trunk = ConvTrunk(image_shape, cfg)
        self.critic_head = LatentHead(self.trunk.out_dim, cfg.latent_dim)
        self.actor_head = LatentHead(self.trunk.out_dim, cfg.latent_dim)
