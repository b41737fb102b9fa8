"""scripts/env.sh's choice of interpreter (its FIND-PYTHON block), run by bash with fake interpreters:
shell scripts on a PATH of their own that print the version they stand for, as `python -c` would.

No environment is built: only the selection is run (any Python >= 3.12, lerobot 0.6.1's bound; 3.12
first when several are there; VIVA_PYTHON when it is new enough; one error line naming the bound).
"""

from __future__ import annotations

import re
import shutil
import subprocess
import tomllib
from importlib.metadata import metadata
from pathlib import Path

import pytest
from conftest import ROOT

ENV_SH = ROOT / "scripts" / "env.sh"
BASH = shutil.which("bash")
pytestmark = pytest.mark.skipif(BASH is None, reason="bash not found")


def _block() -> str:
    text = ENV_SH.read_text()
    m = re.search(r"^# FIND-PYTHON.*?^# END-FIND-PYTHON$", text, re.DOTALL | re.MULTILINE)
    assert m, "scripts/env.sh has no FIND-PYTHON block"
    return m.group(0)


def _shim(path: Path, version: str | None) -> Path:
    """An executable that answers like a Python of `version` (None: one that fails to run)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(f"#!/bin/sh\necho {version}\n" if version else "#!/bin/sh\nexit 1\n")
    path.chmod(0o755)
    return path


def _find(tmp_path: Path, on_path: dict[str, str | None], viva_python: str | None = None,
          fixed: tuple[Path, ...] = ()) -> subprocess.CompletedProcess:
    """find_python with only `on_path` on PATH (name -> version) and `fixed` as the fixed locations."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir(exist_ok=True)
    for name, version in on_path.items():
        _shim(bin_dir / name, version)
    block = tmp_path / "find_python.sh"
    block.write_text(_block())
    fixed_list = " ".join(f"'{p}'" for p in fixed)
    script = f"set -euo pipefail; source '{block}'; PY_FIXED=({fixed_list}); find_python"
    env = {"PATH": str(bin_dir)}
    if viva_python is not None:
        env["VIVA_PYTHON"] = viva_python
    return subprocess.run([BASH, "-c", script], capture_output=True, text=True, env=env, timeout=60, check=False)


def _chosen(tmp_path: Path, *args, **kwargs) -> str:
    r = _find(tmp_path, *args, **kwargs)
    assert r.returncode == 0, r.stderr
    return Path(r.stdout.strip()).name


def test_a_newer_python_is_accepted(tmp_path):
    assert _chosen(tmp_path, {"python3.13": "3.13"}) == "python3.13"


def test_plain_python3_is_accepted_when_new_enough(tmp_path):
    assert _chosen(tmp_path, {"python3": "3.14"}) == "python3"


def test_python_3_12_is_preferred_when_several_are_there(tmp_path):
    assert _chosen(tmp_path, {"python3": "3.13", "python3.13": "3.13", "python3.14": "3.14",
                              "python3.12": "3.12"}) == "python3.12"


def test_the_oldest_newer_python_comes_first_without_3_12(tmp_path):
    assert _chosen(tmp_path, {"python3": "3.14", "python3.14": "3.14", "python3.13": "3.13"}) == "python3.13"


def test_a_fixed_location_3_12_comes_before_newer_ones_on_path(tmp_path):
    fixed = _shim(tmp_path / "opt" / "python3.12", "3.12")
    r = _find(tmp_path, {"python3.13": "3.13"}, fixed=(tmp_path / "nowhere" / "python3.12", fixed))
    assert r.returncode == 0 and r.stdout.strip() == str(fixed), r.stderr


def test_names_that_lie_or_fail_are_skipped(tmp_path):
    # python3.12 that is really 3.11 (a stale link), a shim that fails (pyenv without that version),
    # and a garbled answer: none is taken.
    assert _chosen(tmp_path, {"python3.12": "3.11", "python3.13": None, "python3.14": "3.x",
                              "python3": "3.15"}) == "python3"


def test_viva_python_wins_when_new_enough_and_is_skipped_when_too_old(tmp_path):
    mine = _shim(tmp_path / "mine" / "python", "3.13")
    r = _find(tmp_path, {"python3.12": "3.12"}, viva_python=str(mine))
    assert r.returncode == 0 and r.stdout.strip() == str(mine), r.stderr
    old = _shim(tmp_path / "old" / "python", "3.11")
    assert _chosen(tmp_path, {"python3.12": "3.12"}, viva_python=str(old)) == "python3.12"


def test_no_python_new_enough_is_one_error_line_naming_the_bound(tmp_path):
    r = _find(tmp_path, {"python3": "3.11", "python3.11": "3.11", "python3.12": None, "python2.7": "2.7"})
    assert r.returncode == 1 and r.stdout == ""
    err = r.stderr.strip()
    assert len(err.splitlines()) == 1 and err.startswith("error: Python >= 3.12 not found"), err
    assert "lerobot 0.6.1" in err and "VIVA_PYTHON" in err


def test_the_bound_is_lerobots_and_the_projects():
    pmin = re.search(r"^PY_MIN=(\S+)", _block(), re.MULTILINE).group(1)
    assert metadata("lerobot")["Requires-Python"].replace(" ", "") == f">={pmin}"
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert project["requires-python"].replace(" ", "") == f">={pmin}"
