"""RoboVerse's WidowX 250 pick-and-place and drawer tasks on PyBullet, as gymnasium environments.

A port of RoboVerse (github.com/avisingh599/roboverse, commit a443f79, MIT), the simulator of the
COG experiments, with its robot, objects, tray, drawers and camera packaged in `assets/`.
Importing this package registers the ids under the `viva/` namespace:

    import gymnasium as gym
    import viva_lerobot.envs.roboverse  # noqa: F401  (registers viva/Widow250PickTray-v0, ...)

    env = gym.make("viva/Widow250PickTray-v0")      # TimeLimit 40
    obs, info = env.reset(seed=0)                   # obs["image"]: (48, 48, 3) uint8, obs["state"]: (10,)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    info["success"]                                 # the task's flag (place_success_target here)

Scripted policies: `viva_lerobot.envs.roboverse.policies`. The original as a test oracle:
`benchmarks/roboverse_original.py`.
"""

from viva_lerobot.envs.roboverse.env import Widow250Env
from viva_lerobot.envs.roboverse.registration import ENV_IDS, full_id, register_all, task_of
from viva_lerobot.envs.roboverse.tasks import TASKS, Widow250Task

register_all()

__all__ = ["ENV_IDS", "TASKS", "Widow250Env", "Widow250Task", "full_id", "register_all", "task_of"]
