"""A task small enough to learn from pixels in seconds: move a point onto the centre.

The point starts uniformly in [-1, 1]^2; an action moves it by 0.6 * clip(a, -1, 1); the reward is 1
and the episode ends when it is within 0.35 of the centre. Observations: `state` (x, y) and `image`,
a `size` x `size` RGB frame with the point drawn as a 3 x 3 white square on black (the centre is not
drawn: the agent must learn where it is). A uniform random policy succeeds in about a third of 3-step
episodes; a learned one in nearly all.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from viva_lerobot.envs.render_switch import RenderSwitch

RADIUS = 0.35
STEP = 0.6


class PixelReach(RenderSwitch, gym.Env):
    metadata = {"render_modes": ["rgb_array"]}

    def __init__(self, size: int = 16):
        self.size = size
        self.render_images = True  # builds observation_space (RenderSwitch)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.pos = np.zeros(2, np.float32)

    def _observation_spaces(self) -> dict:
        spaces = {"state": gym.spaces.Box(-1.0, 1.0, (2,), np.float32)}
        if self.render_images:
            spaces["image"] = gym.spaces.Box(0, 255, (self.size, self.size, 3), np.uint8)
        return spaces

    def _draw(self) -> np.ndarray:
        img = np.zeros((self.size, self.size, 3), np.uint8)
        r, c = ((1 - self.pos[1]) / 2 * (self.size - 1)).round(), ((self.pos[0] + 1) / 2 * (self.size - 1)).round()
        r, c = int(np.clip(r, 1, self.size - 2)), int(np.clip(c, 1, self.size - 2))
        img[r - 1:r + 2, c - 1:c + 2] = 255
        return img

    def _obs(self) -> dict:
        if not self.render_images:
            return {"state": self.pos.copy()}
        return {"state": self.pos.copy(), "image": self._draw()}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos = self.np_random.uniform(-1, 1, 2).astype(np.float32)
        return self._obs(), {"success": False}

    def step(self, action):
        self.pos = np.clip(self.pos + STEP * np.clip(np.asarray(action, np.float32), -1, 1), -1, 1).astype(np.float32)
        success = bool(np.linalg.norm(self.pos) < RADIUS)
        return self._obs(), float(success), success, False, {"success": success}

    def render(self):
        return self._draw()
