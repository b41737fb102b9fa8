"""Observation encoders e(.): one encoder, shared by s, s+ and z (as in `icvf_release`; not ensembled).

State encoders see the normalised state; image encoders take uint8 images, (B, H, W, 3) as the
frame cache stores them or (B, 3, H, W), and scale them to [0, 1] exactly once, here
(`to_float_image`): a float input is refused, so an already scaled image cannot be divided twice.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from viva_lerobot.icvf.config import (
    D4PGEncoderConfig,
    EncoderConfig,
    FourierEncoderConfig,
    IdentityEncoderConfig,
    ImpalaEncoderConfig,
    MLPEncoderConfig,
    ResNetV2EncoderConfig,
)

LAYER_NORM_EPS = 1e-6  # flax's LayerNorm default, as in the reference code
# Exact (erf) GELU. flax's nn.gelu, which the reference uses, defaults to the tanh approximation;
# the two differ by < 1e-3 and torch's tanh variant is about 4x slower on CPU.
GELU_APPROXIMATE = "none"


def to_float_image(images: torch.Tensor) -> torch.Tensor:
    """uint8 (B, H, W, 3) or (B, 3, H, W) -> float32 (B, 3, H, W) in [0, 1]."""
    if images.dtype != torch.uint8:
        raise TypeError(
            f"image encoders take uint8 images (they scale to [0, 1] themselves), got {images.dtype}"
        )
    if images.dim() != 4:
        raise ValueError(f"expected a batch of images (B, H, W, 3) or (B, 3, H, W), got shape {tuple(images.shape)}")
    if images.shape[1] != 3:
        if images.shape[-1] != 3:
            raise ValueError(f"images must have 3 channels first or last, got shape {tuple(images.shape)}")
        images = images.permute(0, 3, 1, 2)
    return images.float().div_(255.0)


class ImageTransform(nn.Module):
    """uint8 (B, H, W, 3) -> uint8 (B, h, w, 3): crop [top, left, height, width], then resize to [h, w], as LeRobot's
    crop_dataset_roi does it (torchvision's crop and bilinear antialiased resize on [0, 1] floats, clamped), then
    back to uint8 so the encoders scale their input once as ever. Identity when neither is given."""

    def __init__(self, obs_shape: list[int], crop: list[int] | None, resize: list[int] | None):
        super().__init__()
        h, w = int(obs_shape[0]), int(obs_shape[1])
        if crop is not None:
            top, left, ch, cw = (int(v) for v in crop)
            if top + ch > h or left + cw > w:
                raise ValueError(f"crop {list(crop)} (top, left, height, width) reaches outside the {h}x{w} frame")
        self.crop = None if crop is None else [int(v) for v in crop]
        self.resize = None if resize is None else [int(v) for v in resize]
        out_h, out_w = self.resize or (self.crop[2:] if self.crop else [h, w])
        self.out_shape = [out_h, out_w, int(obs_shape[2])]

    @property
    def active(self) -> bool:
        return self.crop is not None or self.resize is not None

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        if not self.active:
            return images
        import torchvision.transforms.v2.functional as TF

        x = images.permute(0, 3, 1, 2).float().div_(255.0)
        if self.crop is not None:
            x = TF.crop(x, *self.crop)
        if self.resize is not None:
            x = TF.resize(x, self.resize, antialias=True)
        return x.clamp_(0.0, 1.0).mul_(255.0).round_().to(torch.uint8).permute(0, 2, 3, 1).contiguous()


def xavier_linear(in_dim: int, out_dim: int) -> nn.Linear:
    """nn.Linear with the reference's init: variance scaling, fan_avg, uniform (= Xavier uniform)."""
    layer = nn.Linear(in_dim, out_dim)
    nn.init.xavier_uniform_(layer.weight)
    nn.init.zeros_(layer.bias)
    return layer


def layer_norm_mlp(in_dim: int, dims: list[int], layer_norm: bool = True, activate_final: bool = True) -> nn.Sequential:
    """The reference's LayerNormMLP: Dense -> GELU -> LayerNorm (the last layer only if activate_final)."""
    layers: list[nn.Module] = []
    for i, (d_in, d_out) in enumerate(zip([in_dim, *dims[:-1]], dims)):
        layers.append(xavier_linear(d_in, d_out))
        if i + 1 < len(dims) or activate_final:
            layers.append(nn.GELU(approximate=GELU_APPROXIMATE))
            if layer_norm:
                layers.append(nn.LayerNorm(d_out, eps=LAYER_NORM_EPS))
    return nn.Sequential(*layers)


class Encoder(nn.Module):
    out_dim: int


class IdentityEncoder(Encoder):
    def __init__(self, obs_shape: list[int]):
        super().__init__()
        self.out_dim = math.prod(obs_shape)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return obs.flatten(1)


class FourierEncoder(Encoder):
    def __init__(self, cfg: FourierEncoderConfig, obs_shape: list[int]):
        super().__init__()
        d = math.prod(obs_shape)
        self.dims = d if cfg.dims is None else cfg.dims
        if not 0 < self.dims <= d:
            raise ValueError(f"fourier encoder: dims {cfg.dims} must be in 1..{d} (the state size)")
        g = torch.Generator().manual_seed(cfg.seed)
        self.register_buffer("freqs", torch.randn(self.dims, cfg.num_features, generator=g) * cfg.scale)
        self.out_dim = d + 2 * cfg.num_features

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        x = obs.flatten(1)
        # float32 even under bf16 autocast: phases reach ~100 rad, where bf16 is off by ~0.5 rad
        with torch.autocast(device_type=x.device.type, enabled=False):
            proj = (2 * math.pi) * (x[:, :self.dims].float() @ self.freqs)
        return torch.cat([x, torch.sin(proj).to(x.dtype), torch.cos(proj).to(x.dtype)], dim=1)


class MLPEncoder(Encoder):
    def __init__(self, cfg: MLPEncoderConfig, obs_shape: list[int]):
        super().__init__()
        self.net = layer_norm_mlp(math.prod(obs_shape), cfg.hidden_dims, cfg.layer_norm, activate_final=True)
        self.out_dim = cfg.hidden_dims[-1]

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs.flatten(1))


class ImageEncoder(Encoder):
    """Scales uint8 input once, runs `self.net`; `out_dim` is measured on a dummy image."""

    net: nn.Module

    def _set_out_dim(self, obs_shape: list[int]) -> None:
        if len(obs_shape) != 3 or 3 not in (obs_shape[0], obs_shape[-1]):
            raise ValueError(f"image encoders need an (H, W, 3) observation shape, got {obs_shape}")
        with torch.no_grad():
            self.out_dim = self.net(to_float_image(torch.zeros(1, *obs_shape, dtype=torch.uint8))).shape[-1]

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.net(to_float_image(images))


# --- IMPALA -----------------------------------------------------------------------------------


class _ImpalaResidual(nn.Module):
    def __init__(self, channels: int):
        super().__init__()
        self.conv1 = nn.Conv2d(channels, channels, 3, padding=1)
        self.conv2 = nn.Conv2d(channels, channels, 3, padding=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.conv2(F.relu(self.conv1(F.relu(x))))


class ImpalaEncoder(ImageEncoder):
    def __init__(self, cfg: ImpalaEncoderConfig, obs_shape: list[int]):
        super().__init__()
        layers: list[nn.Module] = []
        in_ch = 3
        for ch in cfg.channels:  # 16 / 32 / 32
            layers += [nn.Conv2d(in_ch, ch, 3, padding=1), nn.MaxPool2d(3, stride=2, padding=1)]
            layers += [_ImpalaResidual(ch) for _ in range(cfg.num_blocks)]  # 2 residual blocks each
            in_ch = ch
        layers += [nn.ReLU(), nn.Flatten()]
        self.net = nn.Sequential(*layers)
        self._set_out_dim(obs_shape)


# --- ResNet-v2 (BiT) --------------------------------------------------------------------------


class StdConv2d(nn.Conv2d):
    """Weight-standardised convolution (BiT): each filter has zero mean and unit variance."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        w = self.weight
        mean = w.mean(dim=(1, 2, 3), keepdim=True)
        var = w.var(dim=(1, 2, 3), keepdim=True, unbiased=False)
        w = (w - mean) / torch.sqrt(var + 1e-10)
        return F.conv2d(x, w, self.bias, self.stride, self.padding, self.dilation, self.groups)


class _BottleneckV2(nn.Module):
    """Pre-activation bottleneck: GN-ReLU-conv1x1, GN-ReLU-conv3x3(stride), GN-ReLU-conv1x1 (x4)."""

    def __init__(self, in_ch: int, mid_ch: int, stride: int, groups: int):
        super().__init__()
        out_ch = 4 * mid_ch
        self.norm1 = nn.GroupNorm(groups, in_ch)
        self.conv1 = StdConv2d(in_ch, mid_ch, 1, bias=False)
        self.norm2 = nn.GroupNorm(groups, mid_ch)
        self.conv2 = StdConv2d(mid_ch, mid_ch, 3, stride=stride, padding=1, bias=False)
        self.norm3 = nn.GroupNorm(groups, mid_ch)
        self.conv3 = StdConv2d(mid_ch, out_ch, 1, bias=False)
        needs_projection = stride != 1 or in_ch != out_ch
        self.proj = StdConv2d(in_ch, out_ch, 1, stride=stride, bias=False) if needs_projection else None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        pre = F.relu(self.norm1(x))
        shortcut = self.proj(pre) if self.proj is not None else x
        y = self.conv1(pre)
        y = self.conv2(F.relu(self.norm2(y)))
        y = self.conv3(F.relu(self.norm3(y)))
        return y + shortcut


class ResNetV2Encoder(ImageEncoder):
    def __init__(self, cfg: ResNetV2EncoderConfig, obs_shape: list[int]):
        super().__init__()
        w, g = cfg.width, cfg.num_groups
        layers: list[nn.Module] = [
            StdConv2d(3, w, 7, stride=2, padding=3, bias=False),
            nn.MaxPool2d(3, stride=2, padding=1),
        ]
        in_ch = w
        for i, size in enumerate(cfg.stage_sizes):  # [2, 2, 2, 2] bottlenecks: 26 layers
            mid = w * 2**i
            for j in range(size):
                stride = 2 if (j == 0 and i > 0) else 1
                layers.append(_BottleneckV2(in_ch, mid, stride, g))
                in_ch = 4 * mid
        layers += [nn.GroupNorm(g, in_ch), nn.ReLU(), nn.AdaptiveAvgPool2d(1), nn.Flatten()]  # global average pool
        self.net = nn.Sequential(*layers)
        self._set_out_dim(obs_shape)


# --- D4PG-style small CNN ---------------------------------------------------------------------


class D4PGEncoder(ImageEncoder):
    def __init__(self, cfg: D4PGEncoderConfig, obs_shape: list[int]):
        super().__init__()
        layers: list[nn.Module] = []
        in_ch = 3
        for ch in cfg.channels:  # 32, 64, 128, 256; kernel 3, stride 2, valid padding
            layers += [nn.Conv2d(in_ch, ch, cfg.kernel_size, stride=cfg.stride), nn.ReLU()]
            in_ch = ch
        layers.append(nn.Flatten())
        conv = nn.Sequential(*layers)
        with torch.no_grad():
            flat = conv(torch.zeros(1, 3, *self._hw(obs_shape))).shape[-1]
        self.net = nn.Sequential(
            conv, xavier_linear(flat, cfg.latent_dim), nn.LayerNorm(cfg.latent_dim, eps=LAYER_NORM_EPS), nn.Tanh()
        )
        self._set_out_dim(obs_shape)

    @staticmethod
    def _hw(obs_shape: list[int]) -> tuple[int, int]:
        return (obs_shape[1], obs_shape[2]) if obs_shape[0] == 3 else (obs_shape[0], obs_shape[1])


class CameraEncoders(Encoder):
    """A value over several cameras (viva_lerobot/cameras.py): the side-by-side frame cut back into each camera's,
    each through its own crop / resize and its own encoder (the same architecture, its own weights), the latents
    concatenated in camera order."""

    def __init__(self, cfg: EncoderConfig, camera_shapes: list[list[int]], transforms: list[tuple]):
        super().__init__()
        self.camera_shapes = [list(s) for s in camera_shapes]
        self.transforms = nn.ModuleList(ImageTransform(s, c, r) for s, (c, r) in zip(self.camera_shapes, transforms))
        self.encoders = nn.ModuleList(make_encoder(cfg, t.out_shape) for t in self.transforms)
        self.out_dim = sum(e.out_dim for e in self.encoders)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        from viva_lerobot import cameras

        parts = cameras.split_frames(images, self.camera_shapes)
        return torch.cat([enc(t(p.contiguous())) for p, t, enc in zip(parts, self.transforms, self.encoders)], dim=-1)


def make_encoder(cfg: EncoderConfig, obs_shape: list[int]) -> Encoder:
    if isinstance(cfg, IdentityEncoderConfig):
        return IdentityEncoder(obs_shape)
    if isinstance(cfg, MLPEncoderConfig):
        return MLPEncoder(cfg, obs_shape)
    if isinstance(cfg, FourierEncoderConfig):
        return FourierEncoder(cfg, obs_shape)
    if isinstance(cfg, ImpalaEncoderConfig):
        return ImpalaEncoder(cfg, obs_shape)
    if isinstance(cfg, ResNetV2EncoderConfig):
        return ResNetV2Encoder(cfg, obs_shape)
    if isinstance(cfg, D4PGEncoderConfig):
        return D4PGEncoder(cfg, obs_shape)
    raise ValueError(f"unknown encoder config {type(cfg).__name__}")
