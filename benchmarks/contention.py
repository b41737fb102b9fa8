"""ICVF state steps per second alone and beside a competing busy torch process; prints ONE JSON line.

Two torch processes that each start a thread pool of all cores spin-wait on each other's cores,
and a step that takes 40 ms alone can take seconds. Every place the toolkit runs processes side by
side gives each its share instead (`viva_lerobot.distributed.thread_share`: the trainer's local
processes, viva-sweep's runs, converter worker processes). This benchmark measures what the
share buys, each case in fresh processes (OMP_NUM_THREADS and torch's threads set at start):

- idle: the measured process alone, with all cores (measured first and last; the mean is the base);
- alone_share: alone, with its share (cores // 2): what one process may get at best beside another;
- shared: beside a competitor, both with their share (cores // 2 threads each);
- naive: beside a competitor, both with all cores (what torch does by default);
- naive_passive: as naive, with OMP_WAIT_POLICY=PASSIVE in both (idle OpenMP threads sleep rather
  than spin): whether the spin-waiting is what collapses.

The step is the value trainer's own `update_step` of the maze recipe (recipes/icvf_antmaze.yaml:
monolithic, 2 heads of [512, 512, 512], batch 256, a 29-D state) on a fixed batch; the competitor
runs the same step in a loop (a second trainer on the machine). The `*_ratio` figures are steps/s
divided by `alone_steps_per_s`, the best of the cases without a competitor (idle, idle again,
alone_share): on an idle machine that is the idle figure; on a machine that other work already
loads, a process of all cores spin-waits against that work too and its idle figure collapses, so
the best alone rate is the fair base. The aim is shared_ratio >= 0.4.

    python benchmarks/contention.py                  # about 2 minutes on 2 cores
    python benchmarks/contention.py --seconds 5 --cases idle,shared,naive

The machine may be shared with other work: the line carries the load average before and after
each case.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# The user's own OpenMP wait policy, read before anything imports viva_lerobot (whose import sets its default in
# this process's environment): the plain cases' processes must not inherit the toolkit's default.
USER_WAIT_POLICY = os.environ.get("OMP_WAIT_POLICY")
CASES = ("idle", "alone_share", "shared", "naive", "naive_passive", "toolkit_alone", "outside_torch_default",
         "outside_toolkit", "outside_toolkit_share")
ALONE = ("idle", "alone_share")  # the cases without a competitor
PASSIVE = {"OMP_WAIT_POLICY": "PASSIVE"}  # OpenMP threads sleep at a barrier instead of spinning
OUTSIDE = {"OMP_WAIT_POLICY": None, "OMP_NUM_THREADS": None}  # a process with none of the toolkit's settings
TOOLKIT = {"CONTENTION_TOOLKIT": "1", "OMP_WAIT_POLICY": None, "OMP_NUM_THREADS": None}  # the toolkit's own defaults
TOOLKIT_SHARE = {"OMP_WAIT_POLICY": "PASSIVE"}  # the toolkit's wait policy with half the cores


def make_step():
    """The ICVF update of the maze recipe on one fixed batch, as a no-argument callable."""
    import draccus
    import numpy as np
    import torch
    from accelerate import Accelerator

    from viva_lerobot.features import OBS_STATE
    from viva_lerobot.icvf.batches import BatchStream, batch_to_device
    from viva_lerobot.icvf.config import TrainConfig
    from viva_lerobot.icvf.data import ArrayIndex
    from viva_lerobot.icvf.model import ICVFValue
    from viva_lerobot.icvf.sampler import ICVFSampler
    from viva_lerobot.icvf.trainer import make_optimizer, update_step

    cfg = draccus.parse(TrainConfig, config_path=ROOT / "recipes" / "icvf_antmaze.yaml",
                        args=["--output_dir=unused", "--mixed_precision=no", "--tracker=none"])
    frames = 20_000
    obs = np.random.default_rng(0).standard_normal((frames, 29), dtype=np.float32)
    index = ArrayIndex({OBS_STATE: obs}, np.arange(frames) % 1000 == 999, name="synthetic-antmaze")
    torch.manual_seed(0)
    model = ICVFValue(dataclasses.replace(cfg.model, obs_key=OBS_STATE, obs_shape=[29]))
    target = copy.deepcopy(model).requires_grad_(False)
    accelerator = Accelerator(mixed_precision="no", cpu=True)
    optimizer = make_optimizer(model, cfg)
    model, optimizer = accelerator.prepare(model, optimizer)
    stream = BatchStream(index, ICVFSampler(index.dones, cfg.icvf), OBS_STATE, cfg.optimizer.batch_size, seed=0)
    batch = batch_to_device(stream.batch_at(0), accelerator.device)
    return lambda: update_step(accelerator, model, target, optimizer, batch, cfg)


def worker(role: str, threads: int, seconds: float, warmup: int) -> None:
    if os.environ.pop("CONTENTION_TOOLKIT", None):
        # A toolkit command as a user starts it: the commands' package is imported before torch, so its defaults
        # (viva_lerobot.sysutil.cpu_defaults: the OpenMP wait policy) apply.
        import viva_lerobot.scripts  # noqa: F401  (before torch: OpenMP reads its wait policy once)

        import torch

        threads = torch.get_num_threads()
    else:
        import torch

        torch.set_num_threads(threads)
    step = make_step()
    for _ in range(warmup):
        step()
    if role == "busy":
        print("ready", flush=True)
        while True:
            step()
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        step()
        n += 1
    elapsed = time.perf_counter() - start
    print(json.dumps({"steps_per_s": n / elapsed, "steps": n, "threads": torch.get_num_threads()}), flush=True)


def spawn(role: str, threads: int, seconds: float, warmup: int, extra_env: dict) -> subprocess.Popen:
    env = dict(os.environ, OMP_NUM_THREADS=str(threads), PYTHONPATH=str(ROOT))
    env.pop("OMP_WAIT_POLICY", None)
    if USER_WAIT_POLICY is not None:
        env["OMP_WAIT_POLICY"] = USER_WAIT_POLICY
    env.update({k: v for k, v in extra_env.items() if v is not None})
    for k, v in extra_env.items():
        if v is None:  # unset (a process with none of our settings)
            env.pop(k, None)
    cmd = [sys.executable, __file__, f"--role={role}", f"--threads={threads}", f"--seconds={seconds}",
           f"--warmup={warmup}"]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, env=env, cwd=ROOT)


def measure(threads: int, competitor_threads: int | None, extra_env: dict, seconds: float, warmup: int,
            competitor_env: dict | None = None) -> dict:
    busy = None
    load_before = round(os.getloadavg()[0], 2)
    try:
        if competitor_threads is not None:
            busy = spawn("busy", competitor_threads, seconds, warmup, extra_env if competitor_env is None else competitor_env)
            if busy.stdout.readline().strip() != "ready":
                raise RuntimeError("the competing process did not start")
        proc = spawn("measure", threads, seconds, warmup, extra_env)
        out, _ = proc.communicate(timeout=600)
        if proc.returncode != 0:
            raise RuntimeError(f"the measured process failed (exit {proc.returncode})")
        result = json.loads(out.strip().splitlines()[-1])
    finally:
        if busy is not None:
            busy.send_signal(signal.SIGTERM)
            busy.wait(timeout=60)
    return {"steps_per_s": round(result["steps_per_s"], 2), "steps": result["steps"], "threads": threads,
            "competitor_threads": competitor_threads, **({"env": extra_env} if extra_env else {}),
            "load_avg_1min_before": load_before,
            "load_avg_1min_after": round(os.getloadavg()[0], 2)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--role", choices=["main", "measure", "busy"], default="main", help=argparse.SUPPRESS)
    parser.add_argument("--threads", type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument("--seconds", type=float, default=10.0, help="measuring time per case")
    parser.add_argument("--warmup", type=int, default=5, help="steps before timing (each process)")
    parser.add_argument("--cases", default=",".join(CASES), help=f"comma-separated, of {', '.join(CASES)}")
    args = parser.parse_args()
    if args.role != "main":
        worker(args.role, args.threads, args.seconds, args.warmup)
        return

    import perf
    from viva_lerobot.distributed import available_cores, thread_share

    cores, share = available_cores(), thread_share(2)
    cases = [c.strip() for c in args.cases.split(",") if c.strip()]
    unknown = set(cases) - set(CASES)
    if unknown:
        parser.error(f"unknown cases {sorted(unknown)}; choose from {', '.join(CASES)}")
    plan = {"idle": (cores, None, {}), "alone_share": (share, None, {}), "shared": (share, share, {}),
            "naive": (cores, cores, {}), "naive_passive": (cores, cores, PASSIVE),
            # A toolkit command with its own defaults, alone and beside an outside torch process (all cores, torch's
            # and OpenMP's defaults, none of ours); and, for comparison, a plain torch process beside the same one.
            "toolkit_alone": (cores, None, TOOLKIT),
            "outside_torch_default": (cores, cores, OUTSIDE, OUTSIDE),
            "outside_toolkit": (cores, cores, TOOLKIT, OUTSIDE),
            "outside_toolkit_share": (share, cores, TOOLKIT_SHARE, OUTSIDE)}
    result: dict = {"cores": cores, "share_threads": share, **perf.cpu_report()}
    result.pop("torch_threads")  # the orchestrator's own, not the measured processes'
    runs: dict[str, dict] = {}
    order = cases + (["idle"] if "idle" in cases else [])  # idle first and last: the load may change
    for i, case in enumerate(order):
        threads, competitor, env, *competitor_env = plan[case]
        figures = measure(threads, competitor, env, args.seconds, args.warmup, *competitor_env)
        if case.startswith("outside") or case == "toolkit_alone":
            figures["threads"] = "toolkit default" if env is TOOLKIT else threads
        print(f"  {case}: {figures['steps_per_s']} steps/s", file=sys.stderr, flush=True)
        runs[case if case not in runs else f"{case}_again"] = figures
    alone = {name: r["steps_per_s"] for name, r in runs.items() if name.removesuffix("_again") in ALONE}
    if "toolkit_alone" in runs and "idle" in runs:  # the toolkit's defaults must not cost an idle machine
        idle = (runs["idle"]["steps_per_s"] + runs["idle_again"]["steps_per_s"]) / 2
        result["toolkit_alone_vs_idle"] = round(runs["toolkit_alone"]["steps_per_s"] / idle, 3)
    if alone:
        base = max(alone.values())
        result["alone_steps_per_s"] = base
        result["alone_best_of"] = max(alone, key=alone.get)
        if "idle" in runs:
            result["idle_steps_per_s"] = round((runs["idle"]["steps_per_s"] + runs["idle_again"]["steps_per_s"]) / 2, 2)
        for case in ("alone_share", "shared", "naive", "naive_passive", "toolkit_alone", "outside_torch_default",
                     "outside_toolkit", "outside_toolkit_share"):
            if case in runs:
                result[f"{case}_steps_per_s"] = runs[case]["steps_per_s"]
                result[f"{case}_ratio"] = round(runs[case]["steps_per_s"] / base, 3)
        if "shared" in runs:
            result["target_shared_ratio"] = 0.4
            result["target_met"] = result["shared_ratio"] >= 0.4
    result["runs"] = runs
    result["config"] = {"recipe": "recipes/icvf_antmaze.yaml", "batch_size": 256, "hidden_dims": [512, 512, 512],
                        "num_heads": 2, "state_dim": 29, "seconds": args.seconds, "warmup": args.warmup}
    print(json.dumps(result))


if __name__ == "__main__":
    main()
