"""Value curves of the Franka Kitchen image ICVF: with and without video pre-training.

    python benchmarks/kitchen_value.py                 # both tasks (~30 min on the 2 CPU cores, see docs/results.md)
    python benchmarks/kitchen_value.py --tasks='[hinge]' --finetune_steps=1000   # quicker
    python benchmarks/kitchen_value.py --output_dir=outputs/kitchen_value        # (the default) keeps everything

Needs the failure datasets of the data recipes (`viva-convert --config_path=recipes/data_franka_hinge.yaml`,
and `..._slide.yaml`; `--hinge_data` / `--slide_data` point elsewhere). Prints ONE JSON line (all
else goes to stderr); writes `<output_dir>/value_figures.json` and per task `curves_<task>.png` and
`curves_<task>.json`.

What it does, per the method (pre-train on video, fine-tune on the task's failures):
1. Pre-training: the shared videos (`../shared/data/videos`, converted with `--source.type=video_folder`
   at the kitchen data's frame size) and `recipes/icvf_video_cpu.yaml` with the kitchen recipe's
   encoder and batch size (so the two share one architecture).
2. Per task, two values with `recipes/icvf_franka_cpu.yaml` on the task's failures: fine-tuned from the
   video value (`--value.path`), and from scratch (no video pre-training), the same number of steps.
3. Held-out expert successes, never in any training data (the datasets hold failures only): the goal
   image g is the success frame (the observation after the step that opened the cabinet) of a
   noiseless expert rollout from reset seed `goal_seed`; the evaluation rollouts are `heldout` expert
   rollouts with a little action noise (`<task>_heldout_noise`) from reset seeds `heldout_seed`,
   `heldout_seed + 1`, ..., kept if they succeed, each observed from its first frame to its success
   frame. Figure: the rank correlation (Spearman) of V(o_t, g) with t per rollout, averaged over the
   rollouts; target 0.8 per task. Also for the video value alone and for untrained values.
Images are rendered exactly as the datasets' (`KitchenRenderer`, the datasets' camera and size).
Runs reuse finished training runs in `<output_dir>/runs` (`--retrain=true` starts them again).
"""

from __future__ import annotations

import contextlib
import json
import logging
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import draccus
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
VIDEOS = ROOT.parent / "shared" / "data" / "videos"

log = logging.getLogger("kitchen_value_bench")


@dataclass
class BenchConfig:
    tasks: list[str] = field(default_factory=lambda: ["hinge", "slide"])
    hinge_data: Path = ROOT / "outputs" / "data" / "franka_hinge"
    slide_data: Path = ROOT / "outputs" / "data" / "franka_slide"
    videos: Path = VIDEOS
    video_recipe: Path = ROOT / "recipes" / "icvf_video_cpu.yaml"
    recipe: Path = ROOT / "recipes" / "icvf_franka_cpu.yaml"
    output_dir: Path = ROOT / "outputs" / "kitchen_value"
    video_fps: int = 10  # sampling rate of the pre-training videos
    pretrain_steps: int = 2000
    finetune_steps: int | None = None  # None: the kitchen recipe's
    heldout: int = 10  # held-out expert successes per task
    hinge_heldout_noise: float = 0.1
    slide_heldout_noise: float = 0.3
    heldout_seed: int = 2_000_000  # reset seeds of the held-out rollouts (the converter's come from SeedSequence)
    goal_seed: int = 1_999_999
    untrained_seeds: int = 5
    seed: int = 0
    torch_threads: int = 1
    retrain: bool = False
    target: float = 0.8


class Bench:
    def __init__(self, cfg: BenchConfig):
        self.cfg = cfg
        self.work = Path(cfg.output_dir)
        self.kitchen_recipe = draccus.parse(config_class=_train_config(), config_path=str(cfg.recipe), args=[])

    # --- data -------------------------------------------------------------------------------
    def kitchen_data(self, task: str) -> Path:
        root = Path(getattr(self.cfg, f"{task}_data"))
        if not (root / "meta" / "info.json").exists():
            raise SystemExit(f"no {task} failure dataset at {root}: make it with "
                             f"`viva-convert --config_path=recipes/data_franka_{task}.yaml` (or set --{task}_data)")
        return root

    @staticmethod
    def image_settings(root: Path) -> tuple[int, dict]:
        from viva_lerobot.data.card import read_viva_meta

        images = read_viva_meta(root).get("extra", {}).get("images")
        if not images:
            raise SystemExit(f"{root} has no images (made with --source.image_size=0?)")
        return int(images["size"]), images["camera"]

    def video_data(self, size: int) -> Path:
        from viva_lerobot.converters.video_folder import VideoFolderSource
        from viva_lerobot.scripts.convert import ConvertConfig, ConvertDatasetConfig, convert

        root = self.work / "data" / f"videos_{size}px_{self.cfg.video_fps}fps"
        if not (root / "meta" / "info.json").exists():
            source = VideoFolderSource(root=self.cfg.videos)
            source.fps, source.size, source.num_workers = self.cfg.video_fps, size, 1
            convert(ConvertConfig(source=source, dataset=ConvertDatasetConfig(repo_id="local/shared_videos", root=root), overwrite=True,
                                  progress=False))
        return root

    # --- training ---------------------------------------------------------------------------
    def train(self, name: str, recipe: Path, dataset: Path, steps: int, init_from: Path | None = None,
              extra: list[str] = ()) -> tuple[Path, float]:
        from viva_lerobot.icvf.trainer import train

        out = self.work / "runs" / name
        if (out / "final" / "model.safetensors").exists() and not self.cfg.retrain:
            log.warning("reusing %s", out / "final")
            return out / "final", json.loads((out / "metrics.json").read_text()).get("wall_time_s", 0.0)
        shutil.rmtree(out, ignore_errors=True)
        args = [f"--output_dir={out}", f"--steps={steps}", f"--save_freq={steps}", "--eval.every=0",
                "--tracker=none", "--num_workers=0", f"--torch_threads={self.cfg.torch_threads}",
                f"--log_freq={max(1, steps // 10)}", f"--seed={self.cfg.seed}",
                f"--dataset.root={dataset}", f"--dataset.cache_dir={self.work / 'cache'}", *extra]
        if init_from is not None:
            args.append(f"--value.path={init_from}")
        cfg = draccus.parse(config_class=_train_config(), config_path=str(recipe), args=args)
        start = time.perf_counter()
        metrics = train(cfg)
        return Path(metrics["final_dir"]), time.perf_counter() - start

    def pretrain(self, size: int) -> tuple[Path, float]:
        enc = self.kitchen_recipe.model.encoder
        extra = [f"--model.encoder.channels={json.dumps(list(enc.channels))}",
                 f"--optimizer.batch_size={self.kitchen_recipe.optimizer.batch_size}"]
        return self.train(f"video_pretrain_{size}px", self.cfg.video_recipe, self.video_data(size),
                          self.cfg.pretrain_steps, extra=extra)

    # --- held-out expert successes ----------------------------------------------------------
    def heldout(self, task: str, size: int, camera: dict) -> tuple[np.ndarray, list[np.ndarray], dict]:
        """(goal image, [frames of each held-out success, first to success frame], what was drawn)."""
        from viva_lerobot.envs.kitchen import CabinetExpert, KitchenCabinetEnv, KitchenCamera, rollout

        cam = KitchenCamera(lookat=tuple(camera["lookat"]), distance=camera["distance"], azimuth=camera["azimuth"],
                            elevation=camera["elevation"])
        env, expert = KitchenCabinetEnv(task, image_size=size, camera=cam), CabinetExpert(task)
        noise = getattr(self.cfg, f"{task}_heldout_noise")
        try:
            g = rollout(env, expert, 0.0, np.random.default_rng(0), self.cfg.goal_seed)
            if not g.success:
                raise SystemExit(f"{task}: the noiseless expert failed from reset seed {self.cfg.goal_seed}")
            episodes, seeds, tried = [], [], 0
            while len(episodes) < self.cfg.heldout:
                if tried >= 5 * self.cfg.heldout:
                    raise SystemExit(f"{task}: only {len(episodes)} successes in {tried} held-out rollouts at noise "
                                     f"{noise}: lower --{task}_heldout_noise")
                seed = self.cfg.heldout_seed + tried
                r = rollout(env, expert, noise, np.random.default_rng([self.cfg.seed, seed]), seed)
                tried += 1
                if r.success:
                    episodes.append(np.concatenate([r.images, r.final_image[None]]))
                    seeds.append(seed)
        finally:
            env.close()
        info = {"goal_reset_seed": self.cfg.goal_seed, "goal_steps": len(g), "noise": noise, "reset_seeds": seeds,
                "attempts": tried, "lengths": [len(e) for e in episodes]}
        return g.final_image, episodes, info

    # --- figures ----------------------------------------------------------------------------
    @staticmethod
    def curves(model, goal: np.ndarray, episodes: list[np.ndarray]) -> dict:
        from viva_lerobot.diagnostics import spearman

        values, rhos = [], []
        for frames in episodes:
            v = model.value(frames, goal[None]).float().cpu().numpy().astype(np.float64)
            values.append(v.tolist())
            rhos.append(round(spearman(v, np.arange(len(v))), 3))
        return {"spearman_time": rhos, "mean": round(float(np.mean(rhos)), 3), "min": float(min(rhos)),
                "values": values}

    def untrained(self, model_config, goal, episodes) -> float:
        import torch

        from viva_lerobot.icvf.model import ICVFValue

        out = []
        for s in range(self.cfg.untrained_seeds):
            torch.manual_seed(s)
            out.append(self.curves(ICVFValue(model_config).eval(), goal, episodes)["mean"])
        return round(float(np.mean(out)), 3)


def _shown(path: Path) -> str:
    """A path as the figures show it: relative to the project when inside it."""
    path = Path(path).resolve()
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def _train_config():
    from viva_lerobot.icvf.config import TrainConfig

    return TrainConfig


def plot(path: Path, task: str, per_model: dict, goal: np.ndarray) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(per_model)
    fig, axes = plt.subplots(1, len(names) + 1, figsize=(4 * len(names) + 2.5, 3.4),
                             gridspec_kw={"width_ratios": [1] * len(names) + [0.6]})
    for ax, name in zip(axes, names):
        c = per_model[name]
        for v in c["values"]:
            ax.plot(v, lw=1, alpha=0.8)
        ax.set_title(f"{name}\nmean Spearman {c['mean']:.2f}", fontsize=9)
        ax.set_xlabel("t (the last frame is the success frame)")
    axes[0].set_ylabel("V(o_t, goal)")
    axes[-1].imshow(goal)
    axes[-1].set_title("goal image", fontsize=9)
    axes[-1].axis("off")
    fig.suptitle(f"Franka Kitchen {task}: V along held-out expert successes")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(cfg: BenchConfig) -> dict:
    from viva_lerobot.icvf.model import ICVFValue

    bench = Bench(cfg)
    start = time.perf_counter()
    work = bench.work
    work.mkdir(parents=True, exist_ok=True)
    roots = {t: bench.kitchen_data(t) for t in cfg.tasks}
    settings = {t: bench.image_settings(r) for t, r in roots.items()}
    sizes = {s for s, _ in settings.values()}
    if len(sizes) != 1:
        raise SystemExit(f"the task datasets have different frame sizes {sizes}: one pre-trained value reads one size")
    size = sizes.pop()
    steps = cfg.finetune_steps or bench.kitchen_recipe.steps
    result: dict = {"benchmark": "kitchen_value", "target": cfg.target, "tasks": {}}
    with contextlib.redirect_stdout(sys.stderr):  # stdout carries only the JSON line
        pre, pre_s = bench.pretrain(size)
        video_model = ICVFValue.from_pretrained(pre).eval()
        result["pretrain"] = {"dataset": _shown(bench.video_data(size)), "steps": cfg.pretrain_steps,
                              "train_s": round(pre_s, 1)}
        for task in cfg.tasks:
            goal, episodes, drawn = bench.heldout(task, size, settings[task][1])
            np.save(work / f"goal_{task}.npy", goal)  # the RL recipes' --goal.file (held out of all training data)
            runs = {}
            for label, init in (("video_pretrained_finetuned", pre), ("scratch", None)):
                final, secs = bench.train(f"{task}_{label}", cfg.recipe, roots[task], steps, init)
                runs[label] = (ICVFValue.from_pretrained(final).eval(), secs)
            per_model = {"video only (no kitchen data)": bench.curves(video_model, goal, episodes)}
            per_model["video pre-trained + fine-tuned"] = bench.curves(runs["video_pretrained_finetuned"][0], goal,
                                                                       episodes)
            per_model["kitchen failures only (no video)"] = bench.curves(runs["scratch"][0], goal, episodes)
            plot(work / f"curves_{task}.png", task, per_model, goal)
            (work / f"curves_{task}.json").write_text(json.dumps({"heldout": drawn, "curves": per_model}, indent=1))
            ft, sc = per_model["video pre-trained + fine-tuned"], per_model["kitchen failures only (no video)"]
            result["tasks"][task] = {
                "dataset": _shown(roots[task]), "finetune_steps": steps,
                "with_video_pretraining": {"mean_spearman": ft["mean"], "per_rollout": ft["spearman_time"],
                                           "train_s": round(runs["video_pretrained_finetuned"][1], 1)},
                "without_video_pretraining": {"mean_spearman": sc["mean"], "per_rollout": sc["spearman_time"],
                                              "train_s": round(runs["scratch"][1], 1)},
                "video_only_mean_spearman": per_model["video only (no kitchen data)"]["mean"],
                "untrained_mean_spearman": bench.untrained(video_model.config, goal, episodes),
                "target_met_with_pretraining": bool(ft["mean"] >= cfg.target),
                "target_met_without_pretraining": bool(sc["mean"] >= cfg.target),
                "heldout": {k: v for k, v in drawn.items()},
            }
            log.warning("%s: %s", task, {k: v for k, v in result["tasks"][task].items() if k != "heldout"})
    result["settings"] = {"recipe": _shown(cfg.recipe),
                          "video_recipe": str(cfg.video_recipe.name), "frame_size": size, "video_fps": cfg.video_fps,
                          "pretrain_steps": cfg.pretrain_steps, "torch_threads": cfg.torch_threads, "seed": cfg.seed}
    result["wall_s"] = round(time.perf_counter() - start, 1)
    (work / "value_figures.json").write_text(json.dumps(result, indent=1))
    return result


def main(argv: list[str] | None = None) -> None:
    import os

    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    os.environ.setdefault("MUJOCO_GL", "egl")
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    cfg = draccus.parse(config_class=BenchConfig, args=argv)
    print(json.dumps(run(cfg)))


if __name__ == "__main__":
    main()
