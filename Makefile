# The two commands of the README. Each creates or reuses the project's environment
# (scripts/env.sh: a venv in ~/.cache/viva-lerobot keyed by the dependency lists).
SHELL := /bin/bash
OUT ?= outputs/demo

.PHONY: demo data-medium test test-slow env

env:
	@bash scripts/env.sh >/dev/null

demo:
	@V=$$(bash scripts/env.sh) && $$V/bin/viva-demo --output_dir=$(OUT)

data-medium:
	@V=$$(bash scripts/env.sh) && $$V/bin/viva-convert --config_path=recipes/data_pointmaze_medium_corrupt.yaml \
		--dataset.root=outputs/data/pointmaze_medium_corrupt --overwrite=true

# The suite, then the tests marked `precision` again with `auto` forced to bf16 and to float32
# (viva_lerobot/precision.py: VIVA_AUTO_PRECISION), so both paths are tested whatever this CPU has, then the
# gym-hil tests with its overlay.
test:
	@V=$$(bash scripts/env.sh) && $$V/bin/python -m pytest -q && \
	  VIVA_AUTO_PRECISION=bf16 $$V/bin/python -m pytest -q -m "precision and not slow" && \
	  VIVA_AUTO_PRECISION=no $$V/bin/python -m pytest -q -m "precision and not slow" && \
	  PYTHONPATH=$$V/hil-overlay $$V/bin/python -m pytest -q tests/test_reward_step_gym_hil.py tests/test_gym_hil_end_to_end.py

test-slow:
	@V=$$(bash scripts/env.sh) && $$V/bin/python -m pytest -q -m slow
