"""The one place where the dataset schema's feature keys are defined.

Every converter writes these keys and every trainer reads them; LeRobot's own constants are
used where they exist so the datasets look like any other LeRobot dataset.
"""

from __future__ import annotations

OBS_STATE = "observation.state"
OBS_IMAGE = "observation.image"
OBS_IMAGES_PREFIX = "observation.images."
ACTION = "action"
REWARD = "next.reward"
DONE = "next.done"
# Named extras.
GOAL = "observation.goal"  # the goal the data collector was steering to (xy for mazes)
SUCCESS = "next.success"  # the source's own success flag at that step
TERMINAL = "next.terminal"  # the source's terminal flag (the task ended there; not a time limit)
OBJECT_POSITION = "observation.object_position"  # a simulator's object pose (RoboVerse/COG)
OBJECT_ORIENTATION = "observation.object_orientation"
INFO_PREFIX = "next.info."  # the simulator's per-step info flags, `next.info.<name>` (COG: grasp_success, ...)

# Columns that LeRobot adds to every dataset by itself.
LEROBOT_INDEX_KEYS = ("timestamp", "frame_index", "episode_index", "index", "task_index")


def image_key(camera: str | None = None) -> str:
    """`observation.image` for a single camera, `observation.images.<camera>` otherwise."""
    return OBS_IMAGE if camera is None else OBS_IMAGES_PREFIX + camera


def info_key(name: str) -> str:
    return INFO_PREFIX + name


def is_image_key(key: str) -> bool:
    return key == OBS_IMAGE or key.startswith(OBS_IMAGES_PREFIX)


def state_feature(dim: int, names: list[str] | None = None) -> dict:
    return {"dtype": "float32", "shape": (dim,), "names": names}


def vector_feature(dim: int, names: list[str] | None = None, dtype: str = "float32") -> dict:
    return {"dtype": dtype, "shape": (dim,), "names": names}


def scalar_feature(dtype: str = "float32") -> dict:
    return {"dtype": dtype, "shape": (1,), "names": None}


def image_feature(height: int, width: int, video: bool = True) -> dict:
    return {
        "dtype": "video" if video else "image",
        "shape": (height, width, 3),
        "names": ["height", "width", "channels"],
    }
