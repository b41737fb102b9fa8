#!/usr/bin/env bash
# Create or reuse the project's Python environment and print its path.
# The environment lives outside the clone, in a cache folder keyed by a hash of the
# dependency files, so CI and later runs on the same machine reuse it (pybullet builds
# from source on Python 3.12 and takes minutes); a new machine builds it from nothing.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cache="${VIVA_CACHE:-$HOME/.cache/viva-lerobot}"

# FIND-PYTHON (tests/test_env_script.py runs this block with fake interpreters)
# The interpreter: VIVA_PYTHON if it is new enough, else the first Python >= PY_MIN found, 3.12 first
# (the version the environment and the results were made with), then newer ones, then `python3`.
PY_MIN=3.12  # lerobot 0.6.1's Requires-Python: >=3.12 (and pyproject.toml's requires-python)
PY_FIXED=(/root/.pyenv/versions/3.12*/bin/python3.12 /usr/bin/python3.12 /usr/local/bin/python3.12)

python_ok() {  # $1: a command; true when it runs and is a Python >= PY_MIN
  local v major minor
  command -v "$1" >/dev/null 2>&1 || return 1
  v=$("$1" -c 'import sys; print("%d.%d" % sys.version_info[:2])' 2>/dev/null) || return 1
  major=${v%%.*} minor=${v#*.}
  [[ $major =~ ^[0-9]+$ && $minor =~ ^[0-9]+$ ]] || return 1
  (( major > ${PY_MIN%%.*} || (major == ${PY_MIN%%.*} && minor >= ${PY_MIN#*.}) ))
}

find_python() {
  local c
  for c in "${VIVA_PYTHON:-}" python3.12 ${PY_FIXED[@]+"${PY_FIXED[@]}"} python3.{13..19} python3; do
    [ -n "$c" ] || continue
    if python_ok "$c"; then
      command -v "$c"; return 0
    fi
  done
  echo "error: Python >= $PY_MIN not found (lerobot 0.6.1 needs Python >= $PY_MIN); set VIVA_PYTHON=/path/to/python3.12 (or a newer python3)" >&2
  return 1
}
# END-FIND-PYTHON

# The key covers what decides the environment's contents: the dependency lists in pyproject.toml
# (not the rest of it, so adding a console command does not rebuild) and the build steps below.
deps=$("$(find_python)" -c 'import tomllib,json,sys; p=tomllib.load(open(sys.argv[1],"rb"))["project"]; print(json.dumps([p["dependencies"], p.get("optional-dependencies")], sort_keys=True))' "$here/pyproject.toml")
key=$( { echo "$deps"; sed -n '/^# BUILD-STEPS/,/^# END-BUILD-STEPS/p' "$here/scripts/env.sh"; } | sha256sum | cut -c1-16)
venv="$cache/venv-$key"

# System libraries: FFmpeg's shared libraries let torchcodec load (faster video decoding than
# PyAV); EGL lets MuJoCo render without a GPU. Installed only when missing and we are root.
if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
  if ! ldconfig -p | grep -q libavcodec || ! ldconfig -p | grep -q libEGL.so.1; then
    echo "[env] installing ffmpeg and EGL system libraries" >&2
    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
        ffmpeg libegl1 libegl-mesa0 >/dev/null) >&2 || echo "[env] warning: apt-get failed; video decoding falls back to PyAV" >&2
  fi
fi

# BUILD-STEPS (everything from here on is part of the cache key)
if [ ! -f "$venv/.complete" ]; then
  py=$(find_python)
  echo "[env] building $venv with $py (first time: a few minutes)" >&2
  rm -rf "$venv.tmp"
  mkdir -p "$cache"
  "$py" -m venv "$venv.tmp"
  "$venv.tmp/bin/pip" install -q --upgrade pip >&2
  # Install the dependencies (not the project itself: it is installed editable from the clone
  # in use, below, so one cached environment serves every clone with the same dependencies).
  "$venv.tmp/bin/pip" install -q -e "$here[dev]" >&2
  # The DreamerV2 baseline: sheeprl without its own requirements (its opencv-python would sit beside
  # lerobot's opencv-python-headless, its moviepy downgrade pillow); the `dreamer` extra, part of `dev`,
  # has what it imports (pyproject.toml).
  "$venv.tmp/bin/pip" install -q --no-deps "sheeprl==0.8.4" >&2
  # gym-hil (LeRobot's HIL-SERL simulator) for tests/test_reward_step_gym_hil.py: it needs mujoco < 3.9, the
  # results were made with 3.11, so both go to a folder of their own that only that test puts on its path
  # (`make test`); their other requirements are in the environment already.
  "$venv.tmp/bin/pip" install -q --no-deps --target "$venv.tmp/hil-overlay" "gym-hil==0.1.14" "mujoco==3.8.1" >&2
  "$venv.tmp/bin/pip" uninstall -q -y viva-lerobot >&2
  rm -rf "$venv"
  mv "$venv.tmp" "$venv"
  # venv scripts hard-code the folder they were built in: rebuild the shebangs after the move.
  sed -i "s|$venv.tmp|$venv|g" "$venv"/bin/* 2>/dev/null || true
  touch "$venv/.complete"
fi
# END-BUILD-STEPS
# Point the environment at this clone (cheap: no dependency resolution); again whenever
# pyproject.toml changes, so new console commands appear.
stamp="$venv/.installed-$( { echo "$here"; cat "$here/pyproject.toml"; } | sha256sum | cut -c1-16)"
if [ ! -f "$stamp" ] || ! "$venv/bin/python" -P -c "import viva_lerobot, os, sys; sys.exit(0 if os.path.dirname(os.path.dirname(viva_lerobot.__file__)) == '$here' else 1)" 2>/dev/null; then
  "$venv/bin/pip" install -q --no-deps --no-build-isolation -e "$here" >&2
  rm -f "$venv"/.installed-*
  touch "$stamp"
fi
echo "$venv"
