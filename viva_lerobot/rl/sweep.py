"""`viva-sweep`: several methods x seeds of one RL recipe, in parallel processes, then the table.

Writes `results/<recipe>/table.md` and `table.csv` (one row per method: the task's metric halfway
and at the end, mean and sample standard deviation (ddof=1) over seeds, and the env steps until
success first reaches 0.8, the mean over seeds that reached it, empty when none did), `runs.json`
(every seed's figures) and `curves.png` (the mean with a band of one std over seeds). The metric is
the task's (`EnvConfig.metric`): success rate for mazes, return for COG and Franka Kitchen. Runs
already finished (their metrics.json exists) are reused.

A method name is a `viva-rl --method`, or a variant defined in `variants` with its own arguments,
e.g. `viva_novideo: [--method=viva, --value.path=outputs/icvf/cog_scratch/final]`.
"""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path

from viva_lerobot.errors import VivaError
from viva_lerobot.files import read_json_object, read_jsonl
from viva_lerobot.recipe_files import recipe_path
from viva_lerobot.rl.sweep_tables import (
    inputs_note,
    metric_of,
    plot_curves,
    precision_note,
    seeding_note,
    summarize,
    write_ladder,
    write_table,
)

log = logging.getLogger(__name__)


@dataclass
class SweepConfig:
    recipe: Path = Path("recipes/rl_pointmaze_corrupt.yaml")
    methods: list[str] = field(default_factory=lambda: ["viva", "rlpd", "sac", "jsrl"])
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    results_dir: Path = Path("results")
    runs_dir: Path = Path("outputs/sweeps")
    # Runs at once; 0: as many as the cores this process may use hold at threads_per_run each (at most
    # the number of runs).
    parallel: int = 0
    overrides: list[str] = field(default_factory=list)  # extra viva-rl arguments, e.g. ["--steps=2000"]
    # torch threads of each run; 0: its share of the cores, cores // parallel (distributed.thread_share).
    # More runs x threads than cores makes every run spin-wait on the others' cores (benchmarks/contention.py).
    threads_per_run: int = 1
    status_every_s: float = 60.0  # seconds between progress lines of the running runs
    # Named variants: name -> viva-rl arguments (must include --method unless the name is a method).
    variants: dict[str, list[str]] = field(default_factory=dict)
    # false: start nothing; tabulate the runs that have finished (each method over the seeds it has), e.g. while
    # the rest of a long sweep still runs or when the compute ran out. The table says how many seeds each row has.
    launch: bool = True
    # A pilot ladder: env-step budgets read off each run's evaluations (every budget must be an evaluation
    # step of the runs, e.g. --overrides='[--steps=50000,--eval_freq=2000,--curve_episodes=10]' for
    # [6000, 20000, 50000]); writes ladder.md and ladder.csv beside the table: the metric at each budget and
    # the wall-clock to reach it. Nothing in a viva-rl agent depends on the total budget (no schedule reads
    # --steps; the replay holds min(capacity, steps) and is not full before a smaller budget's end), so a
    # run's evaluation at step B is what a run of budget B would give up to its evaluation episodes.
    ladder: list[int] = field(default_factory=list)


def recipe_name(recipe: Path) -> str:
    return Path(recipe).stem.removeprefix("rl_")


def run_dir(cfg: SweepConfig, method: str, seed: int) -> Path:
    return Path(cfg.runs_dir) / recipe_name(cfg.recipe) / f"{method}_seed{seed}"


def plan_processes(cfg: SweepConfig, num_runs: int, cores: int | None = None) -> tuple[int, int]:
    """(runs at once, torch threads per run) such that together they fit the cores: every run gets its
    share. An explicit choice that oversubscribes the cores is kept, with a warning."""
    from viva_lerobot.distributed import available_cores, thread_share

    cores = cores or available_cores()
    if cfg.parallel < 0 or cfg.threads_per_run < 0:
        raise VivaError(f"--parallel ({cfg.parallel}) and --threads_per_run ({cfg.threads_per_run}) must be 0 "
                        "(automatic) or positive")
    if cfg.parallel:
        parallel = cfg.parallel
    else:
        parallel = max(1, cores // cfg.threads_per_run) if cfg.threads_per_run else cores
    parallel = max(1, min(parallel, num_runs))
    threads = cfg.threads_per_run or thread_share(parallel, cores)
    if parallel * threads > cores:
        log.warning("viva-sweep: %d runs at once x %d threads each is more than the %d cores this process may use: "
                    "the runs will spin-wait on each other's cores (set --threads_per_run=0 for each run's share)",
                    parallel, threads, cores)
    return parallel, threads


def run_command(cfg: SweepConfig, method: str, seed: int, threads: int | None = None) -> list[str]:
    """The viva-rl command of one run: the recipe, the method (or the variant's arguments), the seed,
    its torch threads (default: `threads_per_run`, or 1 where that is automatic)."""
    threads = threads or cfg.threads_per_run or 1
    method_args = list(cfg.variants.get(method, [f"--method={method}"]))
    if not any(a.startswith("--method=") for a in method_args):
        raise VivaError(f"variant {method!r} has no --method= among its arguments {method_args}")
    return [sys.executable, "-m", "viva_lerobot.scripts.rl", f"--config_path={cfg.recipe}", *method_args,
            f"--seed={seed}", f"--output_dir={run_dir(cfg, method, seed)}", "--progress=false",
            f"--torch_threads={threads}", "--resume=true", *cfg.overrides]


class _Runs:
    """The sweep's running viva-rl processes, so that an interrupted sweep stops them and starts no more."""

    def __init__(self):
        self.lock = threading.Lock()
        self.procs: set[subprocess.Popen] = set()
        self.stopping = False

    def stop(self) -> None:
        with self.lock:
            self.stopping = True
            procs = list(self.procs)
        for p in procs:  # SIGTERM: viva-rl stops like Ctrl-C; --resume=true continues from its last checkpoint
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()


def _launch(cfg: SweepConfig, method: str, seed: int, threads: int, runs: _Runs | None = None) -> dict | None:
    out = run_dir(cfg, method, seed)
    if (out / "metrics.json").exists():
        return read_run(out / "metrics.json")
    runs = runs or _Runs()
    if runs.stopping:  # a stopped sweep leaves no empty folder for a run it never started
        return None
    out.mkdir(parents=True, exist_ok=True)
    cmd = run_command(cfg, method, seed, threads)
    env = dict(os.environ, OMP_NUM_THREADS=str(threads))
    t0 = time.time()
    with (out / "stdout.log").open("w") as f:
        with runs.lock:
            if runs.stopping:
                return None
            proc = subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT, env=env)
            runs.procs.add(proc)
        try:
            rc = proc.wait()
        finally:
            with runs.lock:
                runs.procs.discard(proc)
    if runs.stopping:
        return None
    if rc != 0:
        raise VivaError(f"{method} seed {seed} failed (exit {rc}); see {out / 'stdout.log'}")
    print(f"  done: {method} seed {seed} in {time.time() - t0:.0f} s", flush=True)
    return read_run(out / "metrics.json")


def _status(cfg: SweepConfig, method: str, seed: int) -> str:
    """'viva seed 0: step 3500, success 0.10' from the run's log (its last evaluation)."""
    log_path = run_dir(cfg, method, seed) / "log.jsonl"
    last = None
    try:
        records = read_jsonl(log_path)
    except VivaError:  # a status line only: a damaged log does not stop the sweep
        records = []
    for rec in records:
        if "success" in rec:
            last = rec
    if last is None:
        return f"{method} seed {seed}: starting"
    return f"{method} seed {seed}: step {last['step']}, success {last['success']:.2f}"


def sweep(cfg: SweepConfig) -> list[dict]:
    cfg = replace(cfg, recipe=recipe_path(cfg.recipe))  # a file, else the packaged recipe of that name
    if not Path(cfg.recipe).exists():
        raise VivaError(f"{cfg.recipe}: recipe not found")
    from viva_lerobot.rl.seeding import check_seed

    for s in cfg.seeds:
        check_seed(s, "--seeds")
    check_results_dir(cfg)  # before any run starts (viva_lerobot/outputs.py's rule)
    if not cfg.launch:
        return tabulate(cfg, finished_runs(cfg))
    jobs = [(m, s) for s in cfg.seeds for m in cfg.methods]  # seed by seed: every method gets seed 0 first
    parallel, threads = plan_processes(cfg, len(jobs))
    print(f"viva-sweep: {len(jobs)} runs of {cfg.recipe}, {parallel} at a time, {threads} thread(s) each", flush=True)
    runs = _Runs()
    pool = ThreadPoolExecutor(parallel)
    try:
        futures = {job: pool.submit(_launch, cfg, *job, threads, runs) for job in jobs}
        while not all(f.done() for f in futures.values()):  # a status line while runs go on
            for _ in range(int(cfg.status_every_s * 10)):
                if all(f.done() for f in futures.values()):
                    break
                time.sleep(0.1)
            status = [_status(cfg, *job) for job, f in futures.items() if f.running()]
            if status and not all(f.done() for f in futures.values()):
                print("  " + "; ".join(status), flush=True)
        done = {job: f.result() for job, f in futures.items()}
    except BaseException:  # Ctrl-C, SIGTERM or a failed run: start no more runs and stop the running ones
        runs.stop()
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown()
    return tabulate(cfg, {m: [done[(m, s)] for s in cfg.seeds] for m in cfg.methods})


def read_run(path: Path) -> dict:
    """A finished run's metrics.json. Runs of older code lack `wall_s_complete`: their wall_s counts from the
    last resume only when the log beside it shows a start after step 0."""
    run = read_json_object(path, "a damaged result: delete it to run that seed again")
    if "wall_s_complete" not in run and (path.parent / "log.jsonl").exists():
        starts = [r for r in read_jsonl(path.parent / "log.jsonl") if r.get("event") == "start"]
        run["wall_s_complete"] = not any(int(r.get("step", 0)) > 0 for r in starts)
    return run


def finished_runs(cfg: SweepConfig) -> dict[str, list[dict]]:
    """Every method's finished runs among cfg.seeds (methods with none are left out, and said)."""
    results = {}
    for m in cfg.methods:
        runs = [read_run(p) for s in cfg.seeds if (p := run_dir(cfg, m, s) / "metrics.json").exists()]
        if runs:
            results[m] = runs
        else:
            print(f"viva-sweep: {m}: no finished run among seeds {cfg.seeds}; left out of the table", flush=True)
    if not results:
        raise VivaError(f"no finished run under {Path(cfg.runs_dir) / recipe_name(cfg.recipe)} for methods "
                        f"{cfg.methods} and seeds {cfg.seeds}")
    return results


TABLE_FILES = ("table.md", "table.csv", "runs.json", "curves.png", "ladder.md", "ladder.csv")


def check_results_dir(cfg: SweepConfig) -> Path:
    """results/<recipe>/: the files a table writes there are replaced only where viva-sweep wrote them (its
    manifest, or, for a table of an earlier version without one, a table.md made by viva-sweep)."""
    from viva_lerobot.outputs import MANIFEST, check_output_dir

    out_dir = Path(cfg.results_dir) / recipe_name(cfg.recipe)
    table = out_dir / "table.md"
    if out_dir.is_dir() and not (out_dir / MANIFEST).exists() and table.is_file() and not table.is_symlink():
        if "Made by: `viva-sweep" in table.read_text(errors="replace"):  # an earlier viva-sweep's own table
            return check_output_dir(out_dir, "--results_dir", (), "viva-sweep")  # its files are the sweep's
    return check_output_dir(out_dir, "--results_dir", TABLE_FILES, "viva-sweep")


def tabulate(cfg: SweepConfig, results: dict[str, list[dict]]) -> list[dict]:
    """table.md, table.csv, curves.png and runs.json of the runs in `results` (method -> runs)."""
    from viva_lerobot.invocation import command_line

    name = recipe_name(cfg.recipe)
    out_dir = Path(cfg.results_dir) / name
    rows = summarize(results)
    budgets = sorted({int(r["steps"]) for runs in results.values() for r in runs})
    steps = (f"{budgets[0]} env steps" if len(budgets) == 1 else
             "env steps " + ", ".join(str(b) for b in budgets) + " (a column says each row's)")
    counts = sorted({len(r) for r in results.values()})
    seeds = (f"{counts[0]} seed{'s' if counts[0] > 1 else ''}" if len(counts) == 1 else
             "seeds per method: " + ", ".join(f"{m} {len(r)}" for m, r in results.items()))
    title = f"{name}: {seeds}, {steps}"
    note = "\n\n".join(n for n in (inputs_note(results), precision_note(results), seeding_note(results)) if n)
    write_table(rows, out_dir, title, command_line(), note)
    plot_curves(results, out_dir / "curves.png", title)
    (out_dir / "runs.json").write_text(json.dumps(
        {m: [{k: r.get(k) for k in ("seed", "steps", "final_success", "halfway_success", "steps_to_0.8", "wall_s", "cpu",
                                 "precision")
              + (("final_return", "halfway_return") if metric_of(runs) == "return" else ())
              + (("final_multistart_success",) if "final_multistart_success" in r else ())
              + (("inputs",) if "inputs" in r else ())} | {"seeding": int(r.get("seeding", 1))} for r in runs]
         for m, runs in results.items()}, indent=2))
    if cfg.ladder:
        write_ladder(results, cfg.ladder, out_dir, name, command_line())
    from viva_lerobot.outputs import record_outputs

    record_outputs(out_dir, "viva-sweep", [f for f in TABLE_FILES if (out_dir / f).is_file()])
    print((out_dir / "table.md").read_text())
    return rows
