"""One module per data source; importing this package registers every `--source.type`."""

from converters import d4rl_maze, minari_maze, pointmaze  # noqa: F401
from converters import ego4d, video_folder  # noqa: F401
from converters import franka_kitchen  # noqa: F401
from converters import cog, roboverse  # noqa: F401
