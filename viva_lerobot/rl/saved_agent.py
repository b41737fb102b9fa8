"""A saved agent alone: its run's task made again from its config, evaluated as the run's final evaluation
(`evaluate_policy`, the `viva-eval-policy` command) or traced one episode step by step (`trace_policy`)."""

from __future__ import annotations

import dataclasses
import json
import logging
from pathlib import Path

import numpy as np

from viva_lerobot import features as F
from viva_lerobot.rl.hub_policy import SACRLPDPolicy
from viva_lerobot.rl.online_recorder import DEFAULT_FPS

log = logging.getLogger(__name__)

TRACE_FILE, TRACE_VIDEO = "trace.json", "episode.mp4"


class Observer:
    """What the agent reads of an env observation, as in the run (run_setup.policy_observation), without its prior
    data: V-PTR's agent reads its value's encoder, the others the task's keys."""

    def __init__(self, cfg, device: str = "cpu"):
        from viva_lerobot.rl.frozen_value import run_value

        self.cfg = cfg
        self.value = run_value(cfg, device) if cfg.method == "vptr" else None

    def __call__(self, obs: dict) -> np.ndarray:
        from viva_lerobot.rl.run_setup import policy_observation

        return policy_observation(self.cfg, self.value, obs)


def _saved_agent_env(policy: SACRLPDPolicy, device: str, render: bool = False):
    """(the run's config, the agent acting on env observations, the run's env) for a saved agent. The env renders
    when the agent reads images (as the run did) or when `render`."""
    cfg = policy.run_config()
    cfg.env.check()
    observe = Observer(cfg, device)
    env = cfg.env.make()
    if hasattr(env.unwrapped, "render_images"):
        env.unwrapped.render_images = render or cfg.env.policy_obs == "image" or cfg.method == "vptr"

    def learner(o):
        return policy.act(observe(o))

    return cfg, learner, env


def evaluate_policy(policy: SACRLPDPolicy, episodes: int | None = None, seed: int | None = None,
                    device: str = "cpu", final_eval_starts: int | None = None) -> dict:
    """The run's final evaluation of a saved agent: `episodes` (default the run's eval_episodes) deterministic
    episodes seeded from `seed` (default 10_000 + the run's steps, as the run's own final evaluation)."""
    from viva_lerobot.rl.envs import MazeEnvConfig
    from viva_lerobot.rl.evaluation import evaluate, multistart_eval

    cfg, learner, env = _saved_agent_env(policy, device)
    episodes = episodes or cfg.eval_episodes
    seed = 10_000 + cfg.steps if seed is None else seed
    try:
        ev = evaluate(learner, env, episodes, seed)
    finally:
        env.close()
    out = {"method": cfg.method, "env": cfg.env.type, "metric": cfg.env.metric, "episodes": episodes, "seed": seed, **ev}
    starts = cfg.final_eval_starts if final_eval_starts is None else final_eval_starts
    if starts and isinstance(cfg.env, MazeEnvConfig):
        multi = multistart_eval(dataclasses.replace(cfg, final_eval_starts=starts), learner)
        out["multistart_success"], out["multistart"] = multi["success"], multi["cells"]
    return out




def trace_policy(policy: SACRLPDPolicy, out_dir: str | Path, seed: int | None = None, device: str = "cpu") -> dict:
    """One episode of a saved agent step by step, to see why it scores what it scores (`viva-eval-policy
    --trace_dir`): `<out_dir>/trace.json` with each step's reward and the env's info numbers (Franka Kitchen:
    task_error, the distance the success test thresholds; COG: the *_success flags) and, for a viva agent, V(s_t, g)
    of its frozen value toward its goal at each step's observation (s_0 .. s_T), the shaping the agent learned
    from; and, where the env renders (the value's images or any `image`), `<out_dir>/episode.mp4`: each frame
    beside that V curve (`curve_video.py`; viva agents only, the curve is V). The episode is the first of the
    run's final evaluation by default (seed 10_000 + steps), the same actions, so its return is that episode's."""
    from viva_lerobot.rl.evaluation import run_episode
    from viva_lerobot.rl.frozen_value import run_value
    from viva_lerobot.rl.run_setup import run_goal

    cfg = policy.run_config()
    value = goal = None
    if cfg.method == "viva" and cfg.value.path is not None:
        value = run_value(cfg, device)
        goal, goal_source = run_goal(cfg, value, lambda: _prior_states(cfg))
    # With a value, render every step: the frames for the video and an image value's input (a state agent
    # still reads the state); without one, only what the agent reads, as in the run.
    cfg, learner, env = _saved_agent_env(policy, device, render=value is not None)
    seed = 10_000 + cfg.steps if seed is None else seed
    try:
        ep = run_episode(env, learner, seed, record=True)
    finally:
        env.close()
    observations = [o for o, _ in ep["trajectory"]] + [ep["final_obs"]]
    values = None
    if value is not None:
        values = value.values(np.stack([np.asarray(o[value.kind]) for o in observations]), goal).astype(float)
    steps = [{"t": t + 1, **s} for t, s in enumerate(ep["steps"])]
    out = {"method": cfg.method, "env": cfg.env.type, "seed": seed, "success": ep["success"], "return": ep["return"],
           "length": ep["length"], "steps": steps}
    if values is not None:
        out.update(goal=goal_source, value_path=str(cfg.value.path), values=[round(float(v), 4) for v in values])
    from viva_lerobot.outputs import record_outputs, write_atomic

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    frame_key = value.kind if value is not None and value.kind == "image" else "image"
    written = [TRACE_FILE]
    if values is not None and all(frame_key in o for o in observations):
        from viva_lerobot.curve_video import write_value_video

        fps = (getattr(env.unwrapped, "metadata", None) or {}).get("render_fps") or DEFAULT_FPS
        write_value_video(out_dir / TRACE_VIDEO, np.stack([np.asarray(o[frame_key]) for o in observations]),  # atomic
                          values, fps=fps, title=f"{cfg.method} agent, seed {seed}: return {ep['return']:g}")
        out["video"] = TRACE_VIDEO  # beside trace.json
        written.append(TRACE_VIDEO)
    write_atomic(out_dir / TRACE_FILE, json.dumps(out, indent=1))
    record_outputs(out_dir, "viva-eval-policy", written)
    return out


def _prior_states(cfg) -> np.ndarray | None:
    """The run's prior data's states (a maze goal without --goal.*: the state nearest the goal cell), or None."""
    if not cfg.dataset.root:
        return None
    from viva_lerobot.data.index import EpisodeIndex

    index = EpisodeIndex([Path(cfg.dataset.root)], keys=[F.OBS_STATE], progress=False)
    return index.get(F.OBS_STATE, np.arange(index.num_frames))


# ----------------------------------------------------------------------------- recording the online episodes
