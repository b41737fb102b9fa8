"""One module per data source; importing this package registers every `--source.type`.

Imported as `viva_lerobot.converters` through the link viva_lerobot/converters (viva_lerobot/__init__.py says why).
The order of the imports is the order in which the types are registered and listed (--help, errors)."""
# ruff: noqa: I001

from viva_lerobot.converters import d4rl_maze, minari_maze, pointmaze
from viva_lerobot.converters import ego4d, video_folder
from viva_lerobot.converters import franka_kitchen
from viva_lerobot.converters import cog, roboverse

__all__ = ["cog", "d4rl_maze", "ego4d", "franka_kitchen", "minari_maze", "pointmaze", "roboverse", "video_folder"]
