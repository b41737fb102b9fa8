"""Processes started side by side get their share of the cores (benchmarks/contention.py shows why:
two torch processes that each use all cores spin-wait on each other's)."""

from __future__ import annotations

import logging
import subprocess
import sys
from pathlib import Path

import pytest

from viva_lerobot.distributed import available_cores, thread_share
from viva_lerobot.errors import VivaError
from viva_lerobot.rl.sweep import SweepConfig, plan_processes, run_command

ROOT = Path(__file__).resolve().parents[1]


def test_thread_share_divides_the_cores():
    assert thread_share(2, cores=2) == 1
    assert thread_share(1, cores=2) == 2
    assert thread_share(3, cores=8) == 2
    assert thread_share(4, cores=2) == 1  # never 0
    assert thread_share(1) == available_cores()


def test_sweep_runs_fit_the_cores(caplog):
    recipe = Path("recipes/rl_pointmaze_corrupt.yaml")
    assert plan_processes(SweepConfig(recipe=recipe), num_runs=12, cores=2) == (2, 1)  # defaults: 1 thread a run
    assert plan_processes(SweepConfig(recipe=recipe, threads_per_run=2), num_runs=12, cores=4) == (2, 2)
    assert plan_processes(SweepConfig(recipe=recipe, threads_per_run=0), num_runs=12, cores=4) == (4, 1)
    assert plan_processes(SweepConfig(recipe=recipe, parallel=2, threads_per_run=0), num_runs=12, cores=8) == (2, 4)
    # fewer runs than cores: each run gets the cores the others leave
    assert plan_processes(SweepConfig(recipe=recipe, threads_per_run=0), num_runs=2, cores=8) == (2, 4)
    with caplog.at_level(logging.WARNING, logger="viva_lerobot.rl.sweep"):
        assert plan_processes(SweepConfig(recipe=recipe, parallel=2, threads_per_run=2), num_runs=4, cores=2) == (2, 2)
    assert "spin-wait" in caplog.text
    with pytest.raises(VivaError, match="threads_per_run"):
        plan_processes(SweepConfig(recipe=recipe, threads_per_run=-1), num_runs=2, cores=2)
    cmd = run_command(SweepConfig(recipe=recipe, threads_per_run=0), "rlpd", 0, threads=3)
    assert "--torch_threads=3" in cmd


def test_converter_workers_start_with_their_share():
    """The dataset writer's worker initialiser (every converter's worker processes run it) sets torch's
    and OpenCV's pools to the share it is given, in a fresh process as a worker is."""
    code = ("from viva_lerobot.data.writer import _init_worker; _init_worker(1); import os, torch, cv2; "
            "print(torch.get_num_threads(), cv2.getNumThreads(), os.environ['OMP_NUM_THREADS'])")
    env = {"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin", "OMP_NUM_THREADS": "4"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True, cwd=ROOT)
    assert out.stdout.split() == ["1", "1", "1"]
