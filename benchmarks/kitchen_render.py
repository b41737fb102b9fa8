"""Milliseconds per rendered FrankaKitchen frame on this machine: the toolkit's fast renderer against
the scene as the model asks for it (4096-px shadow maps, reflections, 8x multisampling).

    MUJOCO_GL=egl python benchmarks/kitchen_render.py                  # 64 and 128 px
    MUJOCO_GL=egl python benchmarks/kitchen_render.py --sizes 128 --frames 100

Both use a `mujoco.Renderer` on the same scene and camera (`KitchenRenderer`'s); "full" leaves the
model's visual settings and the scene's flags as they are (what gymnasium's renderer draws). The
arm moves between frames (random actions), as in a rollout. Prints one JSON line: per size the
median ms per frame of each, their ratio, and the median ms of one env step without rendering.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np


def main() -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    import mujoco

    from viva_lerobot.envs.kitchen.env import KitchenCabinetEnv
    from viva_lerobot.envs.kitchen.render import KitchenCamera, KitchenRenderer

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[64, 128])
    parser.add_argument("--frames", type=int, default=50, help="fast frames per size")
    parser.add_argument("--full_frames", type=int, default=3, help="full-quality frames per size (~2 s each)")
    args = parser.parse_args()

    env = KitchenCabinetEnv("hinge", image_size=0)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    step_ms = []
    out: dict = {"benchmark": "kitchen_render", "sizes": {}}
    for size in args.sizes:
        fast_ms = []
        r = KitchenRenderer(env.model, size)
        for _ in range(args.frames + 1):
            t = time.perf_counter()
            env.step(rng.uniform(-0.3, 0.3, 9))
            step_ms.append(1e3 * (time.perf_counter() - t))
            t = time.perf_counter()
            img = r.render(env.data)
            fast_ms.append(1e3 * (time.perf_counter() - t))
        r.close()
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
        out["sizes"][str(size)] = {"fast_ms_per_frame": round(fast, 1), "full_ms_per_frame": round(slow, 1),
                                   "speedup": round(slow / fast, 1), "fast_frames": args.frames,
                                   "full_frames": args.full_frames, "image_std": round(float(img.std()), 1)}
    out["env_step_ms"] = round(float(np.median(step_ms)), 1)
    env.close()
    print(json.dumps(out))


if __name__ == "__main__":
    main()
