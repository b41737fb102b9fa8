"""V(s, goal) of a frozen value along the shortest path of an RL maze task, and where a trained
agent's deterministic episodes end. Diagnostics for the RL recipe (figures in docs/results.md).

    python benchmarks/maze_path_value.py --value.path=outputs/icvf/pointmaze_large_corrupt/final
    python benchmarks/maze_path_value.py --value.path=... --runs outputs/sweeps/pointmaze_corrupt/viva_seed0

Prints one JSON line: V at each cell centre of the BFS path from the task's start to its goal
(at rest, goal state as the RL runner builds it), its rank correlation with the position on the
path, and per agent run (its `checkpoint/agent.pt`, `agent_final/` or, from older runs, `agent_final.pt`) the final xy and the
smallest BFS distance to the goal over 2 deterministic episodes, and V there (at rest): compare it with
the path's values at the same BFS distance to see whether the value pulls the agent where it ends.
Also greedy ascent of V over the cell graph (cell centres, at rest): the fraction of free cells from which
it ends at the goal (`greedy_eval_goal`), the same for 20 random goals (`greedy_random_goals`), and the
evaluation goal's false peaks (`false_peaks`, the (row, col) cells where it stops instead).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from scipy.stats import spearmanr

from viva_lerobot.icvf.model import ICVFValue
from viva_lerobot.mazes import eval_start_xy
from viva_lerobot.rl.agent import SACRLPD
from viva_lerobot.rl.checkpoint import AGENT_STEM
from viva_lerobot.rl.envs import FlatMazeEnv, MazeEnvConfig
from viva_lerobot.rl.frozen_value import state_values
from viva_lerobot.rl.hub_policy import SACRLPDPolicy
from viva_lerobot.rl.prior import goal_state, load_prior
from viva_lerobot.tensor_tree import load_tree, tree_files


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--value.path", dest="value_path", required=True)
    parser.add_argument("--dataset.root", dest="dataset_root", default="outputs/data/pointmaze_large_corrupt")
    parser.add_argument("--maze", default="large")
    parser.add_argument("--episode_length", type=int, default=600)
    parser.add_argument("--runs", nargs="*", default=[])
    args = parser.parse_args()
    torch.set_num_threads(1)

    cfg = MazeEnvConfig(robot="point", maze=args.maze, episode_length=args.episode_length)
    grid, goal_xy = cfg.grid(), cfg.goal_xy()
    value = ICVFValue.from_pretrained(args.value_path).eval()
    prior, _ = load_prior(args.dataset_root, cfg)
    g = goal_state(prior.observations, goal_xy)
    cell, goal_cell = grid.xy_to_cell(eval_start_xy(grid)[None])[0], grid.xy_to_cell(goal_xy[None])[0]
    path = [cell]
    while not np.array_equal(cell, goal_cell):
        cell = grid.next_cell(cell, goal_cell)
        path.append(cell)
    states = np.zeros((len(path), prior.observations.shape[1]), np.float32)
    states[:, :2] = grid.cell_to_xy(np.array(path))
    v = state_values(value, g, states)
    out = {"path_cells": len(path), "path_values": np.round(v, 2).tolist(),
           "spearman_path": float(spearmanr(v, np.arange(len(v))).statistic), "runs": {}}
    # Greedy ascent of V over the cell graph (diagnostics.greedy_ascent_metrics): from how many free cells an
    # agent that climbs V reaches the goal, and where it stops instead (false peaks).
    from viva_lerobot import diagnostics as D

    frame = D.MazeFrame(grid, d4rl=False)
    out.update(D.greedy_ascent_metrics(lambda s, gg: state_values(value, gg[0], s), prior.observations, frame,
                                       goal_cell=goal_cell))

    env = FlatMazeEnv(cfg)
    for run in args.runs:
        ck = Path(run) / "checkpoint" / AGENT_STEM
        if not tree_files(ck)[1].exists() and (Path(run) / "agent_final").is_dir():  # a finished run
            agent = SACRLPDPolicy.from_pretrained(Path(run) / "agent_final").agent
        else:  # a run in progress: its last checkpoint (a tensor tree, rl/checkpoint.py)
            agent = SACRLPD.from_state_dict(load_tree(ck)["agent"])
        episodes = []
        for e in range(2):
            o, _ = env.reset(seed=10 + e)
            best = np.inf
            for _ in range(args.episode_length):
                o, _, term, trunc, _ = env.step(agent.act(o, deterministic=True))
                best = min(best, float(grid.distance(o[None, :2], goal_xy[None])[0]))
                if term or trunc:
                    break
            at_rest = np.zeros((1, prior.observations.shape[1]), np.float32)
            at_rest[0, :2] = o[:2]
            episodes.append({"success": bool(term), "final_xy": np.round(o[:2], 2).tolist(), "min_bfs_distance": best,
                             "value_at_final_xy": round(float(state_values(value, g, at_rest)[0]), 2)})
        out["runs"][str(run)] = episodes
    print(json.dumps(out))


if __name__ == "__main__":
    main()
