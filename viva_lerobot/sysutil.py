"""Process-level helpers for long training loops."""

from __future__ import annotations

import ctypes
import ctypes.util
import sys
from functools import lru_cache


@lru_cache(maxsize=1)
def _libc():
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        libc.malloc_trim  # glibc only
        return libc
    except (OSError, AttributeError):
        return None


def release_free_memory() -> bool:
    """Give the heap's free pages back to the OS (glibc `malloc_trim`); False where unavailable.

    An RL update allocates and frees MB-sized activation tensors; glibc then raises its mmap
    threshold and serves them from the heap, which fragments. Measured here (SAC-RLPD, 10 critics,
    UTD 2, bf16 hidden layers, one thread): the process grew ~4 MB per update, 12 GB after 2500 env
    steps, then swapped. Trimming every 20 updates keeps it at ~1 GB for 8% of the update rate
    (13.8 against 15.0 updates/s); a fixed mmap threshold (MALLOC_MMAP_THRESHOLD_) costs 11-45%.
    """
    libc = _libc()
    return bool(libc is not None and libc.malloc_trim(0) is not None)


def cpu_defaults() -> None:
    """The toolkit's OpenMP default, set when a command starts (viva_lerobot/scripts/__init__.py, before torch,
    whose OpenMP runtime reads it once, at load): idle OpenMP threads sleep at a barrier instead of spinning
    (OMP_WAIT_POLICY=PASSIVE), unless the user chose otherwise. A spinning thread pool beside another busy
    process waits on cores that process holds: a 2-thread step ran at 0.17 of its speed beside one other
    2-thread torch process, 0.66 with passive waiting (benchmarks/contention.py; docs/benchmarks.md, "Sharing
    the cores").
    `VIVA_CPU_DEFAULTS=0` leaves the environment as it is."""
    import os

    if os.environ.get("VIVA_CPU_DEFAULTS", "1") == "0" or "torch" in sys.modules:
        return
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


def busy_cores(seconds: float = 0.1) -> float:
    """Cores kept busy by all processes of the machine over `seconds` (from /proc/stat; 0 where unknown)."""
    import time

    def sample():
        with open("/proc/stat") as f:
            v = [int(x) for x in f.readline().split()[1:]]
        idle = v[3] + (v[4] if len(v) > 4 else 0)
        return sum(v[:8]) - idle, sum(v[:8])

    try:
        b0, t0 = sample()
        time.sleep(seconds)
        b1, t1 = sample()
    except (OSError, ValueError, IndexError):
        return 0.0
    import os

    return (b1 - b0) / max(t1 - t0, 1) * (os.cpu_count() or 1)
