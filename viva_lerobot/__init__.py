"""viva-lerobot: video-trained value functions (ViVa) guiding online RL, on LeRobot datasets."""

__version__ = "0.1.0"

import os as _os
import sys as _sys


def clone_folder(name: str) -> str | None:
    """The repository's top-level folder `name` when this package runs from a clone, else None.

    A clone is this package's parent folder holding pyproject.toml and `name`/, while the package has no
    `name` of its own. An installed wheel has its `converters` and `recipes` inside the package
    (pyproject.toml's package-dir), so this is None there."""
    here = _os.path.dirname(_os.path.abspath(__file__))
    top = _os.path.dirname(here)
    folder = _os.path.join(top, name)
    if _os.path.exists(_os.path.join(here, name)) or not _os.path.isfile(_os.path.join(top, "pyproject.toml")):
        return None
    return folder if _os.path.isdir(folder) else None


class _CloneConverters:
    """`viva_lerobot.converters` from the clone's top-level `converters/` folder.

    The converters stay at the top of the repository (one module per data source) and are installed as
    `viva_lerobot.converters` through setuptools' package-dir (pyproject.toml), which a wheel and
    `pip install -e` honour. A clone run with PYTHONPATH=<clone> (the tests, CI, benchmarks) has no
    installer to map the folder, so this finder does, for that one name only: the rest of the
    repository's top (tests/, scripts/, recipes/) does not become part of the package, and no top-level
    `converters` package is imported. It is registered only in a clone (`clone_folder`), and first: the
    converters then always come from the clone this package was imported from, even where a shared
    environment holds an editable install of another clone (whose finder would map the name there)."""

    NAME = "viva_lerobot.converters"

    def __init__(self, folder: str):
        self.folder = folder

    def find_spec(self, fullname, path=None, target=None):
        if fullname != self.NAME:
            return None
        import importlib.util

        return importlib.util.spec_from_file_location(fullname, _os.path.join(self.folder, "__init__.py"),
                                                      submodule_search_locations=[self.folder])


def _register_clone_converters() -> None:
    folder = clone_folder("converters")
    if folder and _os.path.isfile(_os.path.join(folder, "__init__.py")) and not any(
            isinstance(f, _CloneConverters) for f in _sys.meta_path):
        _sys.meta_path.insert(0, _CloneConverters(folder))


_register_clone_converters()
