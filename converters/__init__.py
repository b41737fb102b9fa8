"""One module per data source; importing this package registers every `--source.type`.

Installed as `viva_lerobot.converters` (pyproject.toml's package-dir; from a clone: viva_lerobot/__init__.py)."""

from viva_lerobot.converters import (
    cog,
    d4rl_maze,
    ego4d,
    franka_kitchen,
    minari_maze,
    pointmaze,
    roboverse,
    video_folder,
)

__all__ = ["cog", "d4rl_maze", "ego4d", "franka_kitchen", "minari_maze", "pointmaze", "roboverse", "video_folder"]
