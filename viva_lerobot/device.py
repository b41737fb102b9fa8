"""The device a command uses when `--device` is not given: the GPU when there is one, as LeRobot's
commands choose (lerobot.utils.device_utils.auto_select_torch_device): cuda, else mps, else cpu.

`--device=cpu` (or `cuda:1`, ...) still picks one; a run's config records the device it used.
"""

from __future__ import annotations


def default_device() -> str:
    """cuda when torch sees a CUDA GPU, else mps (Apple silicon), else cpu."""
    import torch

    if torch.cuda.is_available():
        return "cuda"
    mps = getattr(torch.backends, "mps", None)
    if mps is not None and mps.is_available():
        return "mps"
    return "cpu"


def resolve_device(device: str | None) -> str:
    """`device` as given, or the default one for None, "" and "auto"."""
    return default_device() if device in (None, "", "auto") else str(device)
