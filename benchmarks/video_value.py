"""Value curves of an image ICVF on the shared real videos: leave-one-out, and transfer in miniature.

    python benchmarks/video_value.py                           # leave-one-out on the 4 robot demos (~12 min)
    python benchmarks/video_value.py --held_out='[push_bottle]' # one held-out demo (~3.5 min)
    python benchmarks/video_value.py --transfer=true           # + the pre-training ablation (~10 min more)
    python benchmarks/video_value.py --loo=false --transfer=true --output_dir=runs/vv  # keep models and plots

Prints ONE JSON line (everything else goes to stderr).

Leave-one-out (the paper's value-curve figure on real data): for each robot demo of
`../shared/data/videos/real_robot` in turn, pre-train the image ICVF (recipes/icvf_video_cpu.yaml,
64x64, with the overrides below) on the generic videos and the three other demos, all converted
with `--source.type=video_folder`, then compute V(s_t, g = last frame) along the held-out demo
(`viva_lerobot.video_value.video_value_curve`, the converters' preprocessing) and its rank
correlation with t. Target: >= 0.8 for each held-out choice; the same figure for untrained values
(`untrained_seeds` random initialisations) should be about 0.

Transfer (the paper's pre-training ablation, in miniature): pre-train on the generic videos only,
then fine-tune on 1 or 2 robot demos (two data sizes) with `--value.path` the pre-trained value,
and from scratch with the same number of steps; the figure is the mean rank correlation on the
two demos that no run saw.

Sizing (2 cores shared with other work): the recipe's D4PG encoder (32-64-128-256) costs about
0.35 s a step of batch 64 on one core; `channels` = 16-32-64-64 costs 0.11 s, and 0.05 s at batch
32, with one torch thread (two threads on two busy cores are several times slower). What the
curves need is steps: at 500 steps a held-out demo's curve is still mostly noise (pickplace_melon
-0.78), by 1500-2000 steps it has settled, so the defaults are 2000 steps of batch 32 (about
3 min a held-out demo here, 12 min for all four; `--held_out` picks fewer). Runs are
deterministic: the same command gives the same figures on the same machine.
"""

from __future__ import annotations

import contextlib
import json
import logging
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import draccus
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
VIDEOS = ROOT.parent / "shared" / "data" / "videos"
RECIPE = ROOT / "recipes" / "icvf_video_cpu.yaml"
DEMOS = ("close_drawer", "fold_towel", "pickplace_melon", "push_bottle")
TRANSFER_SIZES = {1: ("close_drawer",), 2: ("close_drawer", "pickplace_melon")}
TRANSFER_EVAL = ("fold_towel", "push_bottle")  # seen by no transfer run

log = logging.getLogger("video_value_bench")


@dataclass
class BenchConfig:
    videos: Path = VIDEOS
    recipe: Path = RECIPE
    output_dir: Path | None = None  # keep datasets, models and curve plots here (default: a temporary folder)
    fps: int = 10  # sampling rate of the conversions and of the curves (a demo is 2 s: 20 frames)
    size: int = 64
    loo: bool = True  # the leave-one-out check
    held_out: list[str] = field(default_factory=lambda: list(DEMOS))
    steps: int = 2000  # pre-training steps of each leave-one-out value
    transfer: bool = False  # the pre-training ablation
    pretrain_steps: int = 2000  # transfer: pre-training on the generic videos
    finetune_steps: int = 1000  # transfer: fine-tuning (and training from scratch) on 1 or 2 demos
    channels: list[int] | None = field(default_factory=lambda: [16, 32, 64, 64])  # None: the recipe's encoder
    batch_size: int | None = 32  # None: the recipe's (64)
    torch_threads: int = 1
    untrained_seeds: int = 10
    seed: int = 0
    target: float = 0.8


class Bench:
    def __init__(self, cfg: BenchConfig, work: Path):
        self.cfg, self.work = cfg, work
        self.roots: dict[str, Path] = {}

    # --- data -------------------------------------------------------------------------------
    def dataset(self, name: str) -> Path:
        """The LeRobot dataset of 'generic' (both generic videos) or of one robot demo, converted once."""
        from viva_lerobot.converters.video_folder import VideoFolderSource
        from viva_lerobot.scripts.convert import ConvertConfig, ConvertDatasetConfig, convert

        if name in self.roots:
            return self.roots[name]
        root = self.work / "data" / name
        if not (root / "meta" / "info.json").exists():
            if name == "generic":
                source = VideoFolderSource(root=self.cfg.videos / "generic")
            else:
                manifest = self.work / "data" / f"{name}.csv"
                manifest.parent.mkdir(parents=True, exist_ok=True)
                manifest.write_text(f"file,task\n{self.video(name)},{name}\n")
                source = VideoFolderSource(manifest=manifest)
            source.fps, source.size, source.num_workers = self.cfg.fps, self.cfg.size, 1
            convert(ConvertConfig(source=source, dataset=ConvertDatasetConfig(repo_id=f"local/{name}", root=root), overwrite=True, progress=False))
        self.roots[name] = root
        return root

    def video(self, demo: str) -> Path:
        return self.cfg.videos / "real_robot" / f"{demo}.mp4"

    # --- training ---------------------------------------------------------------------------
    def train(self, name: str, datasets: list[str], steps: int, init_from: Path | None = None) -> tuple[Path, float]:
        """Train a value on `datasets` with the recipe (and the benchmark's overrides): (final dir, seconds)."""
        from viva_lerobot.icvf.config import TrainConfig
        from viva_lerobot.icvf.trainer import train

        out = self.work / "runs" / name
        if out.exists():
            import shutil

            shutil.rmtree(out)
        args = [f"--output_dir={out}", f"--steps={steps}", f"--save_freq={steps}", "--eval.every=0",
                "--tracker=none", "--num_workers=0", f"--torch_threads={self.cfg.torch_threads}",
                f"--log_freq={max(1, steps // 5)}", f"--seed={self.cfg.seed}",
                f"--dataset.cache_dir={self.work / 'cache'}"]  # the run's own frame cache
        if self.cfg.channels:
            args.append(f"--model.encoder.channels={json.dumps(self.cfg.channels)}")
        if self.cfg.batch_size:
            args.append(f"--optimizer.batch_size={self.cfg.batch_size}")
        if init_from is not None:
            args.append(f"--value.path={init_from}")
        cfg = draccus.parse(config_class=TrainConfig, config_path=str(self.cfg.recipe), args=args)
        cfg.dataset.root = [str(self.dataset(d)) for d in datasets]
        start = time.perf_counter()
        metrics = train(cfg)
        return Path(metrics["final_dir"]), time.perf_counter() - start

    # --- curves -----------------------------------------------------------------------------
    def curve(self, model, demo: str, plot_name: str | None = None) -> float:
        from viva_lerobot import diagnostics as D
        from viva_lerobot.video_value import video_value_curve

        curve = video_value_curve(model, self.video(demo), fps=self.cfg.fps)
        if plot_name is not None and self.cfg.output_dir is not None:
            folder = self.work / "curves"
            folder.mkdir(parents=True, exist_ok=True)
            (folder / f"{plot_name}.json").write_text(json.dumps(curve, indent=2))
            D.plot_curves(folder / f"{plot_name}.png", curve, title=f"{plot_name}: {demo}")
        return round(float(curve["spearman_time"]), 3)

    def untrained(self, model, demo: str) -> list[float]:
        """The same figure for random initialisations of the same architecture."""
        import torch

        from viva_lerobot.icvf.model import ICVFValue

        out = []
        for seed in range(self.cfg.untrained_seeds):
            torch.manual_seed(seed)
            out.append(self.curve(ICVFValue(model.config).eval(), demo))
        return out

    @staticmethod
    def load(final: Path):
        from viva_lerobot.icvf.model import ICVFValue

        return ICVFValue.from_pretrained(final).eval()

    # --- the two checks ---------------------------------------------------------------------
    def leave_one_out(self) -> dict:
        per = {}
        for held in self.cfg.held_out:
            if held not in DEMOS:
                raise SystemExit(f"--held_out: {held!r} is not one of {DEMOS}")
            final, seconds = self.train(f"loo_{held}", ["generic", *[d for d in DEMOS if d != held]], self.cfg.steps)
            model = self.load(final)
            untrained = self.untrained(model, held)
            per[held] = {
                "spearman_time": self.curve(model, held, f"loo_{held}"),
                "untrained_spearman_time_mean": round(float(np.mean(untrained)), 3),
                "untrained_spearman_time": untrained,
                "train_s": round(seconds, 1),
            }
            log.warning("leave-one-out %s: %s", held, per[held])
        rhos = [v["spearman_time"] for v in per.values()]
        return {"held_out": per, "min_spearman_time": min(rhos), "mean_spearman_time": round(float(np.mean(rhos)), 3),
                "untrained_mean": round(float(np.mean([v["untrained_spearman_time_mean"] for v in per.values()])), 3),
                "target": self.cfg.target, "target_met": bool(min(rhos) >= self.cfg.target), "steps": self.cfg.steps}

    def transfer(self) -> dict:
        pre, pre_s = self.train("transfer_pretrain_generic", ["generic"], self.cfg.pretrain_steps)
        pre_model = self.load(pre)
        out: dict = {"pretrain": {"datasets": ["generic"], "steps": self.cfg.pretrain_steps, "train_s": round(pre_s, 1),
                                  "spearman_time": {d: self.curve(pre_model, d) for d in TRANSFER_EVAL}},
                     "finetune_steps": self.cfg.finetune_steps, "eval_demos": list(TRANSFER_EVAL), "sizes": {}}
        for n, demos in TRANSFER_SIZES.items():
            row: dict = {"demos": list(demos), "frames": sum(_frames(self.dataset(d)) for d in demos)}
            for label, init in (("pretrained", pre), ("scratch", None)):
                final, seconds = self.train(f"transfer_{n}demo_{label}", list(demos), self.cfg.finetune_steps, init)
                model = self.load(final)
                per = {d: self.curve(model, d, f"transfer_{n}demo_{label}_{d}") for d in TRANSFER_EVAL}
                row[label] = {"spearman_time": per, "mean": round(float(np.mean(list(per.values()))), 3),
                              "train_s": round(seconds, 1)}
            row["gain_from_pretraining"] = round(row["pretrained"]["mean"] - row["scratch"]["mean"], 3)
            out["sizes"][str(n)] = row
            log.warning("transfer, %d demo(s): %s", n, row)
        return out


def _frames(root: Path) -> int:
    return json.loads((root / "meta" / "info.json").read_text())["total_frames"]


def run(cfg: BenchConfig) -> dict:
    if not (cfg.videos / "real_robot").is_dir() or not (cfg.videos / "generic").is_dir():
        raise SystemExit(f"no videos under {cfg.videos} (the project's ../shared/data/videos)")
    start = time.perf_counter()
    with contextlib.ExitStack() as stack:
        if cfg.output_dir is None:
            work = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="viva-video-value-")))
        else:
            work = Path(cfg.output_dir)
            work.mkdir(parents=True, exist_ok=True)
        bench = Bench(cfg, work)
        result: dict = {"benchmark": "video_value"}
        with contextlib.redirect_stdout(sys.stderr):  # stdout carries only the JSON line
            if cfg.loo:
                result["leave_one_out"] = bench.leave_one_out()
            if cfg.transfer:
                result["transfer"] = bench.transfer()
    result["settings"] = {"recipe": str(cfg.recipe.relative_to(ROOT) if cfg.recipe.is_relative_to(ROOT) else cfg.recipe),
                          "fps": cfg.fps, "size": cfg.size, "channels": cfg.channels,
                          "batch_size": cfg.batch_size,
                          "torch_threads": cfg.torch_threads, "seed": cfg.seed}
    result["wall_s"] = round(time.perf_counter() - start, 1)
    return result


def main(argv: list[str] | None = None) -> None:
    import os

    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    cfg = draccus.parse(config_class=BenchConfig, args=argv)
    print(json.dumps(run(cfg)))


if __name__ == "__main__":
    main()
