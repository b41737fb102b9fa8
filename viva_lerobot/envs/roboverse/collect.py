"""Scripted data collection on the port, in the layout of RoboVerse's scripted_collect.py (COG's files).

`collect_trajectory` runs one attempt: reset, then up to `steps` steps of the scripted policy with
RoboVerse's noise (N(0, noise) on every action dimension, clipped to +-0.9), stopping early when
the policy says it is done. It returns the trajectory as scripted_collect.py stores it (per-step
lists of `observations`, `actions`, `rewards`, `next_observations`, `terminals`, `agent_infos`,
`env_infos`; observations hold `image` as (48, 48, 3) uint8, `state`, `object_position`,
`object_orientation`) and whether the attempt succeeded (the accept flag at its last step).
"""

from __future__ import annotations

import numpy as np

from viva_lerobot.envs.roboverse.policies import ScriptedPolicy, add_noise

TRAJECTORY_KEYS = ("observations", "actions", "rewards", "next_observations", "terminals", "agent_infos",
                   "env_infos")
COG_OBSERVATION_KEYS = ("image", "state", "object_position", "object_orientation")


def cog_observation(obs: dict) -> dict:
    """The observation as RoboVerse's get_observation gives it (the port's extra positions left out)."""
    return {k: np.array(obs[k]) for k in COG_OBSERVATION_KEYS}


def collect_trajectory(env, policy: ScriptedPolicy, steps: int, noise: float, accept_key: str,
                       rng: np.random.Generator, seed: int | None = None, options: dict | None = None
                       ) -> tuple[dict, bool]:
    obs, info = env.reset(seed=seed, options=options)
    if accept_key not in info:
        raise ValueError(f"accept key {accept_key!r} is not an info flag of this env; it has {sorted(info)}")
    policy.reset(obs, info)
    traj = {k: [] for k in TRAJECTORY_KEYS}
    for _ in range(steps):
        action, agent_info = policy(obs, info)
        action = add_noise(action, rng, noise)
        next_obs, reward, terminated, _, info = env.step(action)
        traj["observations"].append(cog_observation(obs))
        traj["actions"].append(action)
        traj["rewards"].append(float(reward))
        traj["next_observations"].append(cog_observation(next_obs))
        traj["terminals"].append(bool(terminated))
        traj["agent_infos"].append(dict(agent_info))
        traj["env_infos"].append({k: v for k, v in info.items() if k != "success"})
        obs = next_obs
        if terminated or agent_info.get("done"):
            break
    return traj, bool(info[accept_key])
