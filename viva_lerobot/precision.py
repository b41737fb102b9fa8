"""Numeric precision chosen by the hardware: the one place that decides bf16 or float32.

bfloat16 is fast only where the hardware has bf16 arithmetic: a CPU with AMX (`amx_bf16`) or
AVX-512 BF16 (`avx512_bf16`), or a CUDA GPU of compute capability 8.0 or newer. Elsewhere torch
emulates it, and it is far slower than float32 (an AVX2-only AMD EPYC: a bf16 matmul 65x slower,
a bf16 ICVF recipe at 0.42 steps/s against 26.4 in float32).
So every command takes `auto` by default, which picks bf16 only on such hardware, and says
what it chose and why in one log line.

The environment variable `VIVA_AUTO_PRECISION` (`bf16` or `no`) forces what `auto` decides, on any hardware,
for every part that reads `auto` (an explicit setting is still obeyed): the test suite runs its
precision-sensitive tests both ways on whatever CPU it has (`make test`), and a user can reproduce a run made
on another CPU. bf16 forced where the hardware lacks it is emulated, and slow.

Values a user may give (`--mixed_precision=` for the value trainer, `--agent.precision=` for the
RL agent): `auto`, `no` (float32; `false`, `fp32`, `float32` mean the same), `bf16`, `fp16`
(GPU only).
"""

from __future__ import annotations

import functools
import logging
from dataclasses import dataclass
from pathlib import Path

from viva_lerobot.errors import VivaError

log = logging.getLogger(__name__)

PRECISIONS = ("auto", "no", "bf16", "fp16")
AUTO_ENV = "VIVA_AUTO_PRECISION"  # forces auto's choice: bf16 | no
PRECISION_HELP = "auto (bf16 only where the hardware has it) | no (float32) | bf16 | fp16 (GPU)"
CPU_BF16_FLAGS = ("amx_bf16", "avx512_bf16")
_ALIASES = {
    "auto": "auto",
    "no": "no", "false": "no", "none": "no", "fp32": "no", "float32": "no", "off": "no",
    "bf16": "bf16", "bfloat16": "bf16",
    "fp16": "fp16", "float16": "fp16", "half": "fp16",
}


def normalize(value, field: str = "mixed_precision") -> str:
    """A user's precision setting as one of PRECISIONS. YAML and draccus turn `no` and `false` into
    the boolean False; both mean float32."""
    if value is False or value is None:
        return "no"
    if value is True:
        raise VivaError(f"{field}=true is ambiguous: use one of {PRECISION_HELP}")
    key = str(value).strip().lower()
    if key not in _ALIASES:
        raise VivaError(f"{field} must be one of {PRECISION_HELP}; got {value!r}")
    return _ALIASES[key]


@functools.lru_cache(maxsize=1)
def cpu_info() -> tuple[str, frozenset[str]]:
    """(model name, flags) of this machine's CPU, from /proc/cpuinfo ('' and {} where there is none)."""
    name, flags = "", frozenset()
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return _cpu_name_fallback(), flags
    for line in text.splitlines():
        key, _, val = line.partition(":")
        key = key.strip()
        if key == "model name" and not name:
            name = val.strip()
        elif key in ("flags", "Features") and not flags:  # x86 / arm
            flags = frozenset(val.split())
    return name or _cpu_name_fallback(), flags


def _cpu_name_fallback() -> str:
    import platform

    return platform.processor() or platform.machine()


def cpu_has_fast_bf16() -> tuple[bool, str]:
    """Whether this CPU has bf16 arithmetic, and the evidence (the flag, or torch's own check)."""
    name, flags = cpu_info()
    present = [f for f in CPU_BF16_FLAGS if f in flags]
    if present:
        return True, f"the CPU ({name}) has {present[0]}"
    try:  # torch's own dispatch check (covers machines without /proc/cpuinfo)
        import torch.cpu

        if torch.cpu._is_amx_tile_supported() or torch.cpu._is_avx512_bf16_supported():
            return True, f"torch reports AMX / AVX512-BF16 on the CPU ({name})"
    except (AttributeError, RuntimeError):
        pass
    return False, f"the CPU ({name or 'unknown'}) has neither {' nor '.join(CPU_BF16_FLAGS)}"


@dataclass(frozen=True)
class Precision:
    name: str  # "no" (float32), "bf16" or "fp16": what accelerate's mixed_precision takes
    reason: str

    @property
    def is_bf16(self) -> bool:
        return self.name == "bf16"

    @property
    def label(self) -> str:
        return "float32" if self.name == "no" else self.name

    def describe(self) -> str:
        return f"precision: {self.label} ({self.reason})"


def resolve(requested, device="cpu", field: str = "mixed_precision") -> Precision:
    """The precision to run in on `device` for a user's setting (`auto` decides by the hardware)."""
    import torch

    requested = normalize(requested, field)
    dev = torch.device(device)
    if requested == "auto" and (forced := forced_auto()) is not None:
        return Precision(forced, f"auto: forced to {'float32' if forced == 'no' else forced} by {AUTO_ENV}")
    if dev.type == "cuda":
        fast, why = _cuda_bf16(dev)
    elif dev.type == "cpu":
        fast, why = cpu_has_fast_bf16()
    else:
        fast, why = False, f"bf16 is not used on {dev.type} by default"
    if requested == "auto":
        if fast:
            return Precision("bf16", f"auto: {why}")
        return Precision("no", f"auto: {why}, so bf16 would be emulated and far slower than float32")
    if requested == "fp16" and dev.type == "cpu":
        raise VivaError(f"{field}=fp16 needs a GPU; on the CPU use auto, no or bf16")
    if requested == "bf16" and not fast:
        log.warning("%s=bf16 as asked, but %s: expect it to run many times slower than float32 (%s=auto "
                    "picks float32 here)", field, why, field)
        return Precision("bf16", f"asked for; {why}")
    return Precision(requested, "asked for")


def forced_auto() -> str | None:
    """What VIVA_AUTO_PRECISION forces `auto` to ("bf16" or "no"), None when it is unset or empty."""
    import os

    raw = os.environ.get(AUTO_ENV, "").strip()
    if not raw:
        return None
    try:
        value = normalize(raw, AUTO_ENV)
    except VivaError:
        value = None
    if value not in ("bf16", "no"):
        raise VivaError(f"{AUTO_ENV}={raw!r}: it forces what precision auto picks, so it must be bf16 or no (float32)")
    return value


def _cuda_bf16(dev) -> tuple[bool, str]:
    import torch

    if not torch.cuda.is_available():
        return False, "no CUDA device is available"
    name = torch.cuda.get_device_name(dev)
    major, minor = torch.cuda.get_device_capability(dev)
    # Native bf16 tensor-core math from Ampere (8.0) on; torch.cuda.is_bf16_supported() may also
    # count emulation, which is what `auto` must avoid.
    if major >= 8:
        return True, f"the GPU ({name}, compute capability {major}.{minor}) has bf16"
    return False, f"the GPU ({name}, compute capability {major}.{minor}) has no native bf16"


def log_choice(p: Precision, who: str) -> None:
    log.info("%s %s", who, p.describe())
