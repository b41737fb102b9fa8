"""Launch checks for multi-process training: the process count the launcher started must be the one
accelerate sees, or every process trains alone into the same output folder.

How to launch several processes (docs/training.md, "Training on several processes"):
- GPUs: `accelerate launch --multi_gpu --num_processes=N -m viva_lerobot.scripts.train ...`
- CPU (gloo): `ACCELERATE_USE_CPU=true accelerate launch --multi_gpu --num_processes=N -m viva_lerobot.scripts.train ...`

Two launches that look right and are not (measured with accelerate 1.16):
- `--multi_gpu --num_processes=2` on a machine without GPUs and without ACCELERATE_USE_CPU: torchrun
  starts 2 processes (WORLD_SIZE=2), but accelerate finds no GPU backend and gives each a world of 1,
  so both train as rank 0 into one folder (every log line twice, checkpoints racing).
- `--cpu --num_processes=2`: accelerate's simple launcher starts ONE process (it only sets
  MASTER_ADDR / MASTER_PORT), which then trains alone.
"""

from __future__ import annotations

import os

from viva_lerobot.errors import VivaError

CPU_LAUNCH = ("ACCELERATE_USE_CPU=true accelerate launch --multi_gpu --num_processes={n} "
              "-m viva_lerobot.scripts.train ...")


def launcher_world_size() -> int | None:
    """The number of processes the launcher started (torchrun / accelerate's WORLD_SIZE), None if not launched."""
    value = os.environ.get("WORLD_SIZE")
    return int(value) if value and value.isdigit() else None


def check_launch(state) -> None:
    """Stop with a message that says how to launch when the launcher and accelerate disagree.

    `state`: accelerate's PartialState (num_processes, process_index, device)."""
    world = launcher_world_size()
    if world is not None and world > 1 and state.num_processes != world:
        raise VivaError(
            f"the launcher started {world} processes (WORLD_SIZE={world}) but accelerate runs this one as a "
            f"world of {state.num_processes} on {state.device.type}: each process would train alone into the "
            "same output folder. On a machine without GPUs launch with: " + CPU_LAUNCH.format(n=world))
    if (world is None and state.num_processes == 1 and "ACCELERATE_MIXED_PRECISION" in os.environ
            and os.environ.get("MASTER_PORT")):
        raise VivaError(
            "accelerate launch was asked for several processes without --multi_gpu, so its simple launcher "
            "started only this one (it sets MASTER_PORT, not WORLD_SIZE). For several CPU processes launch "
            "with: " + CPU_LAUNCH.format(n="N") + " (or unset MASTER_PORT for a single process)")


def available_cores() -> int:
    """The cores this process may run on (its CPU affinity, which a container or `taskset` narrows),
    not the machine's count."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def thread_share(processes: int, cores: int | None = None) -> int:
    """Threads for each of `processes` processes running at once: the cores divided among them, at
    least 1. The one formula for every place that runs processes side by side (the trainer's local
    processes, viva-sweep's runs, converter workers): two torch processes that each use all cores
    spin-wait on each other's cores and can run many times slower (benchmarks/contention.py)."""
    return max(1, (available_cores() if cores is None else cores) // max(1, processes))


def limit_threads(n: int) -> None:
    """Give this process `n` threads in the pools that torch and OpenCV start (a worker's share)."""
    os.environ["OMP_NUM_THREADS"] = str(n)  # read by pools not started yet (libraries imported later)
    import torch

    torch.set_num_threads(n)
    try:
        import cv2

        cv2.setNumThreads(n)
    except ImportError:  # OpenCV is only needed by the video converters
        pass


def threads_per_process(state, requested: int | None) -> int | None:
    """Intra-op threads for this process: the request, or on CPU with several local processes the
    cores divided among them (two processes of all cores each spin-wait into a 100x slowdown)."""
    if requested:
        return requested
    if state.device.type != "cpu":
        return None
    local = int(os.environ.get("LOCAL_WORLD_SIZE", "0") or 0) or (state.num_processes if state.num_processes > 1 else 0)
    if local <= 1:
        return None
    return thread_share(local)
