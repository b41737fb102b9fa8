"""What one whole `viva-rl` run costs: seconds per 1,000 env steps of each RL recipe and method, in one process,
with the time split into its parts.

    python benchmarks/rl_run_cost.py                                  # maze, cog, franka_hinge x viva, rlpd, jsrl
    python benchmarks/rl_run_cost.py --recipes cog --methods viva rlpd --steps 600
    python benchmarks/rl_run_cost.py --dry                            # a few steps of each: the code path only
    python benchmarks/rl_run_cost.py --recipes cog --methods viva --device cuda   # on a GPU machine

For each recipe the benchmark makes (once, cached under `--work_dir`) a small prior dataset with the
recipe's own converter settings (fewer episodes) and a value with the recipe's architecture trained for
two steps: the weights do not change what a step costs, only the shapes do. Then, for each method,
`--rounds` real short runs of `viva-lerobot`'s runner with the same seed.

Each short run is `--steps` env steps with training from `--start` on; the time is split, exclusively,
into env step (the training env, less its rendering), reset (the training env's resets), render (the training env's images), value (the
frozen value online), updates (the agent's update calls), evaluation (everything inside an evaluation:
its env steps, renders and actions) and rest (acting, the replay, the loop). The cost of the recipe's
whole run per 1,000 env steps is then
    1000 / steps_R * (steps_R * (env step + render + value + rest per step)
                      + (steps_R - start_R) * updates per update step
                      + episodes_R * evaluation per episode)
with the recipe's budget steps_R, start_R and the number of evaluation episodes its schedule runs,
episodes_R (measured per-episode cost; an evaluation episode of a trained maze policy that reaches the
goal is shorter than the untrained one measured here, so the maze's evaluation figure is an upper bound).
Setting up (the prior data, its values, JSRL's guide) is printed as `setup_s`, not in the per-1,000 figure.

Prints one JSON line per short run and a summary line with, per (recipe, method), the median over the rounds and
the CPU. The costs before the run-cost changes (every env rendering at every step, the goal encoded with every
state, the old evaluation schedules), which this benchmark measured beside these until the code that reproduced
them was removed, are in docs/benchmarks.md ("What a run costs"). `--from_jsonl FILE` prints the summary of an
earlier run's lines.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

RECIPES = {
    "maze": "rl_pointmaze_corrupt.yaml",
    "cog": "rl_cog_pickplace.yaml",
    "franka_hinge": "rl_franka_hinge.yaml",
}
SECTIONS = ("env_step", "reset", "render", "value", "updates", "evaluation", "setup")


def cpu_model() -> str:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    import platform

    return platform.processor() or "unknown"


def device_name(device: str) -> str:
    import torch

    if device.startswith("cuda") and torch.cuda.is_available():
        return torch.cuda.get_device_name(torch.device(device))
    return "cpu"


# ----------------------------------------------------------------------------- data and values
def _run_cli(module: str, args: list[str]) -> None:
    import importlib

    mod = importlib.import_module(f"viva_lerobot.scripts.{module}")
    with contextlib.redirect_stdout(sys.stderr):
        mod.main(args)


def prepare(recipe: str, work: Path) -> dict:
    """Prior data, a value and a goal for `recipe`, made once in `work` (reused when there).
    Returns the viva-rl overrides that point the recipe at them."""
    d = work / recipe
    d.mkdir(parents=True, exist_ok=True)
    tiny_train = ["--steps=2", "--log_freq=1", "--save_freq=2", "--eval.every=0", "--tracker=none",
                  "--num_workers=0", "--torch_threads=1"]
    prior, value = d / "prior", d / "value"
    if recipe == "maze":
        if not (prior / "meta" / "info.json").exists():
            _run_cli("convert", [f"--config_path={ROOT / 'recipes/data_pointmaze_large_corrupt.yaml'}",
                                 "--source.episodes=12", f"--dataset.root={prior}", "--overwrite=true", "--progress=false"])
        if not (value / "final" / "config.json").exists():
            _run_cli("train", [f"--config_path={ROOT / 'recipes/icvf_pointmaze_corrupt.yaml'}", f"--dataset.root={prior}",
                               f"--dataset.cache_dir={d / 'cache'}", f"--output_dir={value}",
                               *tiny_train])
        return {"dataset_root": prior, "value_dir": value / "final"}
    if recipe == "cog":
        task = d / "task"
        if not (prior / "meta" / "info.json").exists():
            _run_cli("convert", [f"--config_path={ROOT / 'recipes/data_cog_pickplace_prior.yaml'}",
                                 "--source.scale=0.004", f"--dataset.root={prior}", "--overwrite=true", "--progress=false"])
        if not (task / "meta" / "info.json").exists():
            _run_cli("convert", [f"--config_path={ROOT / 'recipes/data_cog_pickplace_task.yaml'}",
                                 "--source.scale=0.004", f"--dataset.root={task}", "--overwrite=true", "--progress=false"])
        if not (value / "final" / "config.json").exists():
            _run_cli("train", [f"--config_path={ROOT / 'recipes/icvf_cog_video_pretrain.yaml'}", f"--dataset.root={prior}",
                               f"--dataset.cache_dir={d / 'cache'}", f"--output_dir={value}",
                               *tiny_train])
        return {"dataset_root": prior, "value_dir": value / "final", "goal_dataset": task}
    if recipe == "franka_hinge":
        if not (prior / "meta" / "info.json").exists():
            _run_cli("convert", [f"--config_path={ROOT / 'recipes/data_franka_hinge.yaml'}", "--source.failures=6",
                                 "--source.shard_failures=6", f"--dataset.root={prior}", "--overwrite=true", "--progress=false"])
        if not (value / "final" / "config.json").exists():
            _run_cli("train", [f"--config_path={ROOT / 'recipes/icvf_franka_cpu.yaml'}", f"--dataset.root={prior}",
                               f"--dataset.cache_dir={d / 'cache'}", f"--output_dir={value}",
                               *tiny_train])
        goal = d / "goal.npy"
        if not goal.exists():
            from viva_lerobot.data.index import (
                EpisodeIndex,  # a frame of the value's size (its content: no matter)
            )

            idx = EpisodeIndex([prior], cache_dir=d / "cache")
            np.save(goal, idx.get("observation.image", np.array([idx.num_frames - 1]))[0])
        return {"dataset_root": prior, "value_dir": value / "final", "goal_file": goal}
    raise SystemExit(f"unknown recipe {recipe!r}; known: {sorted(RECIPES)}")


# ----------------------------------------------------------------------------- timing
class Sections:
    """Exclusive wall-clock time per named section of the runner, by wrapping the real functions:
    a section inside another is subtracted from it, and everything inside `evaluation` is evaluation."""

    def __init__(self):
        self.totals = dict.fromkeys(SECTIONS, 0.0)
        self.calls = dict.fromkeys(SECTIONS, 0)
        self._stack: list[list] = []  # [name, start, time of children]
        self._undo: list = []

    def wrap(self, owner, attr: str, name: str) -> None:
        fn = getattr(owner, attr)
        sections = self

        def timed(*a, **k):
            if sections._stack and sections._stack[-1][0] == "evaluation":
                return fn(*a, **k)
            sections._stack.append([name, time.perf_counter(), 0.0])
            try:
                return fn(*a, **k)
            finally:
                nm, t0, child = sections._stack.pop()
                dt = time.perf_counter() - t0
                sections.totals[nm] += dt - child
                sections.calls[nm] += 1
                if sections._stack:
                    sections._stack[-1][2] += dt

        setattr(owner, attr, timed)
        self._undo.append((owner, attr, fn))

    def restore(self) -> None:
        for owner, attr, fn in reversed(self._undo):
            setattr(owner, attr, fn)
        self._undo.clear()


def timed_run(cfg, sections: Sections) -> tuple[dict, float, float]:
    """Run `cfg` with its parts timed; (metrics, setup seconds, loop seconds)."""
    from viva_lerobot.envs.kitchen import render as kitchen_render
    from viva_lerobot.envs.roboverse import scene as roboverse_scene
    from viva_lerobot.rl import agent as agent_mod
    from viva_lerobot.rl import runner

    setup_s = {}
    orig_setup = runner.Setup

    class TimedSetup(orig_setup):
        def __init__(self, c):
            t = time.perf_counter()
            super().__init__(c)
            setup_s["s"] = time.perf_counter() - t
            # What Setup itself called (the prior data's values, the first resets) is set-up, not the loop.
            sections.totals = dict.fromkeys(SECTIONS, 0.0)
            sections.calls = dict.fromkeys(SECTIONS, 0)
            sections.wrap(self.env, "step", "env_step")  # the training env only (evaluations are timed whole)
            sections.wrap(self.env, "reset", "reset")

    runner.Setup = TimedSetup
    sections.wrap(roboverse_scene, "render", "render")
    sections.wrap(kitchen_render.KitchenRenderer, "render", "render")
    from viva_lerobot.rl.frozen_value import FrozenValue

    sections.wrap(FrozenValue, "values", "value")
    sections.wrap(agent_mod.SACRLPD, "update", "updates")
    sections.wrap(runner, "evaluate", "evaluation")
    sections.wrap(runner, "multistart_eval", "evaluation")
    sections.wrap(runner, "train_bc", "setup")  # JSRL's guide: made once a run, before the loop
    sections.wrap(runner, "guide_horizon", "setup")
    try:
        t = time.perf_counter()
        with contextlib.redirect_stdout(sys.stderr):
            result = runner.run(cfg)
        total = time.perf_counter() - t
    finally:
        runner.Setup = orig_setup
        sections.restore()
    return result, setup_s.get("s", 0.0), total - setup_s.get("s", 0.0)


def eval_episodes_of(cfg, method: str) -> int:
    """The evaluation episodes of the recipe's whole run (JSRL's combined policy doubles them)."""
    from viva_lerobot.rl.evaluation import eval_episodes_at

    n = sum(eval_episodes_at(cfg, s) for s in range(1, cfg.steps + 1))
    return 2 * n if method == "jsrl" and not cfg.jsrl.random else n


def measure(recipe: str, method: str, paths: dict, args, out_root: Path) -> dict:
    import draccus

    from viva_lerobot.rl.config import RLConfig

    recipe_path = ROOT / "recipes" / RECIPES[recipe]
    full = draccus.parse(RLConfig, config_path=str(recipe_path), args=[])
    overrides = [f"--method={method}", f"--dataset.root={paths['dataset_root']}", f"--value.path={paths['value_dir']}",
                 f"--steps={args.steps}", f"--start_training={args.start}", f"--save_freq={10 ** 9}",
                 f"--seed={args.seed}", f"--output_dir={out_root / f'{recipe}_{method}'}", "--progress=false",
                 f"--torch_threads={args.threads}", f"--eval_freq={10 ** 9}", f"--eval_episodes={args.eval_episodes}",
                 "--curve_episodes=0", "--eval_from=0", f"--device={args.device}"]
    if "goal_dataset" in paths:
        overrides += [f"--goal.dataset.root={paths['goal_dataset']}", "--goal.episode=0", "--goal.frame=-1"]
    if "goal_file" in paths:
        overrides += [f"--goal.file={paths['goal_file']}"]
    cfg = draccus.parse(RLConfig, config_path=str(recipe_path), args=overrides)
    sections = Sections()
    result, setup_s, loop_s = timed_run(cfg, sections)
    tot = sections.totals
    steps, updates = cfg.steps, cfg.steps - cfg.start_training + 1
    eval_eps = sum(h.get("eval_episodes", cfg.eval_episodes) for h in result["history"])
    if method == "jsrl" and not cfg.jsrl.random:
        eval_eps *= 2
    per_step = {k: tot[k] / steps for k in ("env_step", "reset", "render", "value")}
    rest = loop_s - sum(tot.values())
    setup_s += tot["setup"]
    per_step["rest"] = rest / steps
    per_update = tot["updates"] / max(updates, 1)
    per_eval_episode = tot["evaluation"] / max(eval_eps, 1)
    episodes_full = eval_episodes_of(full, method)
    steps_full, start_full = full.steps, full.start_training
    parts = {k: 1000 * v for k, v in per_step.items()}
    parts["updates"] = 1000 * per_update * (steps_full - start_full + 1) / steps_full
    parts["evaluation"] = 1000 * per_eval_episode * episodes_full / steps_full
    return {
        "recipe": recipe, "method": method,
        "s_per_1000_steps": round(sum(parts.values()), 2),
        "parts_s_per_1000": {k: round(v, 2) for k, v in parts.items()},
        "recipe_eval_episodes": episodes_full, "recipe_steps": steps_full,
        "measured": {"steps": steps, "loop_s": round(loop_s, 2), "setup_s": round(setup_s, 2),
                     "eval_episodes": eval_eps, "renders": sections.calls["render"],
                     "sections_s": {k: round(v, 3) for k, v in tot.items()}, "rest_s": round(rest, 3)},
    }


def summarise(recipe: str, method: str, rows: list[dict]) -> dict:
    """The medians over the rounds: the whole-run cost per 1,000 env steps and each part of it."""
    parts = sorted({k for r in rows for k in r["parts_s_per_1000"]})
    return {"recipe": recipe, "method": method,
            "s_per_1000_steps": round(float(np.median([r["s_per_1000_steps"] for r in rows])), 2),
            "parts_s_per_1000": {k: round(float(np.median([r["parts_s_per_1000"][k] for r in rows])), 2) for k in parts},
            "rounds": len(rows)}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--recipes", nargs="+", default=list(RECIPES), choices=list(RECIPES))
    parser.add_argument("--methods", nargs="+", default=["viva", "rlpd", "jsrl"])
    parser.add_argument("--steps", type=int, default=600, help="env steps of each short run")
    parser.add_argument("--start", type=int, default=200, help="env steps before the first update")
    parser.add_argument("--eval_episodes", type=int, default=2, help="evaluation episodes at each of the two points")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--rounds", type=int, default=2, help="short runs per method (medians are reported)")
    parser.add_argument("--from_jsonl", type=Path, default=None, help="summarise the per-run lines an earlier run printed")
    parser.add_argument("--seed", type=int, default=100)
    parser.add_argument("--work_dir", type=Path, default=Path(os.environ.get("VIVA_CACHE", Path.home() / ".cache/viva-lerobot"))
                        / "bench-rl-run-cost")
    parser.add_argument("--device", default="cpu", help="the agent's and the value's device (cuda on a GPU machine)")
    parser.add_argument("--dry", action="store_true", help="a few steps of each run: checks the code path, times nothing")
    args = parser.parse_args(argv)
    if args.dry:
        args.steps, args.start, args.eval_episodes, args.rounds = 30, 10, 1, 1
    os.environ.setdefault("MUJOCO_GL", "egl")
    import tempfile

    import torch

    torch.set_num_threads(args.threads)
    rows, got_rows = [], {}
    if args.from_jsonl:  # the summary of an earlier run's lines
        for line in Path(args.from_jsonl).read_text().splitlines():
            row = json.loads(line)
            if "parts_s_per_1000" in row and "round" in row:
                got_rows.setdefault((row["recipe"], row["method"]), []).append(row)
        rows = [summarise(r, m, v) for (r, m), v in got_rows.items()]
        print(json.dumps({"benchmark": "rl_run_cost", "from": str(args.from_jsonl), "cpu": cpu_model(), "runs": rows}))
        return
    with tempfile.TemporaryDirectory(prefix="rl_run_cost-") as tmp:
        for recipe in args.recipes:
            paths = prepare(recipe, args.work_dir)
            for method in args.methods:
                got_rows[(recipe, method)] = []
                for r in range(args.rounds):
                    row = measure(recipe, method, paths, args, Path(tmp) / f"round{r}")
                    row["round"] = r
                    got_rows[(recipe, method)].append(row)
                    print(json.dumps(row), flush=True)
                rows.append(summarise(recipe, method, got_rows[(recipe, method)]))
    print(json.dumps({"benchmark": "rl_run_cost", "cpu": cpu_model(), "device": device_name(args.device),
                      "threads": args.threads, "steps": args.steps,
                      "dry": args.dry, "runs": rows}))


if __name__ == "__main__":
    main()
