"""`viva-demo` end to end at a toy size (about 40 s, in the default selection: the one test of the
whole pipeline): every stage runs its real command and the report holds the figures those
commands wrote."""

from __future__ import annotations

import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_demo_runs_every_stage_and_reports_their_figures(tmp_path, monkeypatch):
    from viva_lerobot.scripts.demo import main

    monkeypatch.chdir(ROOT)  # the demo reads recipes/ relative to the repository root
    data_recipe = tmp_path / "data.yaml"
    data_recipe.write_text("source:\n  type: pointmaze\n  maze: large\n  episodes: 12\n  episode_length: 80\n"
                           "  seed: 0\n  corrupt: true\ndataset:\n  repo_id: test/demo_data\n")
    out = tmp_path / "demo"
    args = [f"--output_dir={out}", f"--data_recipe={data_recipe}", "--icvf_steps=20", "--rl_steps=160",
            "--rl_overrides=[--start_training=80,--eval_freq=80,--eval_episodes=1,--save_freq=1000,"
            "--agent.num_critics=2]"]
    main(args)
    report = (out / "report.md").read_text()
    metrics = json.loads((out / "eval_value" / "value_metrics.json").read_text())
    assert f"{metrics['spearman_all']:.3f}" in report and f"{metrics['spearman_removed']:.3f}" in report
    for method in ("viva", "rlpd"):
        run = json.loads((out / "runs" / "pointmaze_corrupt" / f"{method}_seed0" / "metrics.json").read_text())
        assert run["steps"] == 160 and [h["step"] for h in run["history"]] == [80, 160]
        assert f"| {method} |" in report
    assert "**One seed** (seed 0" in report and f"**{metrics['greedy_eval_goal']:.2f}**" in report
    from viva_lerobot.scripts.demo import sweep_rows

    table, rows = sweep_rows(["viva", "rlpd"])  # the committed 5-seed table's rows, printed beside the one seed
    assert table == ROOT / "results" / "pointmaze_corrupt" / "table.md" and len(rows) == 4
    assert all(row in report for row in rows)
    assert (out / "eval_value" / "value_heatmap.png").stat().st_size > 0
    assert (out / "results" / "pointmaze_corrupt" / "curves.png").stat().st_size > 0
    stages = [json.loads(line)["stage"] for line in (out / "stages.jsonl").read_text().splitlines()]
    assert len(stages) == 4

    # The sweep's progress line reads a run's last evaluation.
    from viva_lerobot.rl.sweep import SweepConfig, _status

    sweep_cfg = SweepConfig(recipe=Path("recipes/rl_pointmaze_corrupt.yaml"), runs_dir=out / "runs")
    last = run["history"][-1]
    assert _status(sweep_cfg, "rlpd", 0) == f"rlpd seed 0: step 160, success {last['success']:.2f}"
    assert _status(sweep_cfg, "sac", 0) == "sac seed 0: starting"

    # A rerun skips the finished stages (data, value, evaluation; the sweep reuses its runs).
    main(args)
    stages = [json.loads(line)["stage"] for line in (out / "stages.jsonl").read_text().splitlines()]
    assert len(stages) == 5 and stages[-1].startswith("RL")


def test_the_sweep_rows_come_from_the_table_or_are_said_missing(tmp_path):
    from viva_lerobot.scripts.demo import sweep_rows

    t = tmp_path / "table.md"
    t.write_text("# x\n\ntext\n\n| method | halfway | final |\n|---|---|---|\n| viva | 0.1 | 0.2 |\n"
                 "| viva_value | 0 | 0 |\n| rlpd | 0 | 0 |\n")
    assert sweep_rows(["viva", "rlpd"], t)[1] == ["| method | halfway | final |", "|---|---|---|",
                                                  "| viva | 0.1 | 0.2 |", "| rlpd | 0 | 0 |"]
    assert sweep_rows(["viva"], tmp_path / "absent.md") == (tmp_path / "absent.md", [])
