"""What differs between the registered ids: `Widow250Task`, and TASKS, RoboVerse's settings of each.

The settings are RoboVerse's envs/registration.py with its classes' defaults. Horizons are the
`--max-path-length` of the COG experiments (40 for pick-and-place, 50 for the drawer opened from
closed, 80 when an obstacle must go first); Widow250DrawerOpenGrasp-v0 and
Widow250DoubleDrawerGraspNeutral-v0 (the drawer already open) are given 50.

The floor below `env.py` (the environment, which takes a task or a task's name) and
`registration.py` (the tasks' gymnasium ids).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from viva_lerobot.envs.roboverse import scene as S

SCENES = ("pick_place", "drawer", "double_drawer")
REWARDS = {"pick_place": "place_success_target", "grasping": "grasp_success_target"}


@dataclass(frozen=True)
class Widow250Task:
    """What one environment id sets (RoboVerse's envs/registration.py, with its classes' defaults)."""

    scene: str  # "pick_place" (a container), "drawer" (one drawer) or "double_drawer"
    reward: str  # "pick_place" (the object in the container) or "grasping" (the object grasped)
    horizon: int  # the TimeLimit of the registered id (the COG experiments' max path length)
    description: str  # a sentence for datasets
    object_name: str = "ball"
    object_scale: float = 0.75
    object_orientation: tuple = S.DEFAULT_OBJECT_QUAT
    # pick_place only (drawer scenes place the object over the drawer, from its position)
    object_position_low: tuple = (0.5, 0.18, -0.30)
    object_position_high: tuple = (0.7, 0.27, -0.30)
    container: S.ContainerConfig | None = None
    fixed_container_position: bool = False
    start_object_in_gripper: bool = False
    use_neutral_action: bool = True
    neutral_gripper_open: bool = True
    # drawer scenes
    drawer_position: tuple = (0.5, 0.2, -0.35)
    drawer_orientation: tuple = S.QUAT_Z90
    start_opened: bool = False
    start_top_opened: bool = False  # double_drawer: the top drawer starts half open (blocking the bottom one)
    blocking_object_in_tray: bool = True  # double_drawer: the gatorade bottle in the side tray, else on the drawer

    def __post_init__(self):
        if self.scene not in SCENES:
            raise ValueError(f"scene must be one of {SCENES}, got {self.scene!r}")
        if self.reward not in REWARDS:
            raise ValueError(f"reward must be one of {sorted(REWARDS)}, got {self.reward!r}")
        if self.scene == "pick_place" and self.container is None:
            raise ValueError("a pick_place task needs a container")

    @property
    def success_key(self) -> str:
        """The info flag that is the task's success (and its reward)."""
        return REWARDS[self.reward]

    def object_range(self) -> tuple[np.ndarray, np.ndarray]:
        """Where the object may start: the task's box, or (drawers) 12 cm past the drawer, +-1.5 cm in x."""
        if self.scene == "pick_place":
            return np.asarray(self.object_position_low, float), np.asarray(self.object_position_high, float)
        # Widow250DrawerEnv.get_obj_pos_high_low with a left-opening drawer, same arithmetic.
        base = np.array(tuple(self.drawer_position[:2]) + (-0.2,))
        high = base + np.array((0.12, 0, 0))
        low = base - np.array((-0.12, 0, 0))
        high[0] = high[0] + 0.015
        low[0] = low[0] - 0.015
        return low, high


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
