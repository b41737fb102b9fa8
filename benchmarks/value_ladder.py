"""The value-budget ladder: every checkpoint of one long viva-train run measured by viva-eval-value, and the table
and figures over several runs (issue 40: settings chosen on the tuning data by these numbers).

    # one run's checkpoints (each exported as a value folder and given to viva-eval-value; results cached per step)
    python benchmarks/value_ladder.py eval --run=RUN_DIR --dataset=DATA_ROOT [--threads=1]
    # the table and the figure over runs (name=run dir), into OUT
    python benchmarks/value_ladder.py table --runs='{antmaze: DIR_A, gcivl: DIR_B}' --out=results/pointmaze_corrupt/value_ladder

For each checkpoint (`RUN/checkpoints/<step>/`, the trainer's own, so the ladder is one training run read at its
checkpoints) the value is written once in the hub folder format to `RUN/ladder/<step>/value/` and evaluated into
`RUN/ladder/<step>/value_metrics.json`: Spearman with minus the true distance over the whole maze and in the
removed region, greedy ascent from every cell for the evaluation goal and for 20 random goals, and the evaluation
goal's false peaks. A step already evaluated is skipped, so `eval` can be run again while training goes on.
The samples a step stands for are steps x batch size (`samples`), so runs of different batches line up.
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
import sys
from pathlib import Path

METRICS = ("spearman_all", "spearman_removed", "greedy_eval_goal", "greedy_random_goals")


def evaluate_checkpoints(run: Path, dataset: Path, threads: int = 1) -> list[dict]:
    import torch

    from viva_lerobot.icvf.checkpoint import checkpoints, load_checkpoint
    from viva_lerobot.refs import DatasetRef, ValueRef
    from viva_lerobot.scripts.eval_value import EvalValueConfig, evaluate

    torch.set_num_threads(threads)
    rows = []
    for ckpt in sorted(checkpoints(run), key=lambda p: int(p.name)):
        step = int(ckpt.name)
        out = run / "ladder" / f"{step:09d}"
        metrics_file = out / "eval" / "value_metrics.json"
        if not metrics_file.exists():
            value_dir = out / "value"
            if not (value_dir / "config.json").exists():
                _, model, _, _, _ = load_checkpoint(ckpt)
                tmp = out / ".value.tmp"
                shutil.rmtree(tmp, ignore_errors=True)
                model.save_pretrained(tmp)
                tmp.rename(value_dir)
            evaluate(EvalValueConfig(value=ValueRef(str(value_dir)), dataset=DatasetRef(dataset), output_dir=out / "eval",
                                     device="cpu"))
        m = json.loads(metrics_file.read_text())
        rows.append({"step": step, **{k: m.get(k) for k in METRICS}, "false_peaks": m.get("false_peaks")})
        print(json.dumps(rows[-1]), flush=True)
    return rows


def _batch(run: Path) -> int:
    import yaml

    cfg = yaml.safe_load((run / "train_config.yaml").read_text())
    return int(cfg["optimizer"]["batch_size"])


def table(runs: dict[str, Path], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    per_run = {}
    for name, run in runs.items():
        batch = _batch(run)
        rows = []
        for f in sorted((run / "ladder").glob("*/eval/value_metrics.json")):
            m = json.loads(f.read_text())
            step = int(f.parent.parent.name)
            rows.append({"setting": name, "step": step, "samples": step * batch, "batch": batch,
                         **{k: m.get(k) for k in METRICS}, "false_peaks": m.get("false_peaks") or []})
        per_run[name] = rows
    with (out / "ladder.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["setting", "step", "samples", "batch", *METRICS, "false_peaks"])
        for rows in per_run.values():
            for r in rows:
                w.writerow([r["setting"], r["step"], r["samples"], r["batch"],
                            *(f"{r[k]:.3f}" if r[k] is not None else "" for k in METRICS),
                            " ".join(f"({a},{b})" for a, b in r["false_peaks"])])
    lines = ["| setting | step | samples (M) | Spearman all / removed | greedy: eval goal / random goals | false peaks |",
             "|---|---|---|---|---|---|"]
    for rows in per_run.values():
        for r in rows:
            fmt = lambda x: "?" if x is None else f"{x:.3f}"  # noqa: E731
            lines.append(f"| {r['setting']} | {r['step']:,} | {r['samples'] / 1e6:.1f} | {fmt(r['spearman_all'])} / "
                         f"{fmt(r['spearman_removed'])} | {r['greedy_eval_goal']:.2f} / {r['greedy_random_goals']:.2f} | "
                         + (", ".join(f"({a}, {b})" for a, b in r["false_peaks"]) or "none") + " |")
    (out / "ladder.md").write_text("\n".join(lines) + "\n")
    fig, axes = plt.subplots(1, 4, figsize=(17, 3.8))
    for ax, key in zip(axes, METRICS):
        for name, rows in per_run.items():
            if rows:
                ax.plot([r["samples"] / 1e6 for r in rows], [r[key] for r in rows], marker="o", label=name)
        ax.set_title(key)
        ax.set_xlabel("samples (M) = steps x batch")
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(out / "ladder.png", dpi=110)
    print((out / "ladder.md").read_text())


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    e = sub.add_parser("eval")
    e.add_argument("--run", type=Path, required=True)
    e.add_argument("--dataset", type=Path, required=True)
    e.add_argument("--threads", type=int, default=1)
    t = sub.add_parser("table")
    t.add_argument("--runs", required=True, help="a YAML/JSON mapping name -> run folder")
    t.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    if args.cmd == "eval":
        evaluate_checkpoints(args.run, args.dataset, args.threads)
    else:
        import yaml

        table({k: Path(v).expanduser() for k, v in yaml.safe_load(args.runs).items()}, args.out)


if __name__ == "__main__":
    sys.exit(main())
