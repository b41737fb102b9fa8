"""The simulators are extras of the package (pyproject.toml): a command that needs a missing one stops
with one line naming the extra to install, instead of an ImportError's traceback.

- `roboverse`: pybullet, for the RoboVerse port (COG's Widow250 tasks);
- `mazes`: gymnasium-robotics and mujoco, for PointMaze / AntMaze (the default demo);
- `kitchen`: the same two, for Franka Kitchen;
- `sim`: all of them;
- `hil`: gym-hil (LeRobot's HIL-SERL simulator; needs mujoco < 3.9) and grpcio, for lerobot.rl's actor /
  learner with the ViVa reward step (`viva-hilserl`); lerobot itself names the extra when gym-hil is missing.
"""

from __future__ import annotations

import importlib

from viva_lerobot.errors import VivaError

PACKAGE = "viva-lerobot"


class MissingExtra(VivaError):
    """A simulator (or another optional package) that is not installed; the message names the extra."""


def install_hint(extra: str) -> str:
    return f"pip install '{PACKAGE}[{extra}]' (in a clone: pip install -e '.[{extra}]')"


def require(module: str, extra: str, what: str):
    """`module`, imported; not installed (or not importable): MissingExtra naming `extra`."""
    try:
        return importlib.import_module(module)
    except ImportError as e:
        missing = getattr(e, "name", None) or module
        raise MissingExtra(f"{what} needs {missing}, which is not installed ({type(e).__name__}: {e}): "
                           f"{install_hint(extra)}") from e
