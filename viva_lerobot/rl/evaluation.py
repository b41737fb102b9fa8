"""Evaluating a `viva-rl` agent: seeded episodes (`evaluate`), the schedule of the evaluations
(`eval_episodes_at`), what is logged beside them (`eval_diagnostics`), and mazes' many start cells
(`multistart_eval`)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from viva_lerobot.errors import VivaError
from viva_lerobot.rl.config import RLConfig
from viva_lerobot.rl.envs import MazeEnvConfig

if TYPE_CHECKING:  # (a type only: run_setup.py imports nothing of this module)
    from viva_lerobot.rl.run_setup import Setup


def run_episode(env, policy, seed: int, guide=None, guide_steps: int = 0, record: bool = False) -> dict:
    """One episode; `guide` acts for the first `guide_steps` steps (JSRL's combined policy).
    success: the task's flag at the episode's last step; `ever`: for each boolean `*success*` flag of the env's
    info (COG: grasp_success, place_success, ...), whether it held at any step, the partial progress a sparse
    return of 0 hides. `record`: also the observations and actions ("trajectory": (obs, action) pairs) and, per
    step, the reward and the info's numbers and flags ("steps")."""
    obs, _ = env.reset(seed=seed)
    ret, t, info = 0.0, 0, {}
    trajectory, steps, ever = [], [], {}
    while True:
        actor = guide if guide is not None and t < guide_steps else policy
        action = actor(obs)
        if record:
            trajectory.append((obs, action))
        obs, r, term, trunc, info = env.step(action)
        ret += float(r)
        t += 1
        if record:
            steps.append({**_scalars(info), "reward": float(r)})
        for k, v in info.items():
            if "success" in k and isinstance(v, (bool, np.bool_)):
                ever[k] = ever.get(k, False) or bool(v)
        if term or trunc:
            break
    out = {"success": bool(info.get("success", term)), "return": ret, "length": t, "final_obs": obs, "ever": ever}
    if record:
        out["trajectory"], out["steps"] = trajectory, steps
    return out


def _scalars(info: dict) -> dict:
    """The numbers and flags of an env's info (Franka Kitchen: task_error; COG: the *_success flags)."""
    return {k: (bool(v) if isinstance(v, (bool, np.bool_)) else float(v)) for k, v in info.items()
            if isinstance(v, (bool, int, float, np.bool_, np.integer, np.floating))}


def evaluate(policy, env, episodes: int, seed: int, guide=None, guide_steps: int = 0, details: bool = False) -> dict:
    """Mean success, return and length over `episodes` seeded episodes; `details`: also "runs", each
    episode's final observation and (the first episode's) observations and actions."""
    runs = [run_episode(env, policy, seed + e, guide, guide_steps, record=details and e == 0) for e in range(episodes)]
    out = {k: float(np.mean([r[k] for r in runs])) for k in ("success", "return", "length")}
    flags = set.intersection(*(set(r["ever"]) for r in runs)) if runs else set()
    out.update({f"ever_{k}": float(np.mean([r["ever"][k] for r in runs])) for k in sorted(flags - {"success"})})
    if details:
        out["runs"] = runs
    return out


def eval_diagnostics(su: Setup, agent, runs: list[dict]) -> dict:
    """What decides whether the shaping guides the agent (logged with each evaluation): where its episodes end
    (mazes: the final xy), V(s, g) there (viva), and the critic's Q along the first episode (start, mean, end)."""
    out: dict = {}
    finals = [r["final_obs"] for r in runs]
    if isinstance(su.cfg.env, MazeEnvConfig):
        out["final_xy"] = [[round(float(x), 2) for x in np.asarray(f["state"])[:2]] for f in finals]
    if su.cfg.method == "viva" and all(su.value.kind in f for f in finals):  # (an image value: only where
        out["value_at_end"] = round(float(np.mean([su.value_of(f) for f in finals])), 3)  # the eval env renders)
    traj = runs[0].get("trajectory") if runs else None
    if traj and not agent.is_pixel:
        q = agent.q_values(np.stack([su.policy_obs(o) for o, _ in traj]), np.stack([a for _, a in traj]))
        out["q_start"], out["q_mean"], out["q_end"] = (round(float(x), 3) for x in (q[0], q.mean(), q[-1]))
    return out


def halfway_step(cfg: RLConfig) -> int:
    """The env step of the tables' halfway point: the last multiple of eval_freq at or before steps // 2
    (what `halfway` reads); 0 when there is none (then the run has no halfway figure, as before)."""
    return (cfg.steps // 2) // cfg.eval_freq * cfg.eval_freq


def eval_episodes_at(cfg: RLConfig, step: int) -> int:
    """How many evaluation episodes the schedule runs at env step `step` (0: no evaluation there):
    `eval_episodes` at the tables' two points (halfway and final), `curve_episodes` at the other curve points."""
    if step in (halfway_step(cfg), cfg.steps):
        return cfg.eval_episodes
    if step % cfg.eval_freq == 0 and step >= cfg.eval_from:
        return cfg.curve_episodes or cfg.eval_episodes
    return 0


def check_schedule(cfg: RLConfig) -> None:
    """One-line errors for a budget or schedule that cannot run."""
    for name in ("steps", "eval_freq", "eval_episodes"):
        if getattr(cfg, name) < 1:
            raise VivaError(f"--{name} must be a positive integer, got {getattr(cfg, name)}")
    for name in ("curve_episodes", "eval_from", "start_training"):
        if getattr(cfg, name) < 0:
            raise VivaError(f"--{name} must be 0 or more, got {getattr(cfg, name)}")


def multistart_eval(cfg: RLConfig, policy, episodes_per_cell: int = 2) -> dict:
    """Success of `policy` from start cells spread over the maze (MazeGrid.spread_start_cells)."""
    import dataclasses

    grid, goal = cfg.env.grid(), cfg.env.cells()[1]
    cells = []
    for k, cell in enumerate(grid.spread_start_cells(goal, cfg.final_eval_starts)):
        env = dataclasses.replace(cfg.env, start_cell=[int(c) for c in cell]).make()
        ev = evaluate(policy, env, episodes_per_cell, seed=40_000 + 100 * k)
        env.close()
        cells.append({"cell": [int(c) for c in cell], "success": ev["success"]})
    return {"success": float(np.mean([c["success"] for c in cells])), "cells": cells}
