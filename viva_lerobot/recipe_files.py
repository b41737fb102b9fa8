"""The recipes (`recipes/*.yaml`): found in the working folder, in the clone, or inside the installed package.

The recipes live at the top of the repository and are `viva_lerobot/recipes/` through a symbolic link
(viva_lerobot/__init__.py), in a clone as in the wheel, so `viva-demo`, `viva-sweep` and `--config_path` work from an installed
package as from a clone. `recipe_path` keeps any path that names a file; a path that does not (a bare
name such as `rl_pointmaze_corrupt` or `rl_pointmaze_corrupt.yaml`, or `recipes/<name>.yaml` outside the
clone) is looked up among the packaged recipes; anything else is returned as it was, for the caller's
"not found" error.
"""

from __future__ import annotations

import importlib.resources
from pathlib import Path

SUFFIX = ".yaml"


def recipes_dir() -> Path | None:
    """The folder of the packaged recipes (`viva_lerobot/recipes`: the clone's `recipes/` through its link, or
    the installed wheel's copy), or None where it is missing."""
    packaged = importlib.resources.files("viva_lerobot") / "recipes"
    return packaged if isinstance(packaged, Path) and packaged.is_dir() else None


def recipe_names() -> list[str]:
    """The packaged recipes' names (file names without `.yaml`), sorted."""
    folder = recipes_dir()
    return sorted(p.stem for p in folder.glob(f"*{SUFFIX}")) if folder else []


def recipe_path(path: str | Path) -> Path:
    """`path` when it names a file; else the packaged recipe it names (see the module docstring)."""
    p = Path(path)
    if p.is_file() or p.is_absolute():
        return p
    parts = p.parts
    if len(parts) == 1 or (len(parts) == 2 and parts[0] == "recipes"):
        folder = recipes_dir()
        name = parts[-1] if parts[-1].endswith(SUFFIX) else parts[-1] + SUFFIX
        if folder is not None and (folder / name).is_file():
            return folder / name
    return p
