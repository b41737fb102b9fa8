"""Success of the scripted Franka Kitchen expert: without noise (the >= 90% check) and with the
converter's Gaussian action noise (how the failure share depends on it).

    python benchmarks/kitchen_expert.py                                   # 50 seeded episodes per task, no noise
    python benchmarks/kitchen_expert.py --noise 0 0.2 0.6 --episodes 50   # and with action noise

Episode e resets the env with seed e (`--first_seed` shifts them); the noise of episode e comes
from default_rng([noise_seed, e]). Episodes end at success or after 50 steps, state only (no
rendering). Prints one JSON line: per task and noise the success rate, the steps to success
(mean, max) and the median final task error of the failures.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def main() -> None:
    from viva_lerobot.envs.kitchen import HORIZON, TASKS, CabinetExpert, KitchenCabinetEnv, rollout

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", nargs="+", default=list(TASKS))
    parser.add_argument("--noise", type=float, nargs="+", default=[0.0])
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--first_seed", type=int, default=0)
    parser.add_argument("--noise_seed", type=int, default=12345)
    args = parser.parse_args()
    out: dict = {"benchmark": "kitchen_expert", "episodes": args.episodes, "horizon": HORIZON,
                 "first_seed": args.first_seed, "results": {}}
    start = time.perf_counter()
    for task in args.tasks:
        env, expert = KitchenCabinetEnv(task, image_size=0), CabinetExpert(task)
        for noise in args.noise:
            steps, fail_err = [], []
            for e in range(args.episodes):
                r = rollout(env, expert, noise, np.random.default_rng([args.noise_seed, e]), args.first_seed + e)
                if r.success:
                    steps.append(len(r))
                else:
                    fail_err.append(float(r.errors[-1]))
            out["results"][f"{task}@{noise:g}"] = {
                "task": task, "noise": noise, "success_rate": len(steps) / args.episodes,
                "steps_to_success_mean": round(float(np.mean(steps)), 1) if steps else None,
                "steps_to_success_max": int(max(steps)) if steps else None,
                "failures": len(fail_err),
                "failure_final_error_median": round(float(np.median(fail_err)), 3) if fail_err else None}
        env.close()
    out["wall_s"] = round(time.perf_counter() - start, 1)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
