"""viva-sweep's tables over finished runs: the statistics over seeds (mean, sample std, steps to 0.8), what the
table says of the runs (the files they read, their precisions, their seeding), table.md / table.csv, the curves
and the pilot ladder. rl/sweep.py launches the runs and calls these."""

from __future__ import annotations

import csv
import json
import textwrap
from pathlib import Path

import numpy as np

from viva_lerobot.errors import VivaError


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
