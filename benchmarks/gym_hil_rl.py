"""Issue 43 item 7: does the ViVa reward help LeRobot's own RL? LeRobot 0.6.1's learner and actor (HIL-SERL's SAC, a
state policy) on gym-hil's PandaPickCube-v0, with nobody at the keyboard, once with the env's sparse reward and once
with the ViVa reward step (`viva-hilserl actor --value.path=...`), the learner's offline buffer the recorded
episodes (relabelled with the same reward for the ViVa arm). Success per episode comes from `viva-hilserl
--episode_log` (the env's own reward, whichever reward the learner got).

    python benchmarks/gym_hil_rl.py run --arm=sparse --seed=100 --online_steps=4000 --out=RUNS/sparse/seed100 \
        --dataset=data/gym_hil_pick_splits/train
    python benchmarks/gym_hil_rl.py run --arm=viva --seed=100 --online_steps=4000 --out=RUNS/viva/seed100 \
        --dataset=data/gym_hil_pick_viva --value=runs/value/final --goal_dataset=data/gym_hil_pick_splits/train
    python benchmarks/gym_hil_rl.py table --runs='{sparse: [RUNS/sparse/seed100], viva: [RUNS/viva/seed100]}' \
        --out=results/gym_hil_rl --window=500

`run` writes `train_config.json` (the config of docs/lerobot-rl.md, on the CPU), starts `python -m lerobot.rl.learner`,
then the actor, waits for the actor's `online_steps`, stops the learner (SIGINT, as Ctrl-C) and writes `run.json`
(wall time, the learner's last optimisation step). Both processes run with one thread each, on the cores the caller's
`taskset` gives. `table` draws the success rate over windows of env steps, per arm (mean and each seed), as a PNG,
and writes the table (success in the last window, episodes, env steps, optimisation steps) as markdown and JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import re
import signal
import subprocess
import sys
import time

import numpy as np
import yaml

# The ViVa reward of the arm, as the relabelled offline dataset was made (results/gym_hil_pick/README.md).
VIVA_REWARD = {"goal_episode": 0, "beta": 0.5, "reward_form": "potential", "gamma": 0.99}


def train_config(args, dataset: pathlib.Path, out: pathlib.Path) -> dict:
    stats = json.loads((dataset / "meta" / "stats.json").read_text())
    info = json.loads((dataset / "meta" / "info.json").read_text())
    state_dim = info["features"]["observation.state"]["shape"][0]
    return {
        "output_dir": str(out / "learner"),
        "job_name": f"gym_hil_{args.arm}_{args.seed}",
        "seed": args.seed,
        "batch_size": args.batch_size,
        "log_freq": 100,
        "save_checkpoint": False,
        "dataset": {"repo_id": f"local/{dataset.name}", "root": str(dataset)},
        "env": {
            "type": "gym_manipulator", "name": "gym_hil", "task": "PandaPickCube-v0", "fps": 10,
            "processor": {"control_mode": "gamepad", "gripper": {"use_gripper": True, "gripper_penalty": -0.02}},
            "features": {"observation.state": {"type": "STATE", "shape": [state_dim]},
                         "action": {"type": "ACTION", "shape": [3]}},
            "features_map": {"observation.state": "observation.state", "action": "action"},
        },
        "policy": {
            "type": "gaussian_actor", "device": "cpu", "storage_device": "cpu", "push_to_hub": False,
            "num_discrete_actions": 3,
            "online_steps": args.online_steps, "online_step_before_learning": 100,
            "online_buffer_capacity": max(args.online_steps, 1000), "offline_buffer_capacity": 100000,
            "input_features": {"observation.state": {"type": "STATE", "shape": [state_dim]}},
            "output_features": {"action": {"type": "ACTION", "shape": [3]}},
            "dataset_stats": {"observation.state": {"min": stats["observation.state"]["min"],
                                                    "max": stats["observation.state"]["max"]},
                              "action": {"min": [-1.0, -1.0, -1.0], "max": [1.0, 1.0, 1.0]}},
            "actor_learner_config": {"learner_host": "127.0.0.1", "learner_port": args.port},
            "concurrency": {"actor": "threads", "learner": "threads"},
        },
        "algorithm": {"type": "sac", "discount": VIVA_REWARD["gamma"]},
    }


def run(args) -> None:
    out = pathlib.Path(args.out).resolve()
    dataset = pathlib.Path(args.dataset).resolve()
    if (out / "run.json").exists():
        print(f"{out}: already done (run.json)")
        return
    if (out / "learner").exists() or (out / "episodes.jsonl").exists():
        sys.exit(f"{out}: a run was started here and not finished; remove the folder to run it again")
    out.mkdir(parents=True, exist_ok=True)
    config = out / "train_config.json"
    config.write_text(json.dumps(train_config(args, dataset, out), indent=1))
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    bin_dir = pathlib.Path(sys.executable).parent
    learner_cmd = [sys.executable, "-m", "lerobot.rl.learner", f"--config_path={config}"]
    actor_cmd = [str(bin_dir / "viva-hilserl"), "actor", f"--config_path={config}", f"--output_dir={out / 'actor'}",
                 f"--episode_log={out / 'episodes.jsonl'}"]
    if args.arm == "viva":
        goal = pathlib.Path(args.goal_dataset).resolve()
        actor_cmd += [f"--value.path={pathlib.Path(args.value).resolve()}", f"--viva_reward.goal_dataset_root={goal}"]
        actor_cmd += [f"--viva_reward.{k}={v}" for k, v in VIVA_REWARD.items()]
    start = time.monotonic()
    with open(out / "learner.log", "w") as learner_log, open(out / "actor.log", "w") as actor_log:
        learner = subprocess.Popen(learner_cmd, stdout=learner_log, stderr=subprocess.STDOUT, env=env, cwd=out)
        try:
            time.sleep(5)  # the actor retries its connection; this only saves it the first tries
            actor = subprocess.run(actor_cmd, stdout=actor_log, stderr=subprocess.STDOUT, env=env, cwd=out,
                                   check=False)
        finally:
            learner.send_signal(signal.SIGINT)
            try:
                learner.wait(timeout=60)
            except subprocess.TimeoutExpired:
                learner.kill()
    wall = time.monotonic() - start
    steps = re.findall(r"Number of optimization step: (\d+)", (out / "learner.log").read_text())
    record = {"arm": args.arm, "seed": args.seed, "online_steps": args.online_steps, "wall_s": round(wall, 1),
              "actor_rc": actor.returncode, "optimization_steps": int(steps[-1]) if steps else 0,
              "learner_cmd": learner_cmd, "actor_cmd": actor_cmd}
    if actor.returncode != 0:
        sys.exit(f"{out}: the actor stopped with {actor.returncode}; see {out / 'actor.log'}")
    (out / "run.json").write_text(json.dumps(record, indent=1))
    print(json.dumps(record))


def episodes(run_dir: pathlib.Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "episodes.jsonl").read_text().splitlines() if line.strip()]


def run_record(run_dir: pathlib.Path) -> dict:
    """run.json of a finished run; for one still going (or killed), what its config and logs say so far."""
    if (run_dir / "run.json").exists():
        return {**json.loads((run_dir / "run.json").read_text()), "finished": True}
    cfg = json.loads((run_dir / "train_config.json").read_text())
    log = run_dir / "learner.log"
    steps = re.findall(r"Number of optimization step: (\d+)", log.read_text()) if log.exists() else []
    return {"seed": cfg["seed"], "online_steps": cfg["policy"]["online_steps"], "wall_s": None, "finished": False,
            "optimization_steps": int(steps[-1]) if steps else 0}


def success_curve(eps: list[dict], window: int, total: int) -> tuple[np.ndarray, np.ndarray]:
    """(window ends, success rate of the episodes that ended in each window; NaN where none ended)."""
    ends = np.arange(window, total + 1, window)
    steps = np.array([e["env_steps"] for e in eps])
    succ = np.array([e["success"] for e in eps], dtype=float)
    rate = np.array([succ[(steps > end - window) & (steps <= end)].mean() if ((steps > end - window) &
                     (steps <= end)).any() else np.nan for end in ends])
    return ends, rate


def table(args) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = yaml.safe_load(args.runs)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows, summary = [], {}
    fig, ax = plt.subplots(figsize=(6, 3.6))
    for color, (arm, dirs) in zip(("C0", "C1", "C2", "C3"), runs.items()):
        curves, finals = [], []
        for d in dirs:
            d = pathlib.Path(d)
            eps, record = episodes(d), run_record(d)
            done_steps = record["online_steps"] if record["finished"] else (eps[-1]["env_steps"] if eps else 0)
            ends, rate = success_curve(eps, args.window, record["online_steps"])  # NaN past an unfinished run's end
            curves.append(rate)
            finite = rate[np.isfinite(rate)]
            finals.append(finite[-1] if len(finite) else np.nan)
            ax.plot(ends, rate, color=color, alpha=0.3, lw=1, marker=".")
            rows.append({"arm": arm, "seed": record["seed"], "episodes": len(eps),
                         "successes": int(sum(e["success"] for e in eps)),
                         "env_steps": done_steps if record["finished"] else f"{done_steps} of {record['online_steps']}",
                         "optimization_steps": record["optimization_steps"], "wall_s": record["wall_s"],
                         "last_window_success": None if np.isnan(finals[-1]) else round(float(finals[-1]), 3)})
        mean = np.nanmean(np.array(curves), axis=0)
        ax.plot(ends, mean, color=color, lw=2, marker="o", label=f"{arm} ({len(dirs)} seed{'s' * (len(dirs) > 1)})")
        f = np.array(finals, dtype=float)
        summary[arm] = {"seeds": len(dirs), "last_window_success_mean": round(float(np.nanmean(f)), 3),
                        "last_window_success_std": round(float(np.nanstd(f, ddof=1)), 3) if len(f) > 1 else None}
    ax.set_xlabel(f"env steps (episodes ending in each {args.window}-step window)")
    ax.set_ylabel("success rate")
    ax.set_ylim(-0.05, 1.05)
    ax.set_title("gym-hil PandaPickCube-v0, LeRobot's SAC", fontsize=10)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "success_curves.png", dpi=120)
    head = ["arm", "seed", "episodes", "successes", "env_steps", "optimization_steps", "wall_s", "last_window_success"]
    md = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    md += ["| " + " | ".join(str(r[h]) for h in head) + " |" for r in rows]
    (out / "table.md").write_text("\n".join(md) + "\n")
    (out / "table.json").write_text(json.dumps({"window": args.window, "runs": rows, "summary": summary}, indent=1))
    print("\n".join(md))
    print(json.dumps(summary))


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--arm", choices=("sparse", "viva"), required=True)
    r.add_argument("--seed", type=int, required=True)
    r.add_argument("--online_steps", type=int, required=True)
    r.add_argument("--out", required=True)
    r.add_argument("--dataset", required=True, help="the learner's offline dataset (relabelled for the viva arm)")
    r.add_argument("--value", help="viva arm: the value's final/ folder")
    r.add_argument("--goal_dataset", help="viva arm: the dataset whose episode 0 ends at the goal")
    r.add_argument("--batch_size", type=int, default=256)
    r.add_argument("--port", type=int, default=50051)
    t = sub.add_parser("table")
    t.add_argument("--runs", required=True, help="YAML: {arm: [run folders]}")
    t.add_argument("--out", required=True)
    t.add_argument("--window", type=int, default=500)
    args = ap.parse_args(argv)
    if args.cmd == "run":
        if args.arm == "viva" and not (args.value and args.goal_dataset):
            ap.error("--arm=viva needs --value and --goal_dataset")
        run(args)
    else:
        table(args)


if __name__ == "__main__":
    main()
