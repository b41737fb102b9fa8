"""viva-lerobot: video-trained value functions (ViVa) guiding online RL, on LeRobot datasets."""

__version__ = "0.1.0"

from viva_lerobot.sysutil import cpu_defaults as _cpu_defaults

_cpu_defaults()  # before torch is imported: OpenMP reads its wait policy once (sysutil.cpu_defaults)
