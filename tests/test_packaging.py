"""The package installs like any Python package: a wheel built from the clone, and `pip install -e`.

Both are installed into fresh venvs without downloading anything: `pip install --no-deps`, with a `.pth`
file that puts this environment's site-packages (the dependencies) after the venv's own. Each is then
used as a user would, outside the clone (a temporary working folder, no PYTHONPATH).
"""

import importlib.util
import os
import shutil
import subprocess
import sys
import sysconfig
import tomllib
import zipfile
from pathlib import Path

import pytest
from conftest import ROOT

PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
SCRIPTS = sorted(PYPROJECT["project"]["scripts"])
SITE = sysconfig.get_paths()["purelib"]  # this environment's site-packages: the dependencies


def _source_copy(tmp_path: Path) -> Path:
    """What the wheel is built from, copied, so that the build leaves nothing in the checkout."""
    src = tmp_path / "src"
    for d in ("viva_lerobot", "converters", "recipes"):
        shutil.copytree(ROOT / d, src / d, symlinks=True, ignore=shutil.ignore_patterns("__pycache__"))
    for f in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / f, src / f)
    return src


def _venv(path: Path) -> Path:
    """A fresh venv whose own site-packages comes first, then this environment's (for the dependencies)."""
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(path)], check=True)
    py = path / "bin" / "python"
    site = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          check=True, capture_output=True, text=True).stdout.strip()
    Path(site, "_viva_test_dependencies.pth").write_text(SITE + "\n")
    return py


def _pip(py: Path, *args: str, cwd: Path):
    r = subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "-q", "--no-deps",
                        "--no-index", "--no-build-isolation", *args], capture_output=True, text=True, cwd=cwd,
                       check=False)
    assert r.returncode == 0, r.stderr[-3000:]


def _user_env() -> dict:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    return {**env, "OMP_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1"}


def _python(py: Path, code: str, cwd: Path) -> str:
    r = subprocess.run([str(py), "-c", code], capture_output=True, text=True, cwd=cwd, env=_user_env(), timeout=120,
                       check=False)
    assert r.returncode == 0, r.stderr[-3000:]
    return r.stdout


def test_every_package_folder_is_listed_in_pyproject():
    """pyproject.toml lists the packages by hand (the converters and recipes are the top of the repository,
    linked into the package): a package folder that is not listed would be missing from the wheel."""
    listed = set(PYPROJECT["tool"]["setuptools"]["packages"])
    assert "package-dir" not in PYPROJECT["tool"]["setuptools"]  # the links do it, for a clone as for a wheel
    for name in ("converters", "recipes"):
        link = ROOT / "viva_lerobot" / name
        assert link.is_symlink() and link.resolve() == (ROOT / name).resolve(), link
    found = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "viva_lerobot").rglob("__init__.py")}
    found |= {"viva_lerobot." + ".".join(p.parent.relative_to(ROOT).parts)
              for p in (ROOT / "converters").rglob("__init__.py")}
    assert found | {"viva_lerobot.recipes"} == listed
    assert not any(name == "converters" or name.startswith("converters.") for name in listed)


def test_the_clone_imports_its_converters_as_viva_lerobot_converters():
    """Run from the clone (PYTHONPATH, as here), `viva_lerobot.converters` is the top-level folder, and no
    top-level `converters` package is imported by the toolkit."""
    import viva_lerobot.converters
    import viva_lerobot.scripts.convert
    from viva_lerobot.recipe_files import recipe_path

    assert Path(viva_lerobot.converters.__file__).resolve() == (ROOT / "converters" / "__init__.py").resolve()
    pointmaze = Path(sys.modules["viva_lerobot.converters.pointmaze"].__file__)
    assert pointmaze.resolve() == (ROOT / "converters" / "pointmaze.py").resolve()
    assert "converters" not in sys.modules
    assert recipe_path("rl_pointmaze_corrupt").resolve() == (ROOT / "recipes" / "rl_pointmaze_corrupt.yaml").resolve()


def test_the_recipe_path_keeps_files_and_finds_packaged_names(tmp_path, monkeypatch):
    from viva_lerobot.recipe_files import recipe_names, recipe_path

    monkeypatch.chdir(tmp_path)
    packaged = ROOT / "recipes" / "rl_pointmaze_corrupt.yaml"
    assert "rl_pointmaze_corrupt" in recipe_names()
    for name in ("rl_pointmaze_corrupt", "rl_pointmaze_corrupt.yaml", "recipes/rl_pointmaze_corrupt.yaml"):
        assert recipe_path(name).resolve() == packaged.resolve()
    own = tmp_path / "recipes" / "rl_pointmaze_corrupt.yaml"  # a file of that name here wins
    own.parent.mkdir()
    own.write_text("steps: 5\n")
    assert recipe_path("recipes/rl_pointmaze_corrupt.yaml") == Path("recipes/rl_pointmaze_corrupt.yaml")
    for missing in ("no_such_recipe", "elsewhere/rl_pointmaze_corrupt.yaml", str(tmp_path / "none.yaml")):
        assert recipe_path(missing) == Path(missing)  # left as given, for the caller's "not found"


def test_the_wheel_and_the_editable_install_work_outside_the_clone(tmp_path):
    src = _source_copy(tmp_path)
    wheels = tmp_path / "wheels"
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "-w",
                        str(wheels), str(src)], capture_output=True, text=True, cwd=tmp_path, check=False)
    assert r.returncode == 0, r.stderr[-3000:]
    wheel = next(wheels.glob("viva_lerobot-*.whl"))
    with zipfile.ZipFile(wheel) as z:
        names = z.namelist()
    tops = {n.split("/")[0] for n in names}
    assert tops == {"viva_lerobot", wheel.name.split("-py3")[0] + ".dist-info"}, tops  # no top-level converters
    assert "viva_lerobot/converters/pointmaze.py" in names
    assert {f"viva_lerobot/recipes/{p.name}" for p in (ROOT / "recipes").glob("*.yaml")} <= set(names)

    py = _venv(tmp_path / "venv")
    _pip(py, str(wheel), cwd=tmp_path)
    user = tmp_path / "user"  # the user's working folder: no recipes/, no converters/
    user.mkdir()
    site = Path(_python(py, "import viva_lerobot, os; print(os.path.dirname(viva_lerobot.__file__))", user).strip())
    assert site.parent != ROOT and site.is_relative_to(tmp_path / "venv")
    out = _python(py, (
        "import importlib.util, viva_lerobot, viva_lerobot.converters as c, viva_lerobot.scripts.convert\n"
        "from viva_lerobot.recipe_files import recipe_path\n"
        "assert importlib.util.find_spec('converters') is None, 'a top-level converters package is installed'\n"
        "print(c.__file__); print(recipe_path('recipes/rl_pointmaze_corrupt.yaml'))\n"), user).split()
    assert out == [str(site / "converters" / "__init__.py"), str(site / "recipes" / "rl_pointmaze_corrupt.yaml")]

    for script in SCRIPTS:  # every console command the wheel installs
        r = subprocess.run([str(tmp_path / "venv" / "bin" / script), "--help"], capture_output=True, text=True,
                           cwd=user, env=_user_env(), timeout=120, check=False)
        assert r.returncode == 0 and r.stdout.startswith(f"usage: {script}"), (script, r.stderr[-2000:])
    # A command reading a packaged recipe by name: the sweep recipe, and the RL recipe that it names as
    # `recipes/rl_pointmaze_corrupt.yaml`; nothing has run, so it stops at "no finished run".
    r = subprocess.run([str(tmp_path / "venv" / "bin" / "viva-sweep"), "--config_path=sweep_pointmaze_corrupt",
                        "--launch=false", f"--runs_dir={user / 'runs'}"], capture_output=True, text=True, cwd=user,
                       env=_user_env(), timeout=120, check=False)
    assert r.returncode == 2 and "no finished run under" in r.stderr and "pointmaze_corrupt" in r.stderr, r.stderr

    # `pip install -e` of the clone (here its copy): the converters and recipes of the copy, mapped.
    py_e = _venv(tmp_path / "venv_e")
    _pip(py_e, "-e", str(src), cwd=tmp_path)
    out = _python(py_e, (
        "import importlib.util, viva_lerobot.converters as c\n"
        "from viva_lerobot.recipe_files import recipe_path\n"
        "assert importlib.util.find_spec('converters') is None\n"
        "import os; print(os.path.realpath(c.__file__)); print(os.path.realpath(recipe_path('rl_pointmaze_corrupt')))\n"),
        user).split()
    assert out == [os.path.realpath(src / "converters" / "__init__.py"),
                   os.path.realpath(src / "recipes" / "rl_pointmaze_corrupt.yaml")]


def test_a_missing_simulator_is_one_line_naming_its_extra(tmp_path, monkeypatch, capsys):
    from viva_lerobot.envs.kitchen.env import task_goal
    from viva_lerobot.envs.roboverse.scene import Client
    from viva_lerobot.extras import MissingExtra
    from viva_lerobot.mazes import MazeGrid, make_maze_env
    from viva_lerobot.scripts.convert import main

    monkeypatch.setitem(sys.modules, "gymnasium_robotics", None)  # makes `import gymnasium_robotics` fail
    monkeypatch.setitem(sys.modules, "pybullet", None)
    with pytest.raises(MissingExtra, match=r"pip install 'viva-lerobot\[mazes\]'"):
        make_maze_env("PointMaze_Medium-v3")
    with pytest.raises(MissingExtra, match=r"pip install 'viva-lerobot\[mazes\]'"):
        MazeGrid.from_name("medium")
    with pytest.raises(MissingExtra, match=r"Franka Kitchen needs gymnasium_robotics.*\[kitchen\]"):
        task_goal("microwave")
    with pytest.raises(MissingExtra, match=r"pip install 'viva-lerobot\[roboverse\]'"):
        Client()
    with pytest.raises(SystemExit) as e:  # the command: one line, exit 2
        main(["--source.type=pointmaze", "--source.episodes=2", "--source.episode_length=5", "--dataset.repo_id=t/x",
              f"--dataset.root={tmp_path / 'data'}", "--progress=false"])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("viva-convert: error: ") and "viva-lerobot[mazes]" in err[0], err


@pytest.mark.skipif(importlib.util.find_spec("sheeprl") is None, reason="sheeprl is not installed")
def test_sheeprl_requirements_are_the_dreamer_extra():
    """sheeprl is installed with --no-deps: the adapter checks the `dreamer` extra's packages itself."""
    from viva_lerobot.rl.dreamer import SHEEPRL_NEEDS

    extra = {r.split(">")[0].split("<")[0].split("=")[0].strip()
             for r in PYPROJECT["project"]["optional-dependencies"]["dreamer"]}
    assert set(SHEEPRL_NEEDS.values()) == extra


def test_the_core_imports_without_any_simulator():
    """Without the simulator extras, every command and the reward model still import (their simulators
    are imported only by the code that runs them)."""
    code = ("import sys, importlib.abc\n"
            "class Block(importlib.abc.MetaPathFinder):\n"
            "    def find_spec(self, name, path=None, target=None):\n"
            "        if name.split('.')[0] in ('pybullet', 'pybullet_data', 'mujoco', 'gymnasium_robotics'):\n"
            "            raise ModuleNotFoundError(name)\n"
            "sys.meta_path.insert(0, Block())\n"
            "import importlib, tomllib\n"
            f"for target in {sorted(PYPROJECT['project']['scripts'].values())!r}:\n"
            "    importlib.import_module(target.split(':')[0])\n"
            "import viva_lerobot.converters, viva_lerobot.rewards.modeling_viva_icvf, viva_lerobot.value_curve\n"
            "import viva_lerobot.envs, viva_lerobot.rl.envs, viva_lerobot.icvf.trainer\n"
            "print('ok')\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120,
                       env={**_user_env(), "PYTHONPATH": str(ROOT)}, check=False)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr[-3000:]
