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

import csv
import json
import logging
import os
import subprocess
import sys
import textwrap
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from viva_lerobot.errors import VivaError
from viva_lerobot.files import read_json_object, read_jsonl
from viva_lerobot.recipe_files import recipe_path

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


def metric_of(runs: list[dict]) -> str:
    """The figure a run's table reports: its task's metric (runs before tasks had one: success)."""
    return runs[0].get("metric", "success")


def sample_std(x: np.ndarray) -> float:
    """The sample standard deviation (ddof=1) over seeds; 0 for a single seed."""
    x = x[~np.isnan(x)]
    return float(np.std(x, ddof=1)) if len(x) > 1 else 0.0


def cpus_of(runs: list[dict]) -> list[str]:
    """The CPUs and thread counts the runs recorded (metrics.json's cpu, torch_threads), e.g. 'AMD EPYC, 1 thread(s)'."""
    return sorted({f"{r['cpu']}, {r.get('torch_threads', '?')} thread(s)" for r in runs if r.get("cpu")})


def inputs_note(results: dict[str, list[dict]]) -> str:
    """What the table says of the files the runs read (metrics.json's `inputs`: the value's and the goal file's
    sha256). Runs made on different machines read files made again there; a method whose runs read different
    files is named, since its seeds then differ in more than the seed."""
    mixed, known = [], 0
    for method, runs in results.items():
        seen = {json.dumps(r["inputs"], sort_keys=True) for r in runs if r.get("inputs")}
        known += sum(1 for r in runs if r.get("inputs") is not None)
        if len(seen) > 1:
            mixed.append(f"{method} ({len(seen)} different sets)")
    total = sum(len(r) for r in results.values())
    if mixed:
        return ("Inputs: NOT the same for every seed of " + ", ".join(mixed)
                + ": the runs read values or goal files with different sha256 (runs.json's `inputs`).")
    if known == 0:
        return ""
    return (f"Inputs: no method's seeds read different value or goal files, among the {known} of {total} runs that "
            "recorded them (sha256 in runs.json's `inputs`).")


def seeding_note(results: dict[str, list[dict]]) -> str:
    """What the table says of how its runs were seeded (metrics.json's `seeding`, rl/seeding.py; runs without it
    are version 1): version-1 runs of viva-rl's agent share one initial agent across seeds, and a table that mixes
    versions says so, naming the methods."""
    from viva_lerobot.rl.seeding import SEEDING_VERSION

    def version(r):
        return int(r.get("seeding", 1))

    old = {m: sum(version(r) < SEEDING_VERSION for r in runs) for m, runs in results.items()}
    total, n_old = sum(len(r) for r in results.values()), sum(old.values())
    if n_old == 0:
        return ""
    shared = [m for m, runs in results.items() if any(version(r) < SEEDING_VERSION and r.get("method") != "dreamerv2"
                                                      for r in runs)]
    what = (f"Seeding: {n_old} of {total} runs were made before seeding version {SEEDING_VERSION} (rl/seeding.py)"
            + (f"; in those of {', '.join(shared)} every seed started from the same initial agent (weights and "
               "action noise), the seeds differing only in env resets, warm-up actions and replay sampling, so "
               "their spread is understated" if shared else "") + ".")
    mixed = [m for m, runs in results.items() if 0 < old[m] < len(runs)]
    if mixed or 0 < n_old < total:
        what += (" The table MIXES seeding versions" + (f" within {', '.join(mixed)}" if mixed else " across methods")
                 + ": compare its rows with care.")
    return what


def precision_note(results: dict[str, list[dict]]) -> str:
    """Names the methods whose seeds ran in different precisions (metrics.json's `precision`): bf16 and float32
    learn differently, so those seeds differ in more than the seed."""
    mixed = []
    for method, runs in results.items():
        seen = sorted({str(r["precision"]) for r in runs if r.get("precision")})
        if len(seen) > 1:
            mixed.append(f"{method} ({' and '.join(seen)})")
    return ("Precision: NOT the same for every seed of " + ", ".join(mixed) + " (runs.json's `precision`)."
            if mixed else "")


def mean_pm(mean: float, std: float, seeds: int) -> str:
    """'0.40 +- 0.55' over several seeds; one seed has no spread to show: '0.40'."""
    return f"{mean:.2f} +- {std:.2f}" if seeds > 1 else f"{mean:.2f}"


def summarize(results: dict[str, list[dict]]) -> list[dict]:
    rows = []
    for method, runs in results.items():
        metric = metric_of(runs)
        half = np.array([r[f"halfway_{metric}"] if r.get(f"halfway_{metric}") is not None else np.nan for r in runs])
        final = np.array([r[f"final_{metric}"] for r in runs], dtype=np.float64)
        reached = [r["steps_to_0.8"] for r in runs if r["steps_to_0.8"] is not None]
        rows.append({
            "method": method, "metric": metric,
            "halfway_mean": float(np.nanmean(half)), "halfway_std": sample_std(half),
            "final_mean": float(final.mean()), "final_std": sample_std(final),
            "steps_to_0.8": float(np.mean(reached)) if reached else None,
            "seeds_reaching_0.8": f"{len(reached)}/{len(runs)}",
            "seeds": len(runs),
            # the run's budget (a pilot ladder's variants differ in it) and what a run cost, on which CPU
            "steps": sorted({int(r["steps"]) for r in runs if r.get("steps") is not None}),
            "wall_min": (float(np.mean([r["wall_s"] for r in runs])) / 60
                         if all(r.get("wall_s") and r.get("wall_s_complete", True) for r in runs) else None),
            "cpus": cpus_of(runs),
        })
        multi = [r["final_multistart_success"] for r in runs if r.get("final_multistart_success") is not None]
        if len(multi) == len(runs):  # every seed's final learner evaluated from several start cells (--final_eval_starts)
            rows[-1].update(multistart_mean=float(np.mean(multi)), multistart_std=sample_std(np.array(multi)))
    return rows


def write_table(rows: list[dict], out_dir: Path, title: str, command: str, note: str = "") -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    cols = ["method", "halfway_mean", "halfway_std", "final_mean", "final_std", "steps_to_0.8"]
    with (out_dir / "table.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for r in rows:
            w.writerow([r["method"]] + [f"{r[c]:.3f}" for c in cols[1:5]]
                       + ["" if r["steps_to_0.8"] is None else f"{r['steps_to_0.8']:.0f}"])
    metric = rows[0].get("metric", "success") if rows else "success"
    what = ("Success rate" if metric == "success" else "Return (the summed reward of an episode)")
    multi = bool(rows) and all("multistart_mean" in r for r in rows)  # a column only when every row has it
    budgets = {tuple(r.get("steps") or ()) for r in rows}
    ladder = len(budgets) > 1  # the rows differ in env steps (a pilot ladder): a column says each row's budget
    cpus = sorted({c for r in rows for c in r.get("cpus", [])})
    lines = [f"# {title}", "", f"Made by: `{command}`", "",
             f"{what} over the deterministic evaluation episodes, mean +- sample std (ddof=1) over seeds."
             + (" 'final, several starts': the final learner evaluated from start cells spread over the maze "
                "(--final_eval_starts), beside the task's own start." if multi else ""), "",
             "Wall-clock: the mean over seeds of a run's time, on "
             + (", ".join(cpus) if cpus else "a CPU the runs did not record") + ".", "",
             *([note, ""] if note else []),
             "| method |" + (" env steps |" if ladder else "") + " halfway | final | env steps to success 0.8 (seeds reaching it) |"
             + (" final, several starts |" if multi else "") + " wall-clock per run (min) |",
             "|---|" + ("---|" if ladder else "") + "---|---|---|" + ("---|" if multi else "") + "---|"]
    for r in rows:
        steps = "never" if r["steps_to_0.8"] is None else f"{r['steps_to_0.8']:.0f}"
        budget = ", ".join(str(b) for b in r.get("steps") or ()) or "?"
        wall = "?" if r.get("wall_min") is None else f"{r['wall_min']:.1f}"
        lines.append(f"| {r['method']} |" + (f" {budget} |" if ladder else "")
                     + f" {mean_pm(r['halfway_mean'], r['halfway_std'], r['seeds'])} | "
                     f"{mean_pm(r['final_mean'], r['final_std'], r['seeds'])} | {steps} ({r['seeds_reaching_0.8']}) |"
                     + (f" {mean_pm(r['multistart_mean'], r['multistart_std'], r['seeds'])} |" if multi else "") + f" {wall} |")
    (out_dir / "table.md").write_text("\n".join(lines) + "\n")


def plot_curves(results: dict[str, list[dict]], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4))
    metric = "success"
    for method, runs in results.items():
        metric = metric_of(runs)
        steps = np.array([h["step"] for h in runs[0]["history"]])
        curves = np.array([[h[metric] for h in r["history"]][:len(steps)] for r in runs])
        m = curves.mean(0)
        s = curves.std(0, ddof=1) if len(runs) > 1 else np.zeros_like(m)
        ax.plot(steps, m, label=method)
        lo, hi = (np.clip(m - s, 0, 1), np.clip(m + s, 0, 1)) if metric == "success" else (m - s, m + s)
        ax.fill_between(steps, lo, hi, alpha=0.2)
    ax.set_xlabel("env steps")
    ax.set_ylabel("evaluation success rate" if metric == "success" else "evaluation return")
    if metric == "success":
        ax.set_ylim(-0.02, 1.02)
    ax.set_title(textwrap.fill(title, 70), fontsize=9)  # long titles (seeds per method) stay inside the figure
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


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


def ladder_rows(results: dict[str, list[dict]], budgets: list[int]) -> list[dict]:
    """One row per (budget, method): the task's metric at that env step over the seeds (mean, sample std),
    the evaluation episodes behind it, and the mean wall-clock from the run's start to that evaluation."""
    rows = []
    for budget in sorted(budgets):
        for method, runs in results.items():
            metric = metric_of(runs)
            at = [next((h for h in r["history"] if int(h["step"]) == budget), None) for r in runs]
            if any(h is None for h in at):
                missing = [r["seed"] for r, h in zip(runs, at) if h is None]
                raise VivaError(f"ladder budget {budget}: {method} seed(s) {missing} have no evaluation at that env "
                                f"step (their evaluation steps: {[h['step'] for h in runs[0]['history']]}); give budgets "
                                "that are evaluation steps (--eval_freq) no larger than --steps")
            values = np.array([h[metric] for h in at], dtype=np.float64)
            walls = [h.get("wall_s") for h in at]
            rows.append({"budget": budget, "method": method, "metric": metric, "mean": float(values.mean()),
                         "std": sample_std(values), "seeds": len(runs),
                         "episodes": sorted({int(h.get("eval_episodes", 0)) for h in at}),
                         "wall_min": float(np.mean(walls)) / 60 if all(w is not None for w in walls) else None,
                         "cpus": cpus_of(runs)})
    return rows


def write_ladder(results: dict[str, list[dict]], budgets: list[int], out_dir: Path, name: str, command: str) -> list[dict]:
    rows = ladder_rows(results, budgets)
    with (out_dir / "ladder.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["budget", "method", "metric", "mean", "std", "seeds", "eval_episodes", "wall_min", "cpu"])
        for r in rows:
            w.writerow([r["budget"], r["method"], r["metric"], f"{r['mean']:.3f}", f"{r['std']:.3f}", r["seeds"],
                        "/".join(map(str, r["episodes"])), "" if r["wall_min"] is None else f"{r['wall_min']:.1f}",
                        "; ".join(r["cpus"])])
    metric = rows[0]["metric"] if rows else "success"
    lines = [f"# {name}: the pilot ladder", "", f"Made by: `{command}`", "",
             f"{'Success rate' if metric == 'success' else 'Return'} at each budget (env steps), read off the runs' "
             "evaluation at that step: mean +- sample std over seeds, with the evaluation episodes behind it; "
             "wall-clock: from the run's start to that evaluation, mean over seeds.", "",
             "| budget | method | " + metric + " | seeds | eval episodes | wall-clock (min) | CPU |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        wall = "?" if r["wall_min"] is None else f"{r['wall_min']:.1f}"
        lines.append(f"| {r['budget']} | {r['method']} | {mean_pm(r['mean'], r['std'], r['seeds'])} | {r['seeds']} | "
                     f"{'/'.join(map(str, r['episodes']))} | {wall} | {'; '.join(r['cpus']) or 'not recorded'} |")
    (out_dir / "ladder.md").write_text("\n".join(lines) + "\n")
    return rows
