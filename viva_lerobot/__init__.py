"""viva-lerobot: video-trained value functions (ViVa) guiding online RL, on LeRobot datasets."""

__version__ = "0.1.0"
