"""The registered ids: RoboVerse's settings of each (envs/registration.py) and the COG horizons.

Horizons are the `--max-path-length` of the COG experiments (40 for pick-and-place, 50 for the
drawer opened from closed, 80 when an obstacle must go first); Widow250DrawerOpenGrasp-v0 and
Widow250DoubleDrawerGraspNeutral-v0 (the drawer already open) are given 50.
"""

from __future__ import annotations

from viva_lerobot.envs.roboverse import scene as S
from viva_lerobot.envs.roboverse.env import Widow250Task

NAMESPACE = "viva"
ENTRY_POINT = "viva_lerobot.envs.roboverse.env:Widow250Env"

_PICK_TRAY = {"scene": "pick_place", "reward": "pick_place", "object_name": "shed", "object_scale": 0.7,
              "object_position_low": (0.49, 0.18, -0.30), "object_position_high": (0.75, 0.27, -0.30),
              "container": S.TRAY, "fixed_container_position": True, "use_neutral_action": True,
              "neutral_gripper_open": False}
_DOUBLE = {"scene": "double_drawer", "reward": "grasping", "drawer_position": (0.47, 0.2, -0.35)}

# task name -> task
TASKS: dict[str, Widow250Task] = {
    "pick_tray": Widow250Task(**_PICK_TRAY, horizon=40, description="put the object in the tray"),
    "place_tray": Widow250Task(**_PICK_TRAY, horizon=40, start_object_in_gripper=True,
                               description="put the object held in the gripper in the tray"),
    "drawer_open_grasp": Widow250Task(scene="drawer", reward="grasping", horizon=50,
                                      description="open the drawer and take the object out"),
    "double_drawer_open_grasp": Widow250Task(**_DOUBLE, horizon=50,
                                             description="open the bottom drawer and take the object out"),
    "double_drawer_grasp": Widow250Task(**_DOUBLE, horizon=50, start_opened=True,
                                        description="take the object out of the open bottom drawer"),
    "double_drawer_close_open_grasp": Widow250Task(
        **_DOUBLE, horizon=80, start_top_opened=True,
        description="close the top drawer, open the bottom drawer and take the object out"),
    "double_drawer_pick_place_open_grasp": Widow250Task(
        **_DOUBLE, horizon=80, blocking_object_in_tray=False,
        description="move the obstacle away, open the bottom drawer and take the object out"),
}

# gymnasium id (without the namespace) -> task name; the ids are RoboVerse's.
ENV_IDS = {
    "Widow250PickTray-v0": "pick_tray",
    "Widow250PlaceTray-v0": "place_tray",
    "Widow250DrawerOpenGrasp-v0": "drawer_open_grasp",
    "Widow250DoubleDrawerOpenGraspNeutral-v0": "double_drawer_open_grasp",
    "Widow250DoubleDrawerGraspNeutral-v0": "double_drawer_grasp",
    "Widow250DoubleDrawerCloseOpenGraspNeutral-v0": "double_drawer_close_open_grasp",
    "Widow250DoubleDrawerPickPlaceOpenGraspNeutral-v0": "double_drawer_pick_place_open_grasp",
}


def full_id(name: str) -> str:
    """`viva/<name>` for a bare RoboVerse id; a namespaced id unchanged."""
    return name if "/" in name else f"{NAMESPACE}/{name}"


def task_of(env_id: str) -> Widow250Task:
    """The task of a registered id (`viva/Widow250PickTray-v0` or `Widow250PickTray-v0`)."""
    bare = env_id.split("/", 1)[1] if env_id.startswith(f"{NAMESPACE}/") else env_id
    if bare not in ENV_IDS:
        raise KeyError(f"{env_id!r} is not a RoboVerse id of this toolkit; known: {sorted(ENV_IDS)}")
    return TASKS[ENV_IDS[bare]]


def register_all() -> None:
    import gymnasium as gym

    for env_id, task in ENV_IDS.items():
        gid = full_id(env_id)
        if gid not in gym.registry:
            gym.register(id=gid, entry_point=ENTRY_POINT, kwargs={"task": task},
                         max_episode_steps=TASKS[task].horizon, disable_env_checker=False)
