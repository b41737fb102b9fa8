"""How often a uniform random policy reaches the goal of an RL maze task (the recipes' baseline
of exploration), and how close it gets by shortest path.

    python benchmarks/random_policy.py                       # PointMaze-Large, 40 episodes at 300 and 600 steps
    python benchmarks/random_policy.py --maze medium --lengths 300

Prints one JSON line per episode length: successes, episodes, and the median and smallest BFS
distance (cells) to the goal reached during an episode.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from viva_lerobot.rl.envs import FlatMazeEnv, MazeEnvConfig


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--maze", default="large")
    parser.add_argument("--episodes", type=int, default=40)
    parser.add_argument("--lengths", type=int, nargs="+", default=[300, 600])
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    for length in args.lengths:
        cfg = MazeEnvConfig(robot="point", maze=args.maze, episode_length=length)
        env, grid, goal = FlatMazeEnv(cfg), cfg.grid(), cfg.goal_xy()
        rng = np.random.default_rng(args.seed)
        successes, closest = 0, []
        for e in range(args.episodes):
            obs, _ = env.reset(seed=args.seed + e)
            best = np.inf
            while True:
                obs, _, term, trunc, _ = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
                best = min(best, float(grid.distance(obs[None, :2], goal[None])[0]) / grid.cell_size)
                if term or trunc:
                    break
            successes += int(term)
            closest.append(best)
        env.close()
        print(json.dumps({"maze": args.maze, "episode_length": length, "successes": successes,
                          "episodes": args.episodes, "closest_cells_median": float(np.median(closest)),
                          "closest_cells_min": float(np.min(closest))}))


if __name__ == "__main__":
    main()
