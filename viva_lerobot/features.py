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


def frame_shape(spec: dict) -> tuple[int, int, int]:
    """(H, W, 3) of an image / video feature, whichever order the dataset stores its shape in: LeRobot's
    converters and `lerobot-record` write (H, W, 3) with names [height, width, channels], its `gym_manipulator`
    recorder (3, H, W) with names [channels, height, width]; decoded frames are the same either way."""
    shape = tuple(int(x) for x in spec["shape"])
    names = [str(n) for n in (spec.get("names") or [])]
    channels_first = (names[:1] == ["channels"]) if len(names) == 3 else (shape[0] == 3 and shape[-1] != 3)
    if len(shape) != 3 or (shape[0] if channels_first else shape[2]) != 3:
        raise ValueError(f"an image feature must be (H, W, 3) or (3, H, W), got shape {shape} (names {names})")
    return (shape[1], shape[2], 3) if channels_first else shape


def as_frames_feature(spec: dict) -> dict:
    """An image / video feature with its shape as (H, W, 3) (`frame_shape`), as the frame cache holds it; any
    other feature as it is."""
    if spec.get("dtype") not in ("video", "image"):
        return spec
    return {**spec, "shape": frame_shape(spec), "names": ["height", "width", "channels"]}
