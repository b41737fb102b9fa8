"""`viva-report-card`: how a value (or any LeRobot reward model) scores held-out episodes, before any RL.

    viva-report-card --value.path=outputs/icvf/run/final --goal.dataset.root=data/goal --goal.episode=0 \
        --dataset.root=data/held_out --output_dir=outputs/card
    viva-report-card --reward_model.path=outputs/sarm --dataset.root=data/held_out   # a saved LeRobot reward model
    viva-report-card --reward_model.type=viva_icvf --reward_model.value_path=... --reward_model.goal_state=[...] ...

One code path for every model: LeRobot's `make_reward_model` (weights from `pretrained_path`,
as lerobot-train builds reward models: with the dataset's stats and metadata), its
`make_reward_pre_post_processors`, and `post(model.compute_reward(pre(batch)))` on the batches of
lerobot's `LeRobotDataset` (with the config's `delta_timestamps`) gives a score per frame. For
`viva_icvf` (`--value.path` with `--goal.*`, or `--reward_model.type=viva_icvf`) the score is the
value V(s, g) itself: the reward's form is set to "value" with beta 1, shift 0 and no env reward.

Per episode: VOC, the value-order correlation of OpenGVL and Robometer (Spearman between the
score and the frame index; `viva_lerobot.diagnostics.value_order_correlation`). Over episodes:
the AUROC of the end-of-episode score between successes and failures (`diagnostics.auroc`).
Success labels: `--success_episodes=[...]` (those succeeded, the other held-out episodes failed),
else the dataset's `--success_key` (default `next.success`): an episode succeeded when the flag
is set at any of its frames. Writes `report_card.json` and `report_card.png` (the curves and the
ROC curve) to `--output_dir`, and for a local viva-train value adds them to its model card.
"""

from __future__ import annotations

import copy
import json
import logging
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from lerobot.configs.rewards import RewardModelConfig

import viva_lerobot.rewards  # noqa: F401  (registers viva_icvf as a RewardModelConfig choice)
from viva_lerobot.device import resolve_device
from viva_lerobot.errors import VivaError
from viva_lerobot.invocation import command_line
from viva_lerobot.outputs import atomic_target, check_output_dir, record_outputs, write_atomic
from viva_lerobot.outputs import resolve as resolve_output
from viva_lerobot.refs import DatasetRef, ValueRef
from viva_lerobot.rl.prior import GoalConfig
from viva_lerobot.scripts import cli

log = logging.getLogger(__name__)
NAME = "viva-report-card"
OUTPUT_FILES = ("report_card.json", "report_card.png")


@dataclass
class ReportCardConfig:
    # A LeRobot reward model: --reward_model.type=<choice> and its fields, or --reward_model.path=DIR
    # (a saved one: its config.json, overridden by any other --reward_model.* flag), as lerobot-train.
    reward_model: RewardModelConfig | None = None
    # Or a value saved by viva-train, scored as viva_icvf toward the goal --goal.*.
    value: ValueRef = field(default_factory=ValueRef)
    goal: GoalConfig = field(default_factory=GoalConfig)
    dataset: DatasetRef = field(default_factory=DatasetRef)
    episodes: list[int] | None = None  # the held-out episodes (default: all of the dataset's)
    # The success label: None reads next.success, else next.reward > 0 (gym_manipulator's), as every command does
    # (viva_lerobot/data/labels.py); a key names one bool or numeric feature (> 0 is success).
    success_key: str | None = None
    success_episodes: list[int] | None = None  # explicit labels: these succeeded, the others failed
    output_dir: Path = Path("outputs/report_card")
    batch_size: int = 64
    device: str | None = None  # None: the GPU when there is one (cuda, else mps), else cpu (viva_lerobot.device)

    def __post_init__(self):
        self.device = resolve_device(self.device)


def viva_config_from_value(value_path: Path, goal: GoalConfig, device: str = "cpu"):
    """The viva_icvf reward-model config of a viva-train value and a goal (`--goal.*`)."""
    from viva_lerobot.rewards import VivaICVFConfig

    kwargs = {}
    if goal.state is not None:
        kwargs["goal_state"] = [float(x) for x in goal.state]
    elif goal.file is not None:
        if Path(goal.file).suffix.lower() == ".npy":  # a state goal stored as an array
            g = np.load(goal.file, allow_pickle=False)
            if g.ndim != 1:
                raise VivaError(f"{goal.file}: a .npy goal for the report card must be a state vector; give an image "
                                "goal as a png/jpg file")
            kwargs["goal_state"] = g.astype(np.float64).tolist()
        else:
            kwargs["goal_image"] = str(goal.file)
    elif goal.dataset.is_set():
        if goal.dataset.root is None:
            raise VivaError("--goal.dataset.root=<LeRobot dataset> is required with --goal.dataset.repo_id")
        episode, frame = goal.episode, goal.frame
        if goal.at_success:  # where the data label success (viva_lerobot/data/labels.py)
            from viva_lerobot.data.labels import success_goal

            episode, frame = success_goal(goal.dataset.root, goal.dataset.repo_id, goal.episode)
        kwargs.update(goal_dataset_root=str(goal.dataset.root), goal_dataset_repo_id=goal.dataset.repo_id,
                      goal_episode=episode, goal_frame=frame)
    else:
        raise VivaError("the report card scores every episode toward one goal: give --goal.state=[...], "
                        "--goal.file=<image> or --goal.dataset.root=<LeRobot dataset> --goal.episode=E --goal.frame=F")
    return VivaICVFConfig(value_path=str(value_path), device=device, **kwargs)


def as_value_score(rm_cfg):
    """For viva_icvf: the config whose compute_reward is V(s, g) itself (no env reward, no shift,
    beta 1, the value form); any other model is scored by its compute_reward as configured."""
    from viva_lerobot.rewards import VivaICVFConfig

    if not isinstance(rm_cfg, VivaICVFConfig):
        return rm_cfg, "compute_reward"
    score = copy.copy(rm_cfg)
    changed = {k: (getattr(score, k), v) for k, v in (("reward_form", "value"), ("beta", 1.0), ("reward_shift", 0.0),
                                                       ("reward_key", None)) if getattr(score, k) != v}
    for k, (_, v) in changed.items():
        setattr(score, k, v)
    if changed:
        log.info("viva_icvf scored by its value V(s, g): %s", {k: f"{a} -> {b}" for k, (a, b) in changed.items()})
    return score, "V(s, g)"


def resolve_reward_config(cfg: ReportCardConfig, pretrained: tuple[str, list[str]] | None):
    sources = [name for name, on in (("--reward_model.path", pretrained is not None),
                                     ("--reward_model.type", cfg.reward_model is not None),
                                     ("--value.path", cfg.value.path is not None)) if on]
    if len(sources) != 1:
        raise VivaError("give one model: --value.path=<viva-train output>/final with --goal.*, "
                        "--reward_model.path=<a saved LeRobot reward model>, or --reward_model.type=<choice> ..."
                        + (f" (got {', '.join(sources)})" if sources else ""))
    if pretrained is not None:
        path, overrides = pretrained
        if not Path(path).is_dir():
            raise VivaError(f"--reward_model.path={path}: not a folder (the hub is not reached from here)")
        try:
            rm_cfg = RewardModelConfig.from_pretrained(path, cli_overrides=overrides)
        except Exception as e:  # no config.json, another kind of folder, a bad override
            raise VivaError(f"--reward_model.path={path}: cannot read a LeRobot reward model config "
                            f"({type(e).__name__}: {cli._one_line(e)})") from e
        rm_cfg.pretrained_path = str(path)
    elif cfg.reward_model is not None:
        rm_cfg = cfg.reward_model
    else:
        rm_cfg = viva_config_from_value(cfg.value.path, cfg.goal, cfg.device)
    rm_cfg.device = cfg.device
    return rm_cfg


def build_model(rm_cfg, meta):
    """LeRobot's reward model and processors, built as lerobot-train builds them; a model that cannot
    be built here (a missing package, weights on the hub) is one line naming why."""
    from lerobot.rewards import make_reward_model, make_reward_pre_post_processors

    what = f"reward model {rm_cfg.type!r}" + (f" from {rm_cfg.pretrained_path}" if rm_cfg.pretrained_path else "")
    try:
        model = make_reward_model(rm_cfg, dataset_stats=meta.stats, dataset_meta=meta)
    except VivaError:
        raise
    except Exception as e:  # a missing package, weights on the hub, a bad config
        raise VivaError(f"cannot build the {what}: {type(e).__name__}: {cli._one_line(e)}") from e
    try:
        pre, post = make_reward_pre_post_processors(rm_cfg, dataset_stats=meta.stats, dataset_meta=meta)
    except Exception as e:  # a missing package, weights on the hub, a bad config
        raise VivaError(f"cannot build the processors of the {what} (its weights loaded): "
                        f"{type(e).__name__}: {cli._one_line(e)}") from e
    return model.eval(), pre, post


def score_frames(model, pre, post, dataset, batch_size: int) -> dict[int, np.ndarray]:
    """{episode_index: the score of each of its frames, in frame order} over a LeRobotDataset."""
    import torch
    from torch.utils.data import DataLoader

    eps, frames, scores = [], [], []
    with torch.no_grad():
        for batch in DataLoader(dataset, batch_size=batch_size, shuffle=False, num_workers=0):
            s = post(model.compute_reward(pre(batch)))
            s = torch.as_tensor(s).float().reshape(-1).cpu().numpy()
            if len(s) != len(batch["index"]):
                raise VivaError(f"the reward model gave {len(s)} scores for a batch of {len(batch['index'])} frames")
            eps.append(batch["episode_index"].reshape(-1).numpy())
            frames.append(batch["frame_index"].reshape(-1).numpy())
            scores.append(s)
    eps, frames, scores = (np.concatenate(x) for x in (eps, frames, scores))
    out = {}
    for e in np.unique(eps):
        m = eps == e
        out[int(e)] = scores[m][np.argsort(frames[m], kind="stable")]
    return out


def success_labels(cfg: ReportCardConfig, dataset, episodes: list[int]) -> dict[int, bool]:
    if cfg.success_episodes is not None:
        unknown = sorted(set(cfg.success_episodes) - set(episodes))
        if unknown:
            raise VivaError(f"--success_episodes names episodes {unknown} that are not among the held-out ones")
        return {e: e in set(cfg.success_episodes) for e in episodes}
    from viva_lerobot.data import labels
    from viva_lerobot.data.index import _numeric_column

    key = cfg.success_key or labels.label_key(dataset.meta.features)
    if key is None or key not in dataset.meta.features:
        raise VivaError(f"{dataset.root}: no {key or ' or '.join(labels.LABEL_KEYS)} to label episodes: give "
                        "--success_key=<a bool or numeric feature> or --success_episodes=[...]")
    flags = np.asarray(_numeric_column(dataset.hf_dataset, key), np.float64).reshape(len(dataset.hf_dataset), -1)
    if not np.all(np.isfinite(flags)):
        raise VivaError(f"{dataset.root}: {key} holds NaN or inf; success labels must be finite")
    ep_col = np.asarray(_numeric_column(dataset.hf_dataset, "episode_index")).reshape(-1)
    return {e: bool(np.any(flags[ep_col == e] > 0)) for e in episodes}


def _label_name(meta) -> str:
    from viva_lerobot.data import labels

    return labels.describe(labels.label_key(meta.features))


def card_metrics(scores: dict[int, np.ndarray], labels: dict[int, bool]) -> dict:
    """The report card's numbers: VOC per episode and its means, the AUROC of the end-of-episode score."""
    from viva_lerobot import diagnostics as D

    per = {e: {"length": len(v), "success": labels[e], "voc": D.value_order_correlation(v),
               "end_score": float(v[-1]), "scores": v.tolist()} for e, v in scores.items()}

    def mean(xs):
        return float(np.mean(xs)) if xs else None

    ok = [p["voc"] for p in per.values() if p["success"]]
    bad = [p["voc"] for p in per.values() if not p["success"]]
    auc = D.auroc([p["end_score"] for p in per.values()], [p["success"] for p in per.values()])
    return {"voc_mean": mean(ok + bad), "voc_success_mean": mean(ok), "voc_failure_mean": mean(bad),
            "auroc_end": None if np.isnan(auc) else auc, "num_success": len(ok), "num_failure": len(bad),
            "episodes": per}


def report_card(cfg: ReportCardConfig, pretrained: tuple[str, list[str]] | None = None) -> dict:
    from lerobot.datasets.factory import resolve_delta_timestamps

    from viva_lerobot import diagnostics as D
    from viva_lerobot.data.local import open_local_dataset, open_local_metadata

    if cfg.dataset.root is None:
        raise VivaError("--dataset.root is required (the held-out episodes, a local LeRobot dataset)")
    if cfg.batch_size < 1:
        raise VivaError(f"--batch_size must be >= 1, got {cfg.batch_size}")
    rm_cfg, score_name = as_value_score(resolve_reward_config(cfg, pretrained))
    root = resolve_output(cfg.dataset.root, "--dataset.root")
    # Checked before any work (viva_lerobot/outputs.py): outside every input, and no file there that it did not write.
    out = check_output_dir(cfg.output_dir, "--output_dir", OUTPUT_FILES, NAME,
                           inputs={"dataset": root, "value": getattr(rm_cfg, "value_path", None),
                                   "reward model": rm_cfg.pretrained_path, "goal dataset": cfg.goal.dataset.root,
                                   "goal file": cfg.goal.file})
    meta = open_local_metadata(root, cfg.dataset.repo_id)
    episodes = list(range(meta.total_episodes)) if cfg.episodes is None else sorted(set(cfg.episodes))
    bad = [e for e in episodes if not 0 <= e < meta.total_episodes]
    if bad or not episodes:
        raise VivaError(f"--episodes={cfg.episodes}: {root} has episodes 0..{meta.total_episodes - 1}")
    model, pre, post = build_model(rm_cfg, meta)
    dataset = open_local_dataset(root, cfg.dataset.repo_id, episodes=episodes,
                                 delta_timestamps=resolve_delta_timestamps(rm_cfg, meta))
    labels = success_labels(cfg, dataset, episodes)
    scores = score_frames(model, pre, post, dataset, cfg.batch_size)
    metrics = card_metrics(scores, labels)
    model_desc = (rm_cfg.pretrained_path or getattr(rm_cfg, "value_path", None) or "built from its config, untrained")
    metrics.update({"reward_model": {"type": rm_cfg.type, "path": model_desc, "score": score_name},
                    "dataset": {"root": str(root), "repo_id": meta.repo_id, "episodes": episodes},
                    "labels": (f"--success_episodes={cfg.success_episodes}" if cfg.success_episodes is not None
                               else f"{cfg.success_key or _label_name(meta)} at any frame"),
                    "command": command_line()})
    if rm_cfg.type == "viva_icvf":
        keys = ("goal_state", "goal_image") + (("goal_dataset_root", "goal_episode", "goal_frame")
                                               if rm_cfg.goal_dataset_root is not None else ())
        metrics["reward_model"]["goal"] = {k: getattr(rm_cfg, k) for k in keys if getattr(rm_cfg, k) is not None}
    with atomic_target(out / "report_card.png") as png:
        D.plot_report_card(png, metrics["episodes"], metrics["auroc_end"] or float("nan"),
                           title=f"{rm_cfg.type} on {meta.repo_id} ({len(episodes)} held-out episodes)",
                           score_name=score_name)
    write_atomic(out / "report_card.json", json.dumps(metrics, indent=2))
    record_outputs(out, NAME, OUTPUT_FILES)
    value_dir = Path(rm_cfg.value_path) if getattr(rm_cfg, "value_path", None) else None
    if value_dir is not None and (value_dir / "config.json").is_file():
        from viva_lerobot.scripts.eval_value import _update_card

        _update_card(value_dir, f"report card {meta.repo_id}",
                     {k: metrics[k] for k in ("voc_mean", "voc_success_mean", "voc_failure_mean", "auroc_end")
                      if metrics[k] is not None},
                     [out / "report_card.png"], evaluated_on={"repo_id": meta.repo_id, "root": str(root),
                                                               "episodes": episodes})
    fmt = {k: (None if metrics[k] is None else round(metrics[k], 3))
           for k in ("voc_mean", "voc_success_mean", "voc_failure_mean", "auroc_end")}
    print(f"report card of {rm_cfg.type} ({score_name}) on {len(episodes)} episodes "
          f"({metrics['num_success']} successes, {metrics['num_failure']} failures): {fmt} -> {out}")
    if metrics["auroc_end"] is None:
        print("  not computed: auroc_end: the held-out episodes are all successes or all failures")
    return metrics


def split_pretrained_args(argv: list[str]) -> tuple[list[str], tuple[str, list[str]] | None]:
    """`--reward_model.path=DIR` the way lerobot's parser reads it: the saved config, with the other
    `--reward_model.*` flags as overrides (lerobot.configs.parser's own helpers)."""
    from lerobot.configs import parser

    path = parser.get_path_arg("reward_model", argv)
    if path is None:
        return argv, None
    overrides = parser.get_cli_overrides("reward_model", argv) or []
    rest = [a for a in argv if not a.startswith(("--reward_model.", "--reward_model="))]
    return rest, (path, overrides)


def main(argv: list[str] | None = None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    rest, pretrained = split_pretrained_args(argv)
    cli.run(NAME, ReportCardConfig, lambda cfg: report_card(cfg, pretrained), rest)


if __name__ == "__main__":
    main()
