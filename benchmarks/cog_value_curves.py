"""Value curves of an image ICVF on COG-style pick-and-place data (the paper's value-curve figure).

    python benchmarks/cog_value_curves.py --value.path=outputs/icvf/cog_finetune/final \\
        --grasps=outputs/data/cog/pickplace_prior_eval --placing=outputs/data/cog/pickplace_task \\
        --output_dir=outputs/cog_value_curves

Writes `curves.png` and `curves.json` to `--output_dir` and prints ONE JSON line (the summary).

- Grasps (`--grasps`, a COG-layout dataset of grasp attempts whose `next.success` is the grasp
  flag, ideally attempts the value was not trained on): a picking goal image g_pick (default:
  the last frame of the first successful attempt, which is then left out) and V(s_t, g_pick)
  along every other attempt. For the successful ones, the rank correlation of V with t
  (`spearman_time`, target >= 0.8 on average); the failed ones should stay below the level the
  successes end at (`end_level`: the mean of V at their last frame): `fraction_below` is the share
  of failed attempts whose curve never reaches it (target: 0.9 or more).
- Placing (`--placing`, placing trajectories that the value never saw, e.g. COG's pickplace_task):
  a placing goal image g_place (default: the last frame of the first successful one, left out) and
  the rank correlation of V(s_t, g_place) with t along the successful others (target >= 0.7).
- Each rank correlation also up to the frame where the goal is first reached (`spearman_time_to_goal`):
  after it the scripted policies hold still, so the rest of a curve is a plateau whose order is noise.
- The same figures for `--untrained_seeds` random initialisations of the same architecture, so a
  reader can tell learned structure from what an untrained network gives.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass, field
from pathlib import Path

import draccus
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from viva_lerobot.refs import ValueRef  # after the clone is on the path


@dataclass
class CurvesConfig:
    value: ValueRef = field(default_factory=ValueRef)  # the value (viva-train's <output_dir>/final)
    grasps: Path | None = None  # grasp attempts (COG layout; next.success = the grasp flag)
    placing: Path | None = None  # placing trajectories (COG layout; next.success = the place flag)
    output_dir: Path = Path("outputs/cog_value_curves")
    max_episodes: int = 60  # per group, in dataset order
    goal_pick_episode: int | None = None  # default: the first successful grasp attempt
    goal_place_episode: int | None = None  # default: the first successful placing trajectory
    untrained_seeds: int = 3
    grasp_target: float = 0.8
    placing_target: float = 0.7
    torch_threads: int = 1


def episodes(root: Path, max_episodes: int) -> list[dict]:
    """Every episode's frames (T + 1, H, W, 3) uint8 and whether its last step succeeded."""
    from viva_lerobot import features as F
    from viva_lerobot.data.index import EpisodeIndex
    from viva_lerobot.errors import VivaError

    index = EpisodeIndex([root], keys=[F.OBS_IMAGE, F.SUCCESS], progress=False)
    frames = index.frames(F.OBS_IMAGE)
    success = index.get(F.SUCCESS, np.arange(index.num_frames)).reshape(-1).astype(bool)
    out = []
    for e, (s, t) in enumerate(zip(index.ep_start, index.ep_end)):
        if t - s < 3:
            continue
        # frame t-1 is the final observation (no step); t-2 holds the last step's flag. Frame k's flag
        # is about frame k + 1: the goal is first reached at frame `reached`.
        hits = np.flatnonzero(success[s:t - 1])
        out.append({"episode": e, "frames": np.asarray(frames[s:t]), "success": bool(success[t - 2]),
                    "reached": int(hits[0]) + 1 if len(hits) else None})
    if not out:
        raise VivaError(f"{root}: no episodes of 3 frames or more")
    return out[:max_episodes]


def pick_goal(eps: list[dict], index: int | None, what: str) -> tuple[np.ndarray, int]:
    from viva_lerobot.errors import VivaError

    if index is None:
        ok = [e for e in eps if e["success"]]
        if not ok:
            raise VivaError(f"no successful {what} episode to take a goal image from")
        index = ok[0]["episode"]
    match = [e for e in eps if e["episode"] == index]
    if not match:
        raise VivaError(f"{what} goal episode {index} is not among the first {len(eps)} episodes")
    return match[0]["frames"][-1], index


def curve(model, frames: np.ndarray, goal: np.ndarray) -> np.ndarray:
    return model.value(frames, goal[None], batch_size=256).float().cpu().numpy().astype(np.float64)


def figures(model, grasps: list[dict], g_pick: np.ndarray, pick_ep: int, placing: list[dict],
            g_place: np.ndarray, place_ep: int) -> tuple[dict, list[dict], list[dict]]:
    from viva_lerobot.diagnostics import spearman

    def series(eps, goal, skip):
        return [{"episode": e["episode"], "success": e["success"], "reached": e["reached"],
                 "values": curve(model, e["frames"], goal)} for e in eps if e["episode"] != skip]

    g = series(grasps, g_pick, pick_ep)
    p = series(placing, g_place, place_ep)
    ok = [c for c in g if c["success"]]
    bad = [c for c in g if not c["success"]]
    p_ok = [c for c in p if c["success"]]
    for c in g + p:
        c["spearman_time"] = spearman(c["values"], np.arange(len(c["values"])))
        if c["reached"] is not None:  # the curve up to the frame where the goal is first reached
            v = c["values"][:c["reached"] + 1]
            c["spearman_time_to_goal"] = spearman(v, np.arange(len(v)))
    end_level = float(np.mean([c["values"][-1] for c in ok])) if ok else float("nan")
    out = {
        "grasp_success": _stats([c["spearman_time"] for c in ok]) | {"end_level": end_level} | _stats(
            [c["spearman_time_to_goal"] for c in ok if "spearman_time_to_goal" in c], "spearman_time_to_goal"),
        "grasp_failure": {
            "n": len(bad),
            "fraction_below": float(np.mean([c["values"].max() < end_level for c in bad])) if bad else None,
            "mean_end_value": float(np.mean([c["values"][-1] for c in bad])) if bad else None,
            "mean_max_value": float(np.mean([c["values"].max() for c in bad])) if bad else None,
        },
        "placing": _stats([c["spearman_time"] for c in p_ok]) | _stats(
            [c["spearman_time_to_goal"] for c in p_ok if "spearman_time_to_goal" in c], "spearman_time_to_goal"),
    }
    return out, g, p


def _stats(rhos: list[float], name: str = "spearman_time") -> dict:
    if not rhos:
        return {"n": 0} if name == "spearman_time" else {}
    out = {f"{name}_mean": round(float(np.mean(rhos)), 3), f"{name}_median": round(float(np.median(rhos)), 3),
           f"{name}_min": round(float(np.min(rhos)), 3)}
    return {"n": len(rhos), **out} if name == "spearman_time" else out


def plot(path: Path, grasp_curves, place_curves, g_pick, g_place, summary: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(12, 4.2))
    gs = fig.add_gridspec(2, 4, width_ratios=[3, 3, 1, 0.01])
    ax_g, ax_p = fig.add_subplot(gs[:, 0]), fig.add_subplot(gs[:, 1])
    for c in grasp_curves:
        ax_g.plot(c["values"], color="tab:green" if c["success"] else "tab:red", alpha=0.45, lw=1)
    ax_g.axhline(summary["grasp_success"]["end_level"], color="k", ls="--", lw=1, label="successes' end level")
    s, f = summary["grasp_success"], summary["grasp_failure"]
    ax_g.set_title(f"grasps toward g_pick: {s['n']} successful (green, mean rho {s.get('spearman_time_mean')}), "
                   f"{f['n']} failed (red)", fontsize=8)
    ax_g.set_xlabel("t")
    ax_g.set_ylabel("V(s_t, g)")
    ax_g.legend(fontsize=7)
    for c in place_curves:
        if c["success"]:
            ax_p.plot(c["values"], color="tab:blue", alpha=0.45, lw=1)
    ax_p.set_title(f"unseen placing toward g_place: {summary['placing']['n']} trajectories, "
                   f"mean rho {summary['placing'].get('spearman_time_mean')}", fontsize=8)
    ax_p.set_xlabel("t")
    for row, (img, name) in enumerate(((g_pick, "g_pick"), (g_place, "g_place"))):
        ax = fig.add_subplot(gs[row, 2])
        ax.imshow(img)
        ax.set_title(name, fontsize=8)
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(cfg: CurvesConfig) -> dict:
    import torch

    from viva_lerobot.errors import VivaError
    from viva_lerobot.icvf.model import ICVFValue

    torch.set_num_threads(cfg.torch_threads)
    for name, given in (("value.path", cfg.value.path), ("grasps", cfg.grasps), ("placing", cfg.placing)):
        if given is None:
            raise VivaError(f"--{name} is required")
    model = ICVFValue.from_pretrained(cfg.value.path).eval()
    grasps = episodes(cfg.grasps, cfg.max_episodes)
    placing = episodes(cfg.placing, cfg.max_episodes)
    g_pick, pick_ep = pick_goal(grasps, cfg.goal_pick_episode, "grasp")
    g_place, place_ep = pick_goal(placing, cfg.goal_place_episode, "placing")
    summary, g_curves, p_curves = figures(model, grasps, g_pick, pick_ep, placing, g_place, place_ep)
    untrained = []
    for seed in range(cfg.untrained_seeds):
        torch.manual_seed(seed)
        u, _, _ = figures(ICVFValue(model.config).eval(), grasps, g_pick, pick_ep, placing, g_place, place_ep)
        untrained.append({"grasp_spearman_time_mean": u["grasp_success"].get("spearman_time_mean"),
                          "grasp_spearman_time_to_goal_mean": u["grasp_success"].get("spearman_time_to_goal_mean"),
                          "grasp_failure_fraction_below": u["grasp_failure"]["fraction_below"],
                          "placing_spearman_time_mean": u["placing"].get("spearman_time_mean"),
                          "placing_spearman_time_to_goal_mean": u["placing"].get("spearman_time_to_goal_mean")})
    result = {
        "benchmark": "cog_value_curves", "model_dir": str(cfg.value.path), "grasps_data": str(cfg.grasps),
        "placing_data": str(cfg.placing), "goal_pick_episode": pick_ep, "goal_place_episode": place_ep, **summary,
        "targets": {"grasp_spearman_time": cfg.grasp_target, "placing_spearman_time": cfg.placing_target},
        "targets_met": {
            "grasp": bool(summary["grasp_success"].get("spearman_time_mean", -1) >= cfg.grasp_target),
            "failures_below": bool((summary["grasp_failure"]["fraction_below"] or 0) >= 0.9),
            "placing": bool(summary["placing"].get("spearman_time_mean", -1) >= cfg.placing_target),
        },
        "untrained": untrained,
    }
    out = Path(cfg.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    plot(out / "curves.png", g_curves, p_curves, g_pick, g_place, summary)
    detail = {**result, "curves": {
        "grasps": [{k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in c.items()} for c in g_curves],
        "placing": [{k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in c.items()} for c in p_curves]}}
    tmp = out / "curves.json.tmp"
    tmp.write_text(json.dumps(detail, indent=1))
    tmp.replace(out / "curves.json")
    return result


def main(argv: list[str] | None = None) -> None:
    import contextlib
    import os

    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    cfg = draccus.parse(config_class=CurvesConfig, args=argv)
    with contextlib.redirect_stdout(sys.stderr):  # stdout carries only the JSON line
        result = run(cfg)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
