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
