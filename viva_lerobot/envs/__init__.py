"""Simulated environments the toolkit packages itself (one subpackage per simulator), registered on
import (like LeRobot's gym-pusht).

- `viva/PixelReach-v0` (`toy.py`): a point to move onto a target, seen as a small image; a task
  that a pixel agent learns in a few hundred updates, for tests of the image RL path.
- The RoboVerse port (`viva_lerobot.envs.roboverse`) and the Franka Kitchen tasks
  (`viva_lerobot.envs.kitchen`) register themselves when imported.
- `gym_hil/PandaPickCubeScripted-v0` (`gym_hil_operator.py`): gym-hil's pick-cube with a scripted operator in
  place of the keyboard, for LeRobot's own recorder (needs the `hil` extra when made, not when registered).
"""

from gymnasium.envs.registration import register, registry

if "viva/PixelReach-v0" not in registry:
    register(id="viva/PixelReach-v0", entry_point="viva_lerobot.envs.toy:PixelReach", max_episode_steps=3)

# gymnasium and numpy only: gym-hil is imported when the env is made
from viva_lerobot.envs import gym_hil_operator

if gym_hil_operator.ENV_ID not in registry:
    register(id=gym_hil_operator.ENV_ID, entry_point="viva_lerobot.envs.gym_hil_operator:make_scripted_pick_cube",
             max_episode_steps=gym_hil_operator.MAX_STEPS)
