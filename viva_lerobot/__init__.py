"""viva-lerobot: video-trained value functions (ViVa) guiding online RL, on LeRobot datasets.

The converters (one module per data source) and the recipes live at the top of the repository, as the
user's layout has them; `viva_lerobot/converters` and `viva_lerobot/recipes` are symbolic links to them
(committed to git), so `viva_lerobot.converters` and the packaged recipes are the same files in a clone run
with PYTHONPATH=<clone>, in `pip install -e` and in the wheel (setuptools copies what the links point at).
A link is the plainest way to keep that layout: no import hook, no package-dir mapping that only an
installer honours. (On Windows, git needs `core.symlinks` for them.)
"""

__version__ = "0.1.0"
