"""The `render_images` switch every toolkit env has (RoboVerse, Franka Kitchen, the toy task).

Rendering is the costliest part of a step, so the RL runner turns it off where neither the agent nor
the value reads images. The env gives its observation spaces in `_observation_spaces()`, with "image"
only while `render_images` is on (its observations follow the same flag); setting the switch rebuilds
`observation_space` from them.
"""

from __future__ import annotations

import gymnasium as gym


class RenderSwitch:
    """Mixin for a gymnasium env: `render_images` False gives observations (and an observation space)
    without "image". On by default."""

    _render_images: bool = True

    @property
    def render_images(self) -> bool:
        """False: observations (and the observation space) without "image"."""
        return self._render_images

    @render_images.setter
    def render_images(self, on: bool) -> None:
        self._render_images = bool(on)
        self.observation_space = gym.spaces.Dict(self._observation_spaces())

    def _observation_spaces(self) -> dict[str, gym.Space]:
        """The env's observation spaces by key, "image" among them only while `render_images` is on."""
        raise NotImplementedError
