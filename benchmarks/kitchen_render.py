"""Milliseconds per rendered FrankaKitchen frame on this machine: the toolkit's fast renderer against
the scene as the model asks for it (4096-px shadow maps, reflections, 8x multisampling).

    MUJOCO_GL=egl python benchmarks/kitchen_render.py                  # 64 and 128 px
    MUJOCO_GL=egl python benchmarks/kitchen_render.py --sizes 128 --frames 100

Both use a `mujoco.Renderer` on the same scene and camera (`KitchenRenderer`'s); "full" leaves the
model's visual settings and the scene's flags as they are (what gymnasium's renderer draws). The
arm moves between frames (random actions), as in a rollout. Prints one JSON line: per size the
median ms per frame of each, their ratio, and the median ms of one env step without rendering; and the
fast renderer with and without leaving out the geoms outside the view (`cull`, the default), alternating
frame by frame, with how many of their images were bit-equal. The line carries the CPU and LP_NUM_THREADS
(KitchenRenderer sets it to the process's share when unset).
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np


def cpu_model() -> str:
    for line in open("/proc/cpuinfo"):
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return "unknown"


def main() -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    import mujoco

    from viva_lerobot.envs.kitchen.env import KitchenCabinetEnv
    from viva_lerobot.envs.kitchen.render import KitchenCamera, KitchenRenderer

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[64, 128])
    parser.add_argument("--frames", type=int, default=50, help="fast frames per size")
    parser.add_argument("--full_frames", type=int, default=3, help="full-quality frames per size (~2 s each)")
    parser.add_argument("--threads", type=int, default=1, help="this process's share of the cores")
    args = parser.parse_args()

    env = KitchenCabinetEnv("hinge", image_size=0)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    step_ms = []
    import torch

    torch.set_num_threads(args.threads)
    out: dict = {"benchmark": "kitchen_render", "cpu": cpu_model(), "threads": args.threads, "sizes": {}}
    for size in args.sizes:
        fast_ms, nocull_ms = [], []
        r = KitchenRenderer(env.model, size)
        r_all = KitchenRenderer(env.model, size, cull=False)  # the same renderer drawing every geom
        same = 0
        for i in range(args.frames + 1):
            t = time.perf_counter()
            env.step(rng.uniform(-0.3, 0.3, 9))
            step_ms.append(1e3 * (time.perf_counter() - t))
            # Alternate which goes first, so a busy machine's load falls on both alike.
            order = (r, r_all) if i % 2 else (r_all, r)
            imgs = {}
            for rr in order:
                t = time.perf_counter()
                imgs[rr] = rr.render(env.data)
                (fast_ms if rr is r else nocull_ms).append(1e3 * (time.perf_counter() - t))
            img = imgs[r]
            same += int(np.array_equal(imgs[r], imgs[r_all]))
        r.close()
        r_all.close()
        # The model's own settings: restore its multisampling, leave the scene's flags on.
        env.model.vis.quality.offsamples = 8
        full = mujoco.Renderer(env.model, size, size)
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        c = KitchenCamera()
        cam.lookat[:], cam.distance, cam.azimuth, cam.elevation = c.lookat, c.distance, c.azimuth, c.elevation
        full_ms = []
        for _ in range(args.full_frames + 1):
            env.step(rng.uniform(-0.3, 0.3, 9))
            t = time.perf_counter()
            full.update_scene(env.data, camera=cam)
            full.render()
            full_ms.append(1e3 * (time.perf_counter() - t))
        full.close()
        fast, slow = float(np.median(fast_ms[1:])), float(np.median(full_ms[1:]))  # the first builds the context
        nocull = float(np.median(nocull_ms[1:]))
        out["sizes"][str(size)] = {"fast_ms_per_frame": round(fast, 1), "full_ms_per_frame": round(slow, 1),
                                   "fast_no_cull_ms_per_frame": round(nocull, 1), "cull_speedup": round(nocull / fast, 2),
                                   "cull_images_equal": f"{same}/{args.frames + 1}",
                                   "speedup": round(slow / fast, 1), "fast_frames": args.frames,
                                   "full_frames": args.full_frames, "image_std": round(float(img.std()), 1)}
    out["env_step_ms"] = round(float(np.median(step_ms)), 1)
    out["LP_NUM_THREADS"] = os.environ.get("LP_NUM_THREADS")
    env.close()
    print(json.dumps(out))


if __name__ == "__main__":
    main()
