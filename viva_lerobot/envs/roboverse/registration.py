"""The registered ids: gymnasium ids (RoboVerse's) of the tasks in tasks.py, under the `viva/` namespace.

The tasks themselves, RoboVerse's settings of each and the COG horizons, are `tasks.TASKS`.
"""

from __future__ import annotations

from viva_lerobot.envs.roboverse.tasks import TASKS, Widow250Task

NAMESPACE = "viva"
ENTRY_POINT = "viva_lerobot.envs.roboverse.env:Widow250Env"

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
