#!/usr/bin/env bash
# The checks to run when a GPU machine is lent (there is a short allowance then): about 8 minutes, each step cut at 3
# (the ICVF one about 1.5 min: 3 settings x (2 modes x 4 s + 2 roofline rounds of 1 s per callable) plus setup).
#
#   bash benchmarks/gpu_check.sh            # on the GPU machine, in the repository root
#   bash benchmarks/gpu_check.sh --dry      # anywhere: the same commands on the CPU at tiny sizes (the tests run it)
#
# Needs the project's environment (PY, default: scripts/env.sh's, built on first use: minutes on a bare machine;
# set PY=python where the packages are already installed). Prints, one JSON line each, with the device's name:
#   1. rl_updates.py: SAC-RLPD updates/s against lerobot's SACAlgorithm on the GPU (state, antmaze settings);
#   2. rl_updates.py --pixels 48: the pixel agent (DrQ-RLPD, the COG/Franka settings) updates/s;
#   3. icvf_throughput.py: the ICVF value steps/s (state, IMPALA image, the kitchen recipe's d4pg) and each one's
#      roofline fraction, on the GPU (the image values' step is the cost of the visual tables);
#   4. rl_run_cost.py --recipes cog --methods viva: a short COG viva run on CUDA (the agent and the value on the
#      GPU, the simulator on the CPU): seconds per 1,000 env steps, split into env step, render,
#      value, updates, evaluation, rest (env steps/s = 1000 / s_per_1000_steps).
# Every step has its own time limit, so one that hangs cannot eat the allowance; the last line says which passed.
set -uo pipefail
cd "$(dirname "$0")/.."
dry=0
[ "${1:-}" = "--dry" ] && dry=1
PY="${PY:-$(bash scripts/env.sh)/bin/python}"
export MUJOCO_GL="${MUJOCO_GL:-egl}" HF_HUB_OFFLINE=1
if [ "$dry" = 1 ]; then
  device=cpu; export OMP_NUM_THREADS=1
  upd=(--rounds 1 --viva-per-round 1 --lerobot-per-round 1 --warmup 0 --threads 1 --bf16 skip --roofline_rounds 1
       --roofline_seconds 0.1)
  pix=(--pixels 48 "${upd[@]}")
  cost=(--dry --threads 1)
  icvf=(--only kitchen --threads 1 --seconds 0.3 --roofline_rounds 1 --roofline_seconds 0.1)
  limit=300
else
  device=cuda
  "$PY" -c 'import torch, sys; sys.exit(0 if torch.cuda.is_available() else "gpu_check: no CUDA device (use --dry on a CPU)")' || exit 2
  upd=(--rounds 4 --device cuda)
  pix=(--pixels 48 --rounds 3 --device cuda)
  cost=(--steps 1500 --start 500 --eval_episodes 2 --threads 4)
  icvf=(--seconds 4 --roofline_rounds 2 --roofline_seconds 1)
  limit=180
fi
passed=() failed=()
step() {  # name, command...
  local name=$1; shift
  echo "== $name: $*" >&2
  if timeout "$limit" "$@"; then passed+=("$name"); else failed+=("$name(rc=$?)"); fi
}
step rl_updates "$PY" benchmarks/rl_updates.py "${upd[@]}"
step rl_updates_pixels "$PY" benchmarks/rl_updates.py "${pix[@]}"
step icvf_throughput "$PY" benchmarks/icvf_throughput.py "${icvf[@]}"
step rl_run_cost_cog "$PY" benchmarks/rl_run_cost.py --recipes cog --methods viva --device "$device" "${cost[@]}"
echo "{\"benchmark\": \"gpu_check\", \"dry\": $dry, \"device\": \"$device\", \"passed\": \"${passed[*]}\", \"failed\": \"${failed[*]}\"}"
[ ${#failed[@]} -eq 0 ]
