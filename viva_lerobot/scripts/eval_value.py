"""`viva-eval-value`: diagnostics of a trained value on a dataset (or a video).

    viva-eval-value --value.path=runs/icvf/final --dataset.root=data/pm --output_dir=runs/icvf/eval

Writes `value_metrics.json` (for mazes `spearman_all` and `spearman_removed`), `value_heatmap.png`
(mazes) and `value_curves.png` (V along an episode for goals at its start, middle and end).
Metrics it cannot compute are listed with the reason under `not_computed` (and printed): a
dataset without usable `meta/viva.json` (e.g. merged by lerobot-edit-dataset), not a maze,
merged parts from different mazes, an image value, no corruption. With `--video=FILE`:
`value_curve.json`, `value_curve.png` and `value_video.mp4` (the frames beside the curve).
Each run adds its metrics and figures to the value's model card (`<value.path>/README.md`).
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from viva_lerobot import features as F
from viva_lerobot.device import resolve_device
from viva_lerobot.errors import VivaError
from viva_lerobot.refs import DatasetRef, ValueRef
from viva_lerobot.scripts import cli

log = logging.getLogger(__name__)


NAME = "viva-eval-value"

@dataclass
class EvalValueConfig:
    value: ValueRef = field(default_factory=ValueRef)  # a folder written by viva-train (<output_dir>/final)
    dataset: DatasetRef = field(default_factory=DatasetRef)
    output_dir: Path = Path("outputs/eval_value")
    obs_key: str | None = None  # default: the model's observation key
    goal: list[float] | None = None  # heatmap goal xy; default: the corruption goal (or the eval goal)
    num_pairs: int = 4000
    episodes: list[int] = field(default_factory=lambda: [0])  # episodes to draw value curves for
    video: Path | None = None  # a video file: the value curve toward its last frame (image values)
    # Video preprocessing; None: what the value's training data used (its dataset card), else the
    # converters' defaults. goal_index: the goal frame among the sampled frames (negative: from the end).
    video_fps: float | None = None
    video_resize_short: int | None = None
    video_crop: int | None = None
    video_goal_index: int | None = None
    seed: int = 0
    device: str | None = None  # None: the GPU when there is one (cuda, else mps), else cpu (viva_lerobot.device)

    def __post_init__(self):
        self.device = resolve_device(self.device)


def load_value(model_dir: Path, device: str = "cpu"):
    from viva_lerobot.icvf.model import ICVFValue

    if model_dir is None:
        raise VivaError("--value.path is required (a folder written by viva-train, e.g. <output_dir>/final)")
    model_dir = Path(model_dir)
    if not (model_dir / "config.json").exists():
        raise VivaError(f"{model_dir}: not a saved value (no config.json); viva-train writes <output_dir>/final")
    return ICVFValue.from_pretrained(model_dir).to(device).eval()


def value_fn_of(model, batch: int = 4096):
    return lambda s, g: model.value(s, g, batch_size=batch).float().cpu().numpy()


def maze_metrics_problem(root: Path, meta: dict, obs_key: str) -> tuple[str | None, str | None]:
    """Why the maze metrics cannot be computed on this dataset: (for spearman_all and the heatmap,
    for spearman_removed); None where they can."""
    from viva_lerobot.data.merge import meta_problem

    problem = meta_problem(root, meta)
    if problem is not None:
        return problem, problem
    extra = meta.get("extra", {})
    conflicts = meta.get("extra_conflicts", {})
    if "maze" not in extra:
        why = (f"the merged parts do not share one maze (extra.maze: {conflicts['maze']})" if "maze" in conflicts
               else f"{root} is not a maze dataset (its meta/viva.json has no maze section)")
        return why, why
    if obs_key != F.OBS_STATE:
        why = f"the value reads {obs_key!r}; the maze metrics compare states ({F.OBS_STATE!r}) with the true distance"
        return why, why
    if "corruption" not in extra:
        return None, (f"the parts were corrupted differently (extra.corruption: {conflicts['corruption']})"
                      if "corruption" in conflicts else "the dataset was not corrupted: there is no removed region")
    return None, None


def _update_card(model_dir: Path, *args, **kwargs) -> None:
    """Add this evaluation to the value's model card; a folder we may not write keeps its card."""
    from viva_lerobot.icvf.card import update_card

    try:
        update_card(model_dir, *args, **kwargs)
    except OSError as e:
        log.warning("could not update the model card in %s (%s); the metrics are in --output_dir", model_dir, e)


def evaluate(cfg: EvalValueConfig) -> dict:
    from viva_lerobot import diagnostics as D
    from viva_lerobot.data.index import EpisodeIndex
    from viva_lerobot.outputs import check_output_dir, record_outputs, write_atomic

    model_dir = Path(cfg.value.path) if cfg.value.path is not None else None
    # Checked before any work (viva_lerobot/outputs.py): outside the value and the dataset, and no file there that
    # a viva command did not write.
    files = ["value_metrics.json", "value_heatmap.png", "value_curve.png", "value_video.mp4", "value_curve.json",
             *(f"value_curves_ep{e}.png" for e in cfg.episodes)]
    out_dir = check_output_dir(cfg.output_dir, "--output_dir", files, NAME,
                               inputs={"value": model_dir, "dataset": cfg.dataset.root, "video": cfg.video})
    model = load_value(model_dir, cfg.device)
    out_dir.mkdir(parents=True, exist_ok=True)
    value_fn = value_fn_of(model)
    metrics: dict = {"model_dir": str(model_dir)}
    if cfg.video is not None:
        from viva_lerobot.curve_video import write_value_video
        from viva_lerobot.provenance import file_sha256
        from viva_lerobot.value_curve import video_value_curve

        curve = video_value_curve(model, Path(cfg.video), fps=cfg.video_fps, resize_short=cfg.video_resize_short,
                                  crop=cfg.video_crop, goal_index=cfg.video_goal_index, return_frames=True)
        frames = curve.pop("frames")
        D.plot_curves(out_dir / "value_curve.png", curve, title=f"{Path(cfg.video).name}")
        video = write_value_video(out_dir / "value_video.mp4", frames, curve["curves"]["end"]["values"],
                                  fps=curve["preprocessing"]["fps"], title=f"{Path(cfg.video).name}: V(s_t, last frame)",
                                  goal_index=curve["goal_frame"])
        metrics.update({"video": str(cfg.video), "spearman_time": curve["spearman_time"], "value_video": video,
                        "curve": curve})
        write_atomic(out_dir / "value_curve.json", json.dumps(metrics, indent=2))
        record_outputs(out_dir, NAME, [f for f in files if (out_dir / f).exists()])
        _update_card(model_dir, f"video {Path(cfg.video).name}", {"spearman_time": curve["spearman_time"]},
                     [out_dir / "value_curve.png"],
                     evaluated_on={"video": str(cfg.video), "sha256": file_sha256(cfg.video)})
        print(f"value curve of {cfg.video}: spearman_time = {curve['spearman_time']:.3f} -> {out_dir} "
              f"(value_video.mp4: {video['frames']} frames)")
        return metrics
    if cfg.dataset.root is None:
        raise VivaError("--dataset.root (or --video) is required")
    obs_key = cfg.obs_key or getattr(model.config, "obs_key", None) or F.OBS_STATE
    index = EpisodeIndex([cfg.dataset.root], repo_ids=[cfg.dataset.repo_id] if cfg.dataset.repo_id else None,
                         keys=[obs_key])
    meta = index.metas[0]
    extra = meta.get("extra", {})
    why_all, why_removed = maze_metrics_problem(Path(cfg.dataset.root), meta, obs_key)
    not_computed = {}
    if why_all is None:
        frame = D.MazeFrame.from_meta(extra)
        corr = extra.get("corruption")
        states = index.get(obs_key, np.arange(index.num_frames))
        metrics.update(D.maze_value_metrics(value_fn, states, frame, corr, cfg.num_pairs, cfg.seed))
        goal = np.asarray(cfg.goal, np.float64) if cfg.goal is not None else D.default_goal(extra, frame)
        V, dist, extent = D.heatmap_arrays(value_fn, states, frame, goal, seed=cfg.seed)
        removed = (frame.to_gym(np.asarray(corr["goal"])), corr["radius"]) if corr else None
        D.plot_heatmap(out_dir / "value_heatmap.png", V, dist, extent, frame.to_gym(goal), removed,
                       title=f"{extra['maze']} maze, goal {np.round(goal, 2).tolist()}: "
                             f"spearman all {metrics['spearman_all']:.2f}"
                             + (f", removed {metrics['spearman_removed']:.2f}" if corr else ""))
        metrics["heatmap_goal"] = goal.tolist()
    else:
        not_computed.update({"spearman_all": why_all, "value_heatmap.png": why_all})
    if why_removed is not None:
        not_computed["spearman_removed"] = why_removed
    curves = {}
    for e in cfg.episodes:
        if not 0 <= e < index.num_episodes:
            raise VivaError(f"{cfg.dataset.root}: episode {e} out of range (0..{index.num_episodes - 1})")
        obs = index.get(obs_key, np.arange(index.ep_start[e], index.ep_end[e]))
        curves[e] = D.episode_curves(value_fn, obs)
        D.plot_curves(out_dir / f"value_curves_ep{e}.png", curves[e], title=f"episode {e}")
    metrics["episodes"] = {str(e): {"spearman": c["spearman"], "length": c["length"]} for e, c in curves.items()}
    metrics["spearman_time"] = float(np.mean([c["spearman_time"] for c in curves.values()]))
    metrics["not_computed"] = not_computed
    write_atomic(out_dir / "value_metrics.json", json.dumps(metrics, indent=2))
    record_outputs(out_dir, NAME, [f for f in files if (out_dir / f).exists()])
    part = index.parts[0]
    figures = [out_dir / "value_heatmap.png"] * (why_all is None) + [out_dir / f"value_curves_ep{e}.png" for e in curves]
    card_keys = ("spearman", "greedy_eval_goal", "greedy_random_goals")
    _update_card(model_dir, f"dataset {part.repo_id}",
                 {k: v for k, v in metrics.items() if k.startswith(card_keys) and isinstance(v, (int, float))},
                 figures, not_computed,
                 evaluated_on={"repo_id": part.repo_id, "root": str(part.root), "fingerprint": part.fingerprint})
    summary = {k: round(v, 3) for k, v in metrics.items() if k.startswith(card_keys) and isinstance(v, (int, float))}
    print(f"value metrics -> {out_dir / 'value_metrics.json'}: {summary}")
    if "false_peaks" in metrics:
        print(f"  greedy ascent of V over the {metrics['greedy_cells']} cells: reaches the evaluation goal from "
              f"{metrics['greedy_eval_goal']:.0%} of them, {metrics['greedy_random_goal_count']} random goals from "
              f"{metrics['greedy_random_goals']:.0%}; false peaks at {metrics['false_peaks']}")
    for k, why in not_computed.items():
        print(f"  not computed: {k}: {why}")
    return metrics


def main(argv: list[str] | None = None) -> None:
    cli.run(NAME, EvalValueConfig, evaluate, argv)


if __name__ == "__main__":
    main()
