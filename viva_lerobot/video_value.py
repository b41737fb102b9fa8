"""The old name of `viva_lerobot.value_curve` (the value curve of a video file), kept for one release.

Importing it warns (DeprecationWarning); every name, public or private, is the new module's.
"""

import warnings

from viva_lerobot import value_curve as _new
from viva_lerobot.value_curve import *

warnings.warn("viva_lerobot.video_value is now viva_lerobot.value_curve; the old name goes in the next "
              "release", DeprecationWarning, stacklevel=2)


def __getattr__(name: str):
    return getattr(_new, name)
