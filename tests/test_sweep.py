"""viva-sweep's tables: the sample standard deviation, the task's metric, named variants."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from viva_lerobot.errors import VivaError
from viva_lerobot.rl.sweep import SweepConfig, run_command
from viva_lerobot.rl.sweep_tables import summarize, write_table


def _run(seed, final, half, metric="success", reached=None):
    hist = [{"step": 500, "success": half, "return": 10 * half}, {"step": 1000, "success": final, "return": 10 * final}]
    return {"seed": seed, "metric": metric, "final_success": final, "halfway_success": half,
            "final_return": 10 * final, "halfway_return": 10 * half, "steps_to_0.8": reached, "history": hist,
            "wall_s": 1.0}


def test_summary_uses_the_sample_std_and_the_tasks_metric(tmp_path):
    results = {"viva": [_run(0, 1.0, 0.2, reached=500), _run(1, 0.5, 0.0), _run(2, 0.0, 0.1)]}
    (row,) = summarize(results)
    assert row["final_mean"] == pytest.approx(0.5)
    assert row["final_std"] == pytest.approx(np.sqrt(((0.5) ** 2 + 0 + 0.5 ** 2) / 2))  # ddof=1: 0.5
    assert row["halfway_std"] == pytest.approx(np.std([0.2, 0.0, 0.1], ddof=1))
    assert row["steps_to_0.8"] == 500 and row["seeds_reaching_0.8"] == "1/3"
    (one,) = summarize({"sac": [_run(0, 1.0, 1.0)]})
    assert one["final_std"] == 0.0  # one seed: no spread, not nan
    cog = summarize({"viva": [_run(0, 1.0, 0.2, "return"), _run(1, 0.6, 0.4, "return")]})
    assert cog[0]["metric"] == "return" and cog[0]["final_mean"] == pytest.approx(8.0)
    write_table(cog, tmp_path, "cog", "viva-sweep ...")
    with (tmp_path / "table.csv").open() as f:
        header = next(csv.reader(f))
    assert header == ["method", "halfway_mean", "halfway_std", "final_mean", "final_std", "steps_to_0.8"]
    assert "Return" in (tmp_path / "table.md").read_text() and "8.00 +- 2.83" in (tmp_path / "table.md").read_text()


def test_multistart_column_only_when_every_seed_has_it(tmp_path):
    runs = [dict(_run(1, 1.0, 0.5), final_multistart_success=0.8), dict(_run(2, 0.0, 0.0), final_multistart_success=0.4)]
    (row,) = summarize({"viva": runs})
    assert row["multistart_mean"] == pytest.approx(0.6)
    assert row["multistart_std"] == pytest.approx(np.std([0.8, 0.4], ddof=1))
    write_table([row], tmp_path, "t", "cmd")
    assert "final, several starts" in (tmp_path / "table.md").read_text()
    assert "0.60 +- 0.28" in (tmp_path / "table.md").read_text()
    with (tmp_path / "table.csv").open() as f:  # the csv keeps its columns: other tools read them
        assert next(csv.reader(f)) == ["method", "halfway_mean", "halfway_std", "final_mean", "final_std", "steps_to_0.8"]
    (partial,) = summarize({"viva": [runs[0], _run(3, 1.0, 1.0)]})
    assert "multistart_mean" not in partial
    write_table([partial], tmp_path / "p", "t", "cmd")
    assert "several starts" not in (tmp_path / "p" / "table.md").read_text()


def test_launch_false_tabulates_the_finished_runs_only(tmp_path):
    from viva_lerobot.rl.sweep import run_dir, sweep

    cfg = SweepConfig(recipe=Path("recipes/rl_pointmaze_corrupt.yaml"), methods=["viva", "rlpd", "sac"], seeds=[1, 2, 3],
                      runs_dir=tmp_path / "runs", results_dir=tmp_path / "results", launch=False)
    for method, seed, final in [("viva", 1, 1.0), ("viva", 2, 0.6), ("viva", 3, 0.8), ("rlpd", 2, 0.0)]:
        d = run_dir(cfg, method, seed)
        d.mkdir(parents=True)
        (d / "metrics.json").write_text(json.dumps(dict(_run(seed, final, 0.0), steps=1000)))
    rows = sweep(cfg)  # nothing is started: sac has no finished run and is left out
    assert [r["method"] for r in rows] == ["viva", "rlpd"]
    assert rows[0]["final_mean"] == pytest.approx(0.8) and rows[0]["seeds"] == 3 and rows[1]["seeds"] == 1
    table = (tmp_path / "results" / "pointmaze_corrupt" / "table.md").read_text()
    assert "seeds per method: viva 3, rlpd 1" in table
    runs = json.loads((tmp_path / "results" / "pointmaze_corrupt" / "runs.json").read_text())
    assert [r["seed"] for r in runs["viva"]] == [1, 2, 3] and [r["seed"] for r in runs["rlpd"]] == [2]
    with pytest.raises(VivaError, match="no finished run"):
        sweep(SweepConfig(recipe=cfg.recipe, methods=["sac"], seeds=[1], runs_dir=cfg.runs_dir,
                          results_dir=cfg.results_dir, launch=False))


def test_the_table_says_whether_every_seed_read_the_same_value(tmp_path):
    """Runs made on different machines read values made again there: the table names a method whose seeds
    read different files, and says so when they all read the same (runs.json keeps the sha256s)."""
    from viva_lerobot.rl.sweep import run_dir, sweep

    cfg = SweepConfig(recipe=Path("recipes/rl_pointmaze_corrupt.yaml"), methods=["viva", "rlpd"], seeds=[1, 2],
                      runs_dir=tmp_path / "runs", results_dir=tmp_path / "results", launch=False)
    same = {"value_sha256": "a" * 64}
    for method, seed, inputs in [("viva", 1, same), ("viva", 2, same), ("rlpd", 1, {}), ("rlpd", 2, {})]:
        d = run_dir(cfg, method, seed)
        d.mkdir(parents=True)
        (d / "metrics.json").write_text(json.dumps(dict(_run(seed, 1.0, 0.0), steps=1000, inputs=inputs)))
    sweep(cfg)
    out = tmp_path / "results" / "pointmaze_corrupt"
    assert "no method's seeds read different value or goal files, among the 4 of 4 runs" in (out / "table.md").read_text()
    assert json.loads((out / "runs.json").read_text())["viva"][0]["inputs"] == same
    (run_dir(cfg, "viva", 2) / "metrics.json").write_text(
        json.dumps(dict(_run(2, 1.0, 0.0), steps=1000, inputs={"value_sha256": "b" * 64})))
    sweep(cfg)
    table = (out / "table.md").read_text()
    assert "NOT the same for every seed of viva (2 different sets)" in table and "rlpd" not in table.split("Inputs:")[1].split("\n")[0]


def test_variants_run_with_their_own_arguments():
    cfg = SweepConfig(recipe=Path("recipes/rl_pointmaze_corrupt.yaml"),
                      variants={"viva_novideo": ["--method=viva", "--value.path=elsewhere/final"]})
    cmd = run_command(cfg, "viva_novideo", 3)
    assert "--method=viva" in cmd and "--value.path=elsewhere/final" in cmd and "--seed=3" in cmd
    assert any(a.endswith("viva_novideo_seed3") for a in cmd)
    assert "--method=rlpd" in run_command(cfg, "rlpd", 0)
    bad = SweepConfig(variants={"x": ["--value.path=v"]})
    with pytest.raises(VivaError, match="no --method="):
        run_command(bad, "x", 0)


RECIPES = Path(__file__).resolve().parents[1] / "recipes"


@pytest.mark.parametrize("path", sorted(RECIPES.glob("rl_*.yaml")), ids=lambda p: p.stem)
def test_rl_recipes_parse_and_the_visual_ones_keep_the_methods_table(path):
    """Every RL recipe parses as the runner's config; the kitchen ones keep the ViVa paper's COG/Franka table
    (only the documented departures differ: a state policy, 6,000 steps from step 1,000)."""
    import draccus

    from viva_lerobot.rl.config import RLConfig

    cfg = draccus.parse(RLConfig, config_path=path, args=["--output_dir=x"])
    assert cfg.steps > cfg.start_training > 0
    if cfg.method == "dreamerv2":  # the DreamerV2 baseline: the task's images and horizon; on GPU the paper's sizes
        assert cfg.env.policy_obs == "image" and cfg.env.episode_length == (50 if cfg.env.type == "franka_kitchen" else 40)
        if path.stem.endswith("_gpu"):
            assert cfg.dreamer.size == "paper" and cfg.eval_episodes == 10 and cfg.device == "cuda"
    elif cfg.env.type == "franka_kitchen":
        a = cfg.agent
        assert (a.num_critics, a.critic_subset, a.utd_ratio, tuple(a.hidden_dims), a.batch_size) == (2, 2, 1, (256, 256), 256)
        assert a.init_temperature == 0.1 and a.backup_entropy and a.gamma == 0.99
        assert cfg.env.episode_length == 50 and cfg.env.task in path.stem and cfg.goal.file


@pytest.mark.parametrize("path", sorted(RECIPES.glob("sweep_*.yaml")), ids=lambda p: p.stem)
def test_sweep_recipes_name_a_recipe_that_exists(path):
    import draccus

    cfg = draccus.parse(SweepConfig, config_path=path, args=[])
    assert cfg.recipe.exists() or (RECIPES.parent / cfg.recipe).exists()
    assert len(set(cfg.seeds)) == len(cfg.seeds) >= 3


def test_an_interrupted_sweep_stops_its_runs_and_starts_no_more(tmp_path, monkeypatch):
    """Ctrl-C (or SIGTERM) in a sweep: the running runs are stopped and the queued ones never start. Before,
    the thread pool's exit waited for the running runs and then started every queued one."""
    import os
    import signal
    import sys
    import threading
    import time

    from viva_lerobot.rl import sweep as sweep_mod

    started = tmp_path / "started"
    started.mkdir()
    pids = []

    def sleeper(cfg, method, seed, threads=None):  # a real child process standing for viva-rl
        return [sys.executable, "-c", "import os, sys, time; open(os.path.join(sys.argv[1], sys.argv[2]), 'w'); "
                "time.sleep(120)", str(started), f"{method}{seed}"]

    real_popen = sweep_mod.subprocess.Popen

    def popen(*a, **k):
        p = real_popen(*a, **k)
        pids.append(p)
        return p

    monkeypatch.setattr(sweep_mod, "run_command", sleeper)
    monkeypatch.setattr(sweep_mod.subprocess, "Popen", popen)
    cfg = SweepConfig(recipe=Path("recipes/rl_pointmaze_corrupt.yaml"), methods=["rlpd", "sac"], seeds=[1, 2, 3],
                      runs_dir=tmp_path / "runs", results_dir=tmp_path / "results", parallel=2, status_every_s=0.2)

    def interrupt():
        deadline = time.time() + 60
        while len(list(started.iterdir())) < 2 and time.time() < deadline:
            time.sleep(0.05)
        os.kill(os.getpid(), signal.SIGINT)

    # What Ctrl-C does in a Python started from a terminal: KeyboardInterrupt in the main thread. A pytest
    # started as a background job of a non-interactive shell (`(bash -c "make test" &)`) inherits SIGINT
    # ignored, and Python then leaves it ignored: the suite failed so once (the sweep ran its 120 s sleepers
    # to the end). The test sets Python's handler for its own span.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    threading.Thread(target=interrupt, daemon=True).start()
    t0 = time.time()
    try:
        with pytest.raises(KeyboardInterrupt):
            sweep_mod.sweep(cfg)
    finally:
        signal.signal(signal.SIGINT, previous)
    assert time.time() - t0 < 60  # not the 120 s of the runs
    time.sleep(1.0)
    assert len(pids) == 2 and sorted(p.name for p in started.iterdir()) == ["rlpd1", "sac1"]  # no third run
    assert all(p.poll() is not None for p in pids)  # both stopped


def test_a_ladder_of_budgets_gets_a_budget_column_and_every_table_its_cost(tmp_path):
    """A pilot ladder (variants that differ in --steps) says each row's budget; every table says what a run
    cost and on which CPU (the CPU model changes between machines)."""
    def run(seed, steps, wall, cpu="AMD EPYC"):
        return dict(_run(seed, 0.0, 0.0, "return"), steps=steps, wall_s=wall, cpu=cpu, torch_threads=1)

    rows = summarize({"viva_6k": [run(100, 6000, 300.0)], "viva_20k": [run(100, 20000, 1200.0), run(101, 20000, 1320.0)]})
    assert rows[1]["steps"] == [20000] and rows[1]["wall_min"] == pytest.approx(21.0)
    write_table(rows, tmp_path, "pilots", "cmd")
    md = (tmp_path / "table.md").read_text()
    assert "| env steps |" in md and "| viva_6k | 6000 |" in md and "| viva_20k | 20000 |" in md
    assert md.rstrip().endswith("| 21.0 |") and "| 5.0 |" in md
    assert "on AMD EPYC, 1 thread(s)." in md
    with (tmp_path / "table.csv").open() as f:  # the csv keeps the maze table's columns
        assert next(csv.reader(f)) == ["method", "halfway_mean", "halfway_std", "final_mean", "final_std", "steps_to_0.8"]
    one_budget = summarize({"viva": [run(1, 6000, 60.0, cpu=None)], "rlpd": [run(1, 6000, 120.0, cpu=None)]})
    write_table(one_budget, tmp_path / "one", "t", "cmd")
    md = (tmp_path / "one" / "table.md").read_text()
    assert "| env steps |" not in md and "a CPU the runs did not record" in md and "| 2.0 |" in md
    assert "| viva | 0.00 | 0.00 | never (0/1) | 1.0 |" in md  # one seed: no spread shown (not +- 0.00)


def test_the_ladder_reads_each_budget_off_the_runs_evaluations(tmp_path):
    from viva_lerobot.rl.sweep_tables import ladder_rows, write_ladder

    def run(seed, returns, walls):
        hist = [{"step": s, "success": 0.0, "return": r, "eval_episodes": 10, "wall_s": w}
                for s, r, w in zip((2000, 4000, 6000), returns, walls)]
        return {"seed": seed, "metric": "return", "history": hist, "steps": 6000, "cpu": "AMD EPYC", "torch_threads": 1}

    results = {"viva": [run(100, [0, 0, 3.0], [60, 120, 180]), run(101, [0, 1.0, 5.0], [66, 132, 198])],
               "rlpd": [run(100, [0, 0, 0], [30, 60, 90])]}
    rows = ladder_rows(results, [6000, 2000])
    assert [(r["budget"], r["method"]) for r in rows] == [(2000, "viva"), (2000, "rlpd"), (6000, "viva"), (6000, "rlpd")]
    assert rows[2]["mean"] == pytest.approx(4.0) and rows[2]["std"] == pytest.approx(np.std([3.0, 5.0], ddof=1))
    assert rows[2]["wall_min"] == pytest.approx(3.15) and rows[3]["wall_min"] == pytest.approx(1.5)
    write_ladder(results, [2000, 6000], tmp_path, "cog_pickplace", "cmd")
    md = (tmp_path / "ladder.md").read_text()
    assert "| 6000 | viva | 4.00 +- 1.41 | 2 | 10 | 3.1 | AMD EPYC, 1 thread(s) |" in md
    with (tmp_path / "ladder.csv").open() as f:
        assert len(list(csv.reader(f))) == 5
    with pytest.raises(VivaError, match="no evaluation at that env step"):
        ladder_rows(results, [5000])


def test_an_older_resumed_runs_wall_clock_is_not_reported_as_the_whole_run(tmp_path):
    """Runs of older code lack wall_s_complete: a start after step 0 in their log means wall_s counts from the
    resume only, and the table then says '?' rather than a figure too small."""
    from viva_lerobot.rl.sweep import read_run

    for name, starts in (("whole", [0]), ("resumed", [0, 6000])):
        d = tmp_path / name
        d.mkdir()
        (d / "metrics.json").write_text(json.dumps(dict(_run(1, 1.0, 0.0), steps=8000, wall_s=168.5)))
        (d / "log.jsonl").write_text("".join(json.dumps({"event": "start", "step": s}) + "\n" for s in starts))
    whole, resumed = read_run(tmp_path / "whole" / "metrics.json"), read_run(tmp_path / "resumed" / "metrics.json")
    assert whole["wall_s_complete"] and not resumed["wall_s_complete"]
    rows = summarize({"a": [whole], "b": [whole, resumed]})
    assert rows[0]["wall_min"] == pytest.approx(168.5 / 60) and rows[1]["wall_min"] is None
    write_table(rows, tmp_path, "t", "cmd")
    assert "| b |" in (tmp_path / "table.md").read_text() and (tmp_path / "table.md").read_text().rstrip().endswith("| ? |")


@pytest.mark.parametrize("path", sorted(RECIPES.glob("pilot_*.yaml")), ids=lambda p: p.stem)
def test_pilot_recipes_read_every_budget_off_an_evaluation_on_unreported_seeds(path):
    """A pilot ladder runs on seeds >= 100 (never a reported seed), and each budget is an evaluation step of its
    runs with the tables' 10 episodes."""
    import draccus

    from viva_lerobot.rl.config import RLConfig
    from viva_lerobot.rl.evaluation import eval_episodes_at

    cfg = draccus.parse(SweepConfig, config_path=path, args=[])
    assert cfg.ladder and all(s >= 100 for s in cfg.seeds)
    rl = draccus.parse(RLConfig, config_path=RECIPES.parent / cfg.recipe, args=["--output_dir=x", *cfg.overrides])
    assert max(cfg.ladder) == rl.steps and all(eval_episodes_at(rl, b) == 10 for b in cfg.ladder)


def test_a_stopped_sweep_starts_nothing_and_leaves_no_empty_run_folder(tmp_path):
    from viva_lerobot.rl.sweep import _launch, _Runs, run_dir

    cfg = SweepConfig(recipe=Path("recipes/rl_pointmaze_corrupt.yaml"), runs_dir=tmp_path / "runs")
    runs = _Runs()
    runs.stop()
    assert _launch(cfg, "rlpd", 1, 1, runs) is None and not run_dir(cfg, "rlpd", 1).exists()
