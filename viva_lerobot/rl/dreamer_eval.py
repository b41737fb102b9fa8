"""The evaluation of `--method=dreamerv2` (rl/dreamer.py), inside sheeprl's training: sheeprl's checkpoint
callback, which also plays the checkpointed agent. This module imports sheeprl; sheeprl's hydra config
names its callback (`fabric.callbacks`), so nothing imports it without sheeprl."""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from omegaconf import OmegaConf
from sheeprl.algos.dreamer_v2.agent import build_agent
from sheeprl.algos.dreamer_v2.utils import prepare_obs
from sheeprl.utils import fs
from sheeprl.utils.callback import CheckpointCallback
from sheeprl.utils.env import make_env
from sheeprl.utils.utils import dotdict

from viva_lerobot.errors import VivaError

log = logging.getLogger(__name__)
EVAL_SEED = 10_000  # viva-rl's evaluation seeds: EVAL_SEED + step + episode (runner.run)


class EvaluationCallback(CheckpointCallback):
    """Saves the checkpoint (sheeprl's callback), then evaluates it and appends the figures to
    `<output_dir>/log.jsonl`, as viva-rl's runner does at each evaluation."""

    def __init__(self, output_dir: str, episodes: int, keep_last: int | None = 1,
                 memmap_buffer: str = "reference") -> None:
        super().__init__(keep_last=keep_last, memmap_buffer=memmap_buffer)
        self.output_dir = Path(output_dir)
        self.episodes = int(episodes)
        self.start = time.time()

    def on_checkpoint_coupled(self, fabric, ckpt_path, state, replay_buffer=None):
        super().on_checkpoint_coupled(fabric, ckpt_path, state, replay_buffer)
        if not fabric.is_global_zero:
            return
        step = int(state["last_checkpoint"])  # the env step of this checkpoint (one env, one process)
        t0 = time.time()
        ev = evaluate_checkpoint(fabric, ckpt_path, state, self.episodes, seed=EVAL_SEED + step)
        wall = time.time() - self.start
        ev.update(step=step, gradient_steps=int(state.get("per_rank_gradient_steps", 0)),
                  wall_s=round(wall, 1), eval_s=round(time.time() - t0, 1),
                  steps_per_s=round(step / max(wall, 1e-9), 2))
        with (self.output_dir / "log.jsonl").open("a") as f:
            f.write(json.dumps(ev) + "\n")
        print(f"dreamerv2 step {step}: success {ev['success']:.2f}, return {ev['return']:.2f}", flush=True)


def evaluate_checkpoint(fabric, ckpt_path: str, state: dict, episodes: int, seed: int) -> dict:
    """Mean success / return / length of `episodes` greedy episodes of the agent in `state`, on a fresh env
    made as sheeprl makes its test env (`make_env`), reset seeds `seed + e`. Building the player draws
    from torch's RNG: the training's RNG is restored after."""
    cfg = dotdict(OmegaConf.to_container(fs.load_yaml(fs.run_config(ckpt_path)), resolve=True))
    env = make_env(cfg, seed, 0, None, "eval")()
    space = env.action_space
    if not isinstance(space, gym.spaces.Box):
        raise VivaError(f"the dreamerv2 adapter plays continuous actions; the env has {space}")
    devices = [fabric.device] if fabric.device.type == "cuda" else []
    runs = []
    with torch.random.fork_rng(devices=devices), torch.no_grad():
        _, _, _, _, player = build_agent(fabric, space.shape, True, cfg, env.observation_space,
                                         state["world_model"], state["actor"])
        player.num_envs = 1
        for e in range(episodes):
            obs, _ = env.reset(seed=seed + e)
            player.init_states()
            ret, t, info, term = 0.0, 0, {}, False
            while True:
                torch_obs = prepare_obs(fabric, obs, cnn_keys=cfg.algo.cnn_keys.encoder)
                actions = player.get_actions(torch_obs, greedy=True)
                action = torch.stack(actions, -1).cpu().numpy().reshape(space.shape)
                obs, r, term, trunc, info = env.step(action)
                ret, t = ret + float(r), t + 1
                if term or trunc:
                    break
            runs.append({"success": bool(info.get("success", term)), "return": ret, "length": t})
    env.close()
    return {k: float(np.mean([r[k] for r in runs])) for k in ("success", "return", "length")}
