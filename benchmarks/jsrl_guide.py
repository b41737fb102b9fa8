"""Where JSRL's guide goes on a maze task: the guide (behaviour cloning on the prior data, as `viva-rl --method=jsrl`
trains it) rolled out from the task's start, and how close it gets to the goal (issue 40: why JSRL scores 0 on the
corrupted PointMaze where the paper's JSRL reaches 0.98 on its corrupted AntMaze).

    python benchmarks/jsrl_guide.py --config_path=recipes/rl_pointmaze_corrupt.yaml --dataset.root=DATA --seed=0 \
        --figure=results/pointmaze_corrupt/jsrl/guide_rollouts.png

Prints one JSON line: per rollout the cell it ends in, its closest distance to the goal and where that was, the
success rate of the guide alone, the guide's horizon H as the run measures it, and what the prior data hold: the
share of prior transitions that start from the task's start cell, and the closest any prior state comes to the goal.
"""

from __future__ import annotations

import json
import sys

import numpy as np


def main(argv: list[str] | None = None) -> None:
    import draccus
    import torch

    from viva_lerobot.rl.config import RLConfig
    from viva_lerobot.rl.jsrl import guide_horizon, train_bc
    from viva_lerobot.rl.run_setup import Setup

    argv = list(sys.argv[1:] if argv is None else argv)
    episodes, figure = 10, None
    for a in list(argv):
        if a.startswith("--episodes="):
            episodes = int(a.split("=", 1)[1])
            argv.remove(a)
        elif a.startswith("--figure="):
            figure = a.split("=", 1)[1]
            argv.remove(a)
    torch.set_num_threads(1)
    cfg = draccus.parse(RLConfig, args=["--method=jsrl", *argv])
    su = Setup(cfg)
    offline = su.offline
    guide = train_bc(offline.observations, offline.actions, cfg.jsrl, su.seeds["guide"])
    env, grid = su.eval_env, cfg.env.grid()
    goal = np.asarray(cfg.env.goal_xy())
    H = guide_horizon(env, lambda o: guide.act(su.policy_obs(o)), cfg.env.episode_length, cfg.jsrl.horizon_episodes,
                      seed=20_000)
    rollouts, paths = [], []
    for e in range(episodes):
        obs, _ = env.reset(seed=20_000 + e)
        xy, success = [np.asarray(su.policy_obs(obs))[:2]], False
        while True:
            obs, _, term, trunc, info = env.step(guide.act(su.policy_obs(obs)))
            xy.append(np.asarray(su.policy_obs(obs))[:2])
            if term or trunc:
                success = bool(info.get("success", term))
                break
        xy = np.stack(xy)
        paths.append(xy)
        d = np.linalg.norm(xy - goal, axis=1)
        rollouts.append({"end_cell": [int(c) for c in grid.xy_to_cell(xy[-1])], "success": success,
                         "closest": round(float(d.min()), 2),
                         "closest_cell": [int(c) for c in grid.xy_to_cell(xy[int(d.argmin())])],
                         "start_distance": round(float(d[0]), 2), "length": len(xy) - 1})
    states = offline.observations[:, :2]
    start_cell = np.asarray(cfg.env.cells()[0])
    if figure:
        _plot(figure, grid, paths, states, goal, cfg)
    cells = np.array([grid.xy_to_cell(s) for s in states[:: max(1, len(states) // 20000)]])
    print(json.dumps({
        "guide_horizon_H": H, "guide_success": float(np.mean([r["success"] for r in rollouts])),
        "guide_closest_to_goal_mean": round(float(np.mean([r["closest"] for r in rollouts])), 2),
        "rollouts": rollouts,
        "prior_closest_to_goal": round(float(np.linalg.norm(states - goal, axis=1).min()), 2),
        "prior_share_at_start_cell": round(float(np.mean(np.all(cells == start_cell, axis=1))), 4),
        "goal_xy": goal.tolist(), "start_cell": start_cell.tolist(), "seed": cfg.seed,
    }))


def _plot(path: str, grid, paths: list[np.ndarray], states: np.ndarray, goal: np.ndarray, cfg) -> None:
    import matplotlib

    matplotlib.use("Agg")
    from pathlib import Path

    import matplotlib.pyplot as plt

    xmin, xmax, ymin, ymax = grid.xy_bounds
    fig, ax = plt.subplots(figsize=(8, 6))
    ax.imshow(grid.walls, cmap="Greys", extent=(xmin, xmax, ymin, ymax), alpha=0.6)
    sub = states[:: max(1, len(states) // 5000)]
    ax.scatter(sub[:, 0], sub[:, 1], s=1, c="0.6", label="prior states (every k-th)")
    for i, xy in enumerate(paths):
        ax.plot(xy[:, 0], xy[:, 1], lw=1, label="guide rollouts" if i == 0 else None)
        ax.plot(*xy[-1], "kx")
    ax.add_patch(plt.Circle(goal, 1.0, fill=False, ec="r", ls="--", label="removed region (radius 1)"))
    ax.plot(*goal, "r*", ms=14, label="goal")
    ax.set_title(f"JSRL's guide (BC on the prior data) from the start, seed {cfg.seed}: {len(paths)} rollouts")
    ax.legend(loc="lower left", fontsize=7)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    main()
