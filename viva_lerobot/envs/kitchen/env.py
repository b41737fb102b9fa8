"""The paper's Franka Kitchen cabinet tasks as a gymnasium environment.

gymnasium-robotics `FrankaKitchen-v1` with one task (`hinge`: the hinge cabinet, `slide`: the
slide cabinet), the method's settings: 50-step episodes, a sparse reward (1 at a step where the
task is done, else 0), joint-velocity actions clipped to [-1, 1] (the env scales them to its
joints' velocity range), and observations that hold the env's 59-dim state and, unless
`image_size` is 0, an RGB image from `KitchenRenderer` (the same camera and rendering the
datasets use).

Success is gymnasium-robotics' own test: the norm of the task's object joints minus their goal
below 0.3 (`BONUS_THRESH`); the goals are the env's (`OBS_ELEMENT_GOALS`). By default an episode
ends at success (a true terminal) or after `horizon` steps (a truncation).

    env = KitchenCabinetEnv(task="hinge", image_size=128)
    obs, info = env.reset(seed=0)       # obs = {"state": (59,) float32, "image": (128, 128, 3) uint8}
    obs, r, terminated, truncated, info = env.step(env.action_space.sample())
"""

from __future__ import annotations

from typing import ClassVar

import gymnasium as gym
import numpy as np

from viva_lerobot.envs.kitchen.render import KitchenCamera, KitchenRenderer
from viva_lerobot.envs.render_switch import RenderSwitch
from viva_lerobot.errors import VivaError

ENV_ID = "FrankaKitchen-v1"
# --source.task / --env.task name -> gymnasium-robotics' task name.
TASKS = {"hinge": "hinge cabinet", "slide": "slide cabinet"}
HORIZON = 50  # the method's episode length
STATE_DIM = 59  # robot qpos 9 + qvel 9, object qpos 21 + qvel 20
ACTION_DIM = 9  # 7 arm joint velocities + 2 finger velocities
FPS = 12.5  # frame_skip 40 x 0.002 s per step: 12.5 steps per second


def check_task(task: str) -> str:
    if task not in TASKS:
        raise VivaError(f"unknown kitchen task {task!r}: expected one of {', '.join(TASKS)}")
    return TASKS[task]


def require_kitchen():
    """gymnasium_robotics, or one line naming the `kitchen` extra."""
    from viva_lerobot.extras import require

    return require("gymnasium_robotics", "kitchen", "Franka Kitchen")


def task_goal(task: str) -> tuple[np.ndarray, np.ndarray, float]:
    """(qpos indices, goal values, success threshold) of a task, from gymnasium-robotics itself."""
    require_kitchen()
    from gymnasium_robotics.envs.franka_kitchen.kitchen_env import (
        BONUS_THRESH,
        OBS_ELEMENT_GOALS,
        OBS_ELEMENT_INDICES,
    )

    name = check_task(task)
    return OBS_ELEMENT_INDICES[name], OBS_ELEMENT_GOALS[name], float(BONUS_THRESH)


def task_error(task: str, qpos: np.ndarray) -> float:
    """The norm of the task's object joints minus their goal (success: below the threshold)."""
    idx, goal, _ = task_goal(task)
    return float(np.linalg.norm(np.asarray(qpos)[idx] - goal))


def make_kitchen(task: str, **kwargs) -> gym.Env:
    """gymnasium-robotics' FrankaKitchen-v1 with `task` as its only task (the unwrapped env)."""
    gym.register_envs(require_kitchen())
    return gym.make(ENV_ID, tasks_to_complete=[check_task(task)], terminate_on_tasks_completed=False,
                    remove_task_when_completed=False, **kwargs).unwrapped


class KitchenCabinetEnv(RenderSwitch, gym.Env):
    """One cabinet task of FrankaKitchen-v1; observations {"state", "image"} (see the module docstring)."""

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": FPS}

    def __init__(self, task: str = "hinge", image_size: int = 128, horizon: int = HORIZON,
                 terminate_on_success: bool = True, camera: KitchenCamera | None = None, render_mode: str | None = None):
        if horizon < 1:
            raise VivaError(f"kitchen horizon must be at least 1, got {horizon}")
        if image_size < 0:
            raise VivaError(f"kitchen image_size must be positive (or 0 for no image), got {image_size}")
        self.task = task
        self.idx, self.goal, self.threshold = task_goal(task)
        self.horizon, self.terminate_on_success = horizon, terminate_on_success
        self.image_size = image_size
        self.kitchen = make_kitchen(task)
        self.model, self.data = self.kitchen.model, self.kitchen.data
        self.renderer = KitchenRenderer(self.model, image_size, camera=camera) if image_size else None
        self.render_mode = render_mode
        self.render_images = True  # False: observations without "image" (a rollout to be replayed, the RL runner)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (ACTION_DIM,), np.float32)
        self._t = 0

    def _observation_spaces(self) -> dict:
        spaces = {"state": gym.spaces.Box(-np.inf, np.inf, (STATE_DIM,), np.float32)}
        if self.image_size and self.render_images:
            spaces["image"] = gym.spaces.Box(0, 255, (self.image_size, self.image_size, 3), np.uint8)
        return spaces

    # --- the task ---------------------------------------------------------------------------
    def error(self) -> float:
        """The task's error now (from the simulator's qpos, without observation noise)."""
        return float(np.linalg.norm(self.data.qpos[self.idx] - self.goal))

    def is_success(self) -> bool:
        return self.error() < self.threshold

    # --- gymnasium --------------------------------------------------------------------------
    def _obs(self, raw: dict) -> dict:
        obs = {"state": np.asarray(raw["observation"], np.float32)}
        if self.renderer is not None and self.render_images:
            obs["image"] = self.renderer.render(self.data)
        return obs

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        raw, _ = self.kitchen.reset(seed=seed)
        self._t = 0
        return self._obs(raw), {"success": self.is_success(), "task_error": self.error()}

    def step(self, action):
        a = np.clip(np.asarray(action, np.float64).reshape(ACTION_DIM), -1.0, 1.0)
        raw, *_ = self.kitchen.step(a)
        self._t += 1
        err = self.error()
        success = err < self.threshold
        terminated = bool(success and self.terminate_on_success)
        truncated = bool(self._t >= self.horizon and not terminated)
        info = {"success": bool(success), "task_error": err, "t": self._t}
        return self._obs(raw), float(success), terminated, truncated, info

    def render(self):
        if self.renderer is None:
            raise VivaError("this kitchen env was made with image_size=0: it has no renderer")
        return self.renderer.render(self.data)

    def close(self):
        if self.renderer is not None:
            self.renderer.close()
            self.renderer = None
        self.kitchen.close()
