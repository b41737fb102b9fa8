"""Franka Kitchen's hinge and slide cabinets: the environment, its renderer and a scripted expert.

- `KitchenCabinetEnv`: gymnasium-robotics FrankaKitchen-v1 with one task, the method's settings
  (50 steps, sparse success reward, joint-velocity actions in [-1, 1]) and observations
  {"state": 59 floats, "image": uint8 RGB}.
- `KitchenRenderer`: the fast CPU rendering (no shadows, reflections or multisampling) that the
  datasets, the online observations and the value's goal images all use.
- `CabinetExpert`: the scripted expert (task-space waypoints, damped-least-squares IK).
- `rollout`: one episode of the expert with Gaussian action noise.
"""

from viva_lerobot.envs.kitchen.env import HORIZON, TASKS, KitchenCabinetEnv, task_error
from viva_lerobot.envs.kitchen.expert import CabinetExpert
from viva_lerobot.envs.kitchen.render import KitchenCamera, KitchenRenderer
from viva_lerobot.envs.kitchen.rollout import Rollout, rollout

__all__ = ["HORIZON", "TASKS", "CabinetExpert", "KitchenCabinetEnv", "KitchenCamera", "KitchenRenderer", "Rollout",
           "rollout", "task_error"]
