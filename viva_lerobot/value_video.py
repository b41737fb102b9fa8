"""The old name of `viva_lerobot.curve_video` (an mp4 of frames beside their value curve), kept for one
release.

Importing it warns (DeprecationWarning); every name, public or private, is the new module's.
"""

import warnings

from viva_lerobot import curve_video as _new
from viva_lerobot.curve_video import *

warnings.warn("viva_lerobot.value_video is now viva_lerobot.curve_video; the old name goes in the next "
              "release", DeprecationWarning, stacklevel=2)


def __getattr__(name: str):
    return getattr(_new, name)
