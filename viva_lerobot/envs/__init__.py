"""Simulated environments the toolkit packages itself (one subpackage per simulator), registered on
import (like LeRobot's gym-pusht).

- `viva/PixelReach-v0` (`toy.py`): a point to move onto a target, seen as a small image; a task
  that a pixel agent learns in a few hundred updates, for tests of the image RL path.
- The RoboVerse port (`viva_lerobot.envs.roboverse`) and the Franka Kitchen tasks
  (`viva_lerobot.envs.kitchen`) register themselves when imported.
"""

from gymnasium.envs.registration import register, registry

if "viva/PixelReach-v0" not in registry:
    register(id="viva/PixelReach-v0", entry_point="viva_lerobot.envs.toy:PixelReach", max_episode_steps=3)
