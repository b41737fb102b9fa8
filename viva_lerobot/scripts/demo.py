"""`viva-demo`: the whole pipeline on the embedded default: 10 minutes on 2 cores with bf16 hardware
(AMX), 37 minutes in float32 on a 2-core Xeon without bf16 (the stages' times: docs/training.md,
"The whole pipeline: `viva-demo`").

1. generate PointMaze-Large data, corrupt it (drop the goal region) and convert it to LeRobot;
2. train the ICVF value on it;
3. draw the value heatmap and measure its rank correlation with the true distance;
4. run ViVa and RLPD for one seed on the small budget (in parallel processes);
5. write `<output_dir>/report.md` with the figures and PNGs.

Each stage runs the real console command (shown in the report) and is skipped when its
output already exists, so an interrupted demo continues where it stopped.
"""

from __future__ import annotations

import json
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

from viva_lerobot.errors import VivaError
from viva_lerobot.recipe_files import recipe_path
from viva_lerobot.scripts import cli


@dataclass
class DemoConfig:
    output_dir: Path = Path("outputs/demo")
    data_recipe: Path = Path("recipes/data_pointmaze_large_corrupt.yaml")
    icvf_recipe: Path = Path("recipes/icvf_pointmaze_corrupt.yaml")
    rl_recipe: Path = Path("recipes/rl_pointmaze_corrupt.yaml")
    icvf_steps: int = 6000  # the ICVF recipe's 20000 take ~8 min; 6000 order the path too (docs/training.md)
    rl_steps: int | None = None  # None: the RL recipe's budget
    methods: list[str] = field(default_factory=lambda: ["viva", "rlpd"])
    rl_overrides: list[str] = field(default_factory=list)  # more viva-rl arguments, e.g. ["--eval_episodes=5"]
    seed: int = 0


def _run(stage: str, args: list[str], log: Path) -> None:
    print(f"\n== {stage}\n$ {' '.join(shlex.quote(a) for a in args)}", flush=True)
    t0 = time.time()
    r = subprocess.run([sys.executable, "-m", *args])
    if r.returncode != 0:
        raise VivaError(f"demo stage '{stage}' failed (exit {r.returncode})")
    with log.open("a") as f:
        f.write(json.dumps({"stage": stage, "command": args, "seconds": round(time.time() - t0, 1)}) + "\n")


def demo(cfg: DemoConfig) -> Path:
    # Each recipe: the file it names, else the packaged recipe of that name (viva_lerobot.recipe_files).
    cfg = replace(cfg, data_recipe=recipe_path(cfg.data_recipe), icvf_recipe=recipe_path(cfg.icvf_recipe),
                  rl_recipe=recipe_path(cfg.rl_recipe))
    for p in (cfg.data_recipe, cfg.icvf_recipe, cfg.rl_recipe):
        if not Path(p).exists():
            raise VivaError(f"{p}: recipe not found")
    from viva_lerobot.outputs import check_output_dir, record_outputs

    # A folder of the demo's own (a rerun reuses its finished stages); another command's or the user's files in the
    # way are refused before any stage runs (viva_lerobot/outputs.py).
    out = check_output_dir(cfg.output_dir, "--output_dir", ("report.md", "stages.jsonl"), "viva-demo")
    out.mkdir(parents=True, exist_ok=True)
    record_outputs(out, "viva-demo", ["stages.jsonl", "report.md"])
    log = out / "stages.jsonl"
    data = out / "data" / "pointmaze_large_corrupt"
    value = out / "icvf"
    evald = out / "eval_value"
    t_start = time.time()
    if not (data / "meta" / "viva.json").exists():
        _run("data: generate, corrupt, convert", ["viva_lerobot.scripts.convert", f"--config_path={cfg.data_recipe}",
                                                  f"--dataset.root={data}", "--overwrite=true"], log)
    if not (value / "final" / "config.json").exists():
        resume = (value / "checkpoints").is_dir() and any((value / "checkpoints").iterdir())
        _run("value: ICVF training", ["viva_lerobot.scripts.train", f"--config_path={cfg.icvf_recipe}",
                                      f"--dataset.root={data}", f"--output_dir={value}", f"--steps={cfg.icvf_steps}",
                                      f"--resume={str(resume).lower()}"], log)
    if not (evald / "value_metrics.json").exists():
        _run("value: heatmap and rank correlation", ["viva_lerobot.scripts.eval_value", f"--value.path={value / 'final'}",
                                                     f"--dataset.root={data}", f"--output_dir={evald}"], log)
    _run("RL: ViVa and RLPD, one seed", [
        "viva_lerobot.scripts.sweep", f"--recipe={cfg.rl_recipe}", f"--methods=[{','.join(cfg.methods)}]",
        f"--seeds=[{cfg.seed}]", f"--results_dir={out / 'results'}", f"--runs_dir={out / 'runs'}",
        "--overrides=[" + ",".join(([f"--steps={cfg.rl_steps}"] if cfg.rl_steps else [])
                                   + [f"--dataset.root={data}", f"--value.path={value / 'final'}"]
                                   + list(cfg.rl_overrides)) + "]"], log)
    report = write_report(cfg, out, data, evald, time.time() - t_start)
    print(f"\nreport: {report}")
    return report


# The committed 5-seed maze sweep (seeds 1-5, never the demo's tuning seed 0), in a source checkout.
SWEEP_TABLE = Path("results/pointmaze_corrupt/table.md")


def sweep_rows(methods: list[str], table: Path | None = None) -> tuple[Path, list[str]]:
    """The committed sweep table's header and its rows of `methods` (no rows where the table is not there,
    e.g. an installed wheel without the repository's results/)."""
    table = table or Path(__file__).resolve().parents[2] / SWEEP_TABLE
    if not table.exists():
        return table, []
    lines = table.read_text().splitlines()
    head = [i for i, line in enumerate(lines) if line.startswith("| method |")]
    if not head:
        return table, []
    rows = [line for line in lines[head[0] + 2:] if line.startswith("|")
            and line.split("|")[1].strip() in methods]
    return table, lines[head[0]:head[0] + 2] + rows if rows else []


def write_report(cfg: DemoConfig, out: Path, data: Path, evald: Path, seconds: float) -> Path:
    from viva_lerobot.data.card import read_viva_meta

    meta = read_viva_meta(data)
    vm = json.loads((evald / "value_metrics.json").read_text())
    name = Path(cfg.rl_recipe).stem.removeprefix("rl_")
    table = (out / "results" / name / "table.md").read_text()
    corr = meta["extra"]["corruption"]
    stages = [json.loads(line) for line in (out / "stages.jsonl").read_text().splitlines()]
    lines = [
        "# viva-demo report", "",
        f"Whole pipeline on PointMaze-Large with the goal region removed; wall time of this call "
        f"{seconds / 60:.1f} min.", "",
        "## Data",
        f"- {meta['episodes']} episodes, {meta['frames']} frames at `{data}`",
        f"- corruption: every episode within {corr['radius']} of the goal {corr['goal']} dropped "
        f"({corr['dropped_episodes']} of {corr['dropped_episodes'] + corr['kept_episodes']})", "",
        "## Value (ICVF)",
        f"- Spearman rank correlation of V(s, g) with minus the BFS distance over random pairs: "
        f"**{vm['spearman_all']:.3f}** over the whole maze, **{vm['spearman_removed']:.3f}** for goals in the "
        f"removed region (targets 0.8 and 0.75)",
        f"- greedy ascent of V over the cell graph ends at the evaluation goal from "
        f"**{vm['greedy_eval_goal']:.2f}** of the {vm['greedy_cells']} free cells and at random goals from "
        f"**{vm['greedy_random_goals']:.2f}** (targets 1.0 and 0.9); false peaks at cells "
        + (", ".join(f"({a}, {b})" for a, b in vm["false_peaks"]) or "none"), "",
        "![value heatmap](eval_value/value_heatmap.png)", "",
        "## Online RL", "",
        f"**One seed** (seed {cfg.seed}; seed 0 is the tuning seed on which the maze recipe's settings were chosen): "
        "this run shows that the pipeline works end to end, not how the method compares.", "",
        table.split("\n", 2)[2] if table.startswith("#") else table, "",
        f"![learning curves](results/{name}/curves.png)", "",
    ]
    sweep_table, rows = sweep_rows(cfg.methods)
    if rows:
        lines += [f"The 5-seed sweep (seeds 1-5, the full recipe, `{SWEEP_TABLE}`), the same methods' rows:", "", *rows, ""]
    else:
        lines += [f"The 5-seed sweep (seeds 1-5) is in the repository's `{SWEEP_TABLE}` (not found at {sweep_table}).", ""]
    lines += [
        "## Commands", "",
    ]
    lines += [f"- {s['stage']} ({s['seconds']:.0f} s): `{' '.join(shlex.quote(a) for a in s['command'])}`"
              for s in stages]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def main(argv: list[str] | None = None) -> None:
    cli.run("viva-demo", DemoConfig, demo, argv)


if __name__ == "__main__":
    main()
