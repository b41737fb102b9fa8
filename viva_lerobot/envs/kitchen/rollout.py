"""Rollouts of the scripted expert, with Gaussian action noise: the data generator's one loop.

Rendering costs most of a rollout on a CPU (about 60-110 ms a frame against 20 ms a step), and
the generator keeps only failures. So it rolls out without images (`images=False`) and renders
only the rollouts it keeps, by replaying their actions from the same reset seed (`replay`): the
simulation is deterministic (the env's observation noise comes from its seeded generator and the
renderer draws no random numbers), and the replay checks that it retraces the same states.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from viva_lerobot.envs.kitchen.env import ACTION_DIM, KitchenCabinetEnv
from viva_lerobot.envs.kitchen.expert import CabinetExpert


@dataclass
class Rollout:
    """One episode: per step t the observation before the action, the action, what followed it."""

    states: np.ndarray  # (T, 59) float32
    images: np.ndarray | None  # (T, H, W, 3) uint8, or None for a state-only env
    actions: np.ndarray  # (T, 9) float32: what the env was given (expert + noise, clipped to [-1, 1])
    rewards: np.ndarray  # (T,) float32: the reward after each action
    successes: np.ndarray  # (T,) bool: the task done after each action
    errors: np.ndarray  # (T,) float32: the task's error after each action
    final_image: np.ndarray | None = None  # the observation after the last action (a goal image when successful)

    @property
    def success(self) -> bool:
        return bool(self.successes.any())

    def __len__(self) -> int:
        return len(self.actions)


def rollout(env: KitchenCabinetEnv, expert: CabinetExpert, noise: float, rng: np.random.Generator,
            reset_seed: int, images: bool = True) -> Rollout:
    """Run the expert from `env.reset(seed=reset_seed)`, adding N(0, noise^2) to every action dimension.

    The episode ends where the env says (at success when it terminates on success, else after its
    horizon). `images=False` skips rendering (the rollout's `images` are None)."""
    env.render_images = images
    try:
        return _run(env, reset_seed, lambda: expert.act(env), expert.reset, noise, rng)
    finally:
        env.render_images = True


def replay(env: KitchenCabinetEnv, reset_seed: int, actions: np.ndarray, expected_states: np.ndarray | None = None,
           tol: float = 1e-5) -> Rollout:
    """The same episode again from the same reset seed and actions, now rendered; raises if the
    states differ from `expected_states` by more than `tol` (the simulation was not repeatable)."""
    it = iter(actions)
    r = _run(env, reset_seed, lambda: next(it), lambda: None, 0.0, None, max_steps=len(actions))
    if expected_states is not None:
        err = float(np.abs(r.states - expected_states).max()) if r.states.shape == expected_states.shape else np.inf
        if err > tol:
            raise RuntimeError(f"replay of reset seed {reset_seed} left the recorded states by {err:.3g}: "
                               "the kitchen simulation is not deterministic here")
    return r


def _run(env, reset_seed, policy, reset_policy, noise, rng, max_steps=None) -> Rollout:
    obs, _ = env.reset(seed=int(reset_seed))
    reset_policy()
    states, images, actions, rewards, successes, errors = [], [], [], [], [], []
    while True:
        states.append(obs["state"])
        if "image" in obs:
            images.append(obs["image"])
        a = policy()
        if noise > 0:
            a = a + rng.normal(0.0, noise, size=ACTION_DIM)
        a = np.clip(a, -1.0, 1.0).astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(a)
        actions.append(a)
        rewards.append(reward)
        successes.append(info["success"])
        errors.append(info["task_error"])
        if terminated or truncated or (max_steps is not None and len(actions) >= max_steps):
            break
    return Rollout(
        states=np.stack(states).astype(np.float32),
        images=np.stack(images) if images else None,
        actions=np.stack(actions),
        rewards=np.asarray(rewards, np.float32),
        successes=np.asarray(successes, bool),
        errors=np.asarray(errors, np.float32),
        final_image=obs.get("image"),
    )
