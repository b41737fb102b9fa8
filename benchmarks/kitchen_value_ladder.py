"""The Franka Kitchen image values at budget (issue 42, item 1): one long video pre-training and one long fine-tuning
per task, every checkpoint measured before any RL.

    python benchmarks/kitchen_value_ladder.py --tasks='[slide]' --slide_data=DATA_SEED1 --output_dir=DIR \\
        --pretrain_steps=20000 --finetune_steps=30000 --checkpoints=6

The pre-training (the shared videos, `recipes/icvf_video_cpu.yaml` with the kitchen recipe's encoder and batch, as
benchmarks/kitchen_value.py does it) and each task's fine-tuning from its final value (`recipes/icvf_franka_cpu.yaml`)
run once with a checkpoint every steps / checkpoints; every fine-tuning checkpoint is then measured on:

- `spearman_time`: V(o_t, g) against t along held-out expert successes (noisy expert rollouts from reset seeds no
  dataset holds, first frame to success frame), mean over rollouts: docs/results.md's check, target 0.8;
- `v_range`: V at the successes' first and last frames (mean), against what the discount allows, -1 / (1 - gamma):
  a value whose whole task spans a small part of that range gives a small bonus;
- `pose_without_task`: frames with the arm where a held-out success ends but the task's object back at its reset
  position (the cabinet closed), the state the slide pixel agent reached; its V (mean) must be below the end of the
  held-out successes (`pose_below_success`: the share of rollouts whose pose frame is below that rollout's end).

Prints one JSON line and writes `<output_dir>/ladder_<task>.json`, `ladder_<task>.md` and `ladder_<task>.png`.
Finished trainings and measured checkpoints are reused, so the command can be run again to go on.
"""

from __future__ import annotations

import contextlib
import json
import sys
from dataclasses import dataclass, field
from pathlib import Path

import draccus
import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from kitchen_value import ROOT, Bench, BenchConfig  # noqa: E402


@dataclass
class LadderConfig(BenchConfig):
    checkpoints: int = 6  # checkpoints of each fine-tuning run (and of the pre-training)
    tasks: list[str] = field(default_factory=lambda: ["slide"])
    output_dir: Path = ROOT / "outputs" / "kitchen_value_ladder"


def pose_without_task(env, final_qpos: np.ndarray, reset_seed: int) -> np.ndarray:
    """The frame of the arm at `final_qpos` (a held-out success's last state) with the task's object joints put back
    where `env.reset(seed=reset_seed)` has them: the pose without the task done."""
    import mujoco

    env.reset(seed=int(reset_seed))
    closed = env.data.qpos[env.idx].copy()
    env.data.qpos[:] = final_qpos
    env.data.qpos[env.idx] = closed
    env.data.qvel[:] = 0.0
    mujoco.mj_forward(env.model, env.data)
    assert not env.is_success(), "the object back at reset still counts as the task done"
    return env.render()


class LadderBench(Bench):
    def train_ckpt(self, name: str, recipe: Path, dataset: Path, steps: int, init_from: Path | None, extra=()) -> Path:
        """One long run with `checkpoints` checkpoints (the trainer's own, kept); resumes a killed run."""
        from viva_lerobot.icvf.trainer import train

        out = self.work / "runs" / name
        if (out / "final" / "model.safetensors").exists():
            return out
        every = max(1, steps // self.cfg.checkpoints)
        args = [f"--output_dir={out}", f"--steps={steps}", f"--save_freq={every}", "--eval.every=0", "--tracker=none",
                "--num_workers=0", f"--torch_threads={self.cfg.torch_threads}", f"--log_freq={max(1, steps // 50)}",
                f"--seed={self.cfg.seed}", f"--dataset.root={dataset}", f"--dataset.cache_dir={self.work / 'cache'}",
                f"--resume={str((out / 'checkpoints').is_dir()).lower()}", *extra]
        if init_from is not None and not (out / "checkpoints").is_dir():
            args.append(f"--value.path={init_from}")
        train(draccus.parse(config_class=_train_config(), config_path=str(recipe), args=args))
        return out

    def heldout_with_poses(self, task: str, size: int, camera: dict):
        """bench.heldout's goal and successes, plus the pose-without-task frame of each success."""
        from viva_lerobot.envs.kitchen import CabinetExpert, KitchenCabinetEnv, KitchenCamera, rollout

        goal, episodes, drawn = self.heldout(task, size, camera)
        cam = KitchenCamera(lookat=tuple(camera["lookat"]), distance=camera["distance"], azimuth=camera["azimuth"],
                            elevation=camera["elevation"])
        env, expert = KitchenCabinetEnv(task, image_size=size, camera=cam), CabinetExpert(task)
        noise = getattr(self.cfg, f"{task}_heldout_noise")
        poses = []
        try:
            for seed in drawn["reset_seeds"]:
                r = rollout(env, expert, noise, np.random.default_rng([self.cfg.seed, seed]), seed, images=False)
                assert r.success
                poses.append(pose_without_task(env, env.data.qpos.copy(), seed))
        finally:
            env.close()
        return goal, episodes, np.stack(poses), drawn


def measure(model, goal, episodes, poses, discount: float) -> dict:
    from viva_lerobot.diagnostics import spearman

    g = goal[None]
    rhos, starts, ends = [], [], []
    for frames in episodes:
        v = model.value(frames, g).float().cpu().numpy().astype(np.float64)
        rhos.append(spearman(v, np.arange(len(v))))
        starts.append(v[0])
        ends.append(v[-1])
    pose_v = model.value(poses, g).float().cpu().numpy().astype(np.float64)
    return {"spearman_time": round(float(np.mean(rhos)), 3), "spearman_min": round(float(min(rhos)), 3),
            "v_start": round(float(np.mean(starts)), 3), "v_end": round(float(np.mean(ends)), 3),
            "v_span_share": round(float((np.mean(ends) - np.mean(starts)) * (1 - discount)), 3),
            "v_pose": round(float(pose_v.mean()), 3),
            "pose_below_success": round(float(np.mean(pose_v < np.asarray(ends))), 2)}


def _train_config():
    from viva_lerobot.icvf.config import TrainConfig

    return TrainConfig


def run(cfg: LadderConfig) -> dict:
    import torch

    from viva_lerobot.icvf.checkpoint import checkpoints, load_checkpoint

    torch.set_num_threads(cfg.torch_threads)
    bench = LadderBench(cfg)
    work = bench.work
    work.mkdir(parents=True, exist_ok=True)
    roots = {t: bench.kitchen_data(t) for t in cfg.tasks}
    settings = {t: bench.image_settings(r) for t, r in roots.items()}
    size = settings[cfg.tasks[0]][0]
    discount = bench.kitchen_recipe.icvf.discount
    result = {"benchmark": "kitchen_value_ladder", "discount": discount, "tasks": {}}
    with contextlib.redirect_stdout(sys.stderr):
        enc = bench.kitchen_recipe.model.encoder
        pre = bench.train_ckpt(f"video_pretrain_{size}px", cfg.video_recipe, bench.video_data(size), cfg.pretrain_steps,
                               None, [f"--model.encoder.channels={json.dumps(list(enc.channels))}",
                                      f"--optimizer.batch_size={bench.kitchen_recipe.optimizer.batch_size}"])
        for task in cfg.tasks:
            goal, episodes, poses, drawn = bench.heldout_with_poses(task, size, settings[task][1])
            np.save(work / f"goal_{task}.npy", goal)
            np.save(work / f"poses_{task}.npy", poses)
            steps = cfg.finetune_steps or bench.kitchen_recipe.steps
            ft = bench.train_ckpt(f"{task}_video_pretrained_finetuned", cfg.recipe, roots[task], steps, pre / "final")
            cache = work / f"ladder_{task}.json"
            rows = {r["step"]: r for r in (json.loads(cache.read_text())["rows"] if cache.exists() else [])}
            for ckpt in sorted(checkpoints(ft), key=lambda p: int(p.name)):
                step = int(ckpt.name)
                if step in rows:
                    continue
                model = load_checkpoint(ckpt)[1].eval()
                rows[step] = {"step": step, **measure(model, goal, episodes, poses, discount)}
                print(json.dumps({task: rows[step]}), flush=True)
                cache.write_text(json.dumps({"rows": sorted(rows.values(), key=lambda r: r["step"]), "heldout": drawn},
                                            indent=1))
            result["tasks"][task] = {"rows": sorted(rows.values(), key=lambda r: r["step"]), "heldout": drawn,
                                     "finetune_steps": steps}
            _write(work, task, result["tasks"][task], discount, cfg)
    result["settings"] = {"pretrain_steps": cfg.pretrain_steps, "finetune_steps": cfg.finetune_steps,
                          "checkpoints": cfg.checkpoints, "torch_threads": cfg.torch_threads, "frame_size": size}
    return result


def _write(work: Path, task: str, t: dict, discount: float, cfg: LadderConfig) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = t["rows"]
    lines = [f"# Franka Kitchen {task}: the value ladder (video pre-training {cfg.pretrain_steps} steps, fine-tuning "
             f"checkpoints)", "",
             f"V's range allowed by the discount {discount}: [{-1 / (1 - discount):.0f}, 0]. Held-out successes: "
             f"{len(t['heldout']['reset_seeds'])} (reset seeds {t['heldout']['reset_seeds'][0]}...).", "",
             "| fine-tuning step | Spearman along successes (mean / min) | V start -> end (share of the range) | "
             "V pose without task (margin below the end) | pose below the success's end |", "|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['step']:,} | {r['spearman_time']:.3f} / {r['spearman_min']:.3f} | {r['v_start']:.2f} -> "
                     f"{r['v_end']:.2f} ({r['v_span_share']:.2f}) | {r['v_pose']:.2f} ({r['v_end'] - r['v_pose']:+.2f}) | "
                     f"{r['pose_below_success']:.2f} |")
    (work / f"ladder_{task}.md").write_text("\n".join(lines) + "\n")
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    steps = [r["step"] for r in rows]
    axes[0].plot(steps, [r["spearman_time"] for r in rows], "o-")
    axes[0].axhline(0.8, ls="--", c="0.5")
    axes[0].set_title("Spearman of V with t along held-out successes")
    axes[1].plot(steps, [r["v_start"] for r in rows], "o-", label="start of the successes")
    axes[1].plot(steps, [r["v_end"] for r in rows], "o-", label="end of the successes")
    axes[1].plot(steps, [r["v_pose"] for r in rows], "o-", label="pose without the task")
    axes[1].set_title(f"V (the discount allows [{-1 / (1 - discount):.0f}, 0])")
    axes[1].legend(fontsize=7)
    axes[2].plot(steps, [r["pose_below_success"] for r in rows], "o-")
    axes[2].set_ylim(-0.05, 1.05)
    axes[2].set_title("share of rollouts: pose frame below the success's end")
    for ax in axes:
        ax.set_xlabel("fine-tuning step")
        ax.grid(alpha=0.3)
    fig.suptitle(f"Franka Kitchen {task}")
    fig.tight_layout()
    fig.savefig(work / f"ladder_{task}.png", dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    import logging
    import os

    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    os.environ.setdefault("MUJOCO_GL", "egl")
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    print(json.dumps(run(draccus.parse(config_class=LadderConfig, args=argv))))


if __name__ == "__main__":
    main()
