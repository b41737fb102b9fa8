"""The original RoboVerse as a test oracle, run in a worker process of its own.

RoboVerse (a443f79) is a gym-0.12-era package; it runs on Python 3.12 with `gym==0.26.2` (the
`test` extra) and this toolkit's pybullet after two shims, applied here in the worker only:

- a pybullet built without numpy returns camera pixels as a flat tuple: RoboVerse's `render`
  is replaced by one that reshapes them to (h, w, 4);
- gym 0.26's passive env checker calls `np.bool8`, gone in numpy 2: the environments are built
  from RoboVerse's own spec table (entry point and kwargs), without gym's wrappers.

The worker imports RoboVerse from its source folder (default `../shared/vendor/roboverse` beside
this checkout, or `$VIVA_ROBOVERSE_SRC`) and uses pybullet's default client, as RoboVerse does,
so it must not share a process with anything else that uses pybullet:

    with Original() as o:
        run = o.rollout("Widow250PickTray-v0", seed=0, steps=40, policy="pickplace", noise=0.1)
        run["layout"]         # the reset options that rebuild the same layout in the port
        run["ee_pos"]         # (steps + 1, 3) end-effector positions, run["object_pos"] likewise

`rollout` records RoboVerse's random draws at reset (object position, drawer slide steps,
blocking object) so that `Widow250Env.reset(options=run["layout"])` starts from the same world.
"""

from __future__ import annotations

import contextlib
import importlib
import importlib.util
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

DEFAULT_SOURCE = Path(__file__).resolve().parents[1].parent / "shared" / "vendor" / "roboverse"
POLICY_ACTION_DIM = 8
EPSILON = 0.1  # scripted_collect.py


def source_dir() -> Path:
    return Path(os.environ.get("VIVA_ROBOVERSE_SRC", DEFAULT_SOURCE))


def unavailable_reason(path: Path | None = None) -> str | None:
    """Why the oracle cannot run here (None when it can)."""
    path = Path(path) if path is not None else source_dir()
    if not (path / "roboverse" / "envs" / "widow250.py").is_file():
        return f"the original RoboVerse is not at {path} (set VIVA_ROBOVERSE_SRC to its checkout)"
    if importlib.util.find_spec("gym") is None:
        return "the original RoboVerse needs gym==0.26.2 (pip install 'viva-lerobot[test]')"
    return None


class Original:
    """A worker process running the original RoboVerse; its methods return plain arrays and dicts."""

    def __init__(self, path: Path | None = None):
        import multiprocessing as mp

        self.path = Path(path) if path is not None else source_dir()
        reason = unavailable_reason(self.path)
        if reason:
            raise RuntimeError(reason)
        self._pool = ProcessPoolExecutor(max_workers=1, mp_context=mp.get_context("spawn"),
                                         initializer=_init_worker, initargs=(str(self.path),))

    def __enter__(self) -> Original:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)

    def rollout(self, env_id: str, seed: int, steps: int, policy: str | None = None, noise: float = 0.1,
                actions: np.ndarray | None = None, images: bool = False) -> dict:
        return self._pool.submit(_rollout, env_id, seed, steps, policy, noise, actions, images).result()

    def success_rate(self, env_id: str, policy: str, episodes: int, steps: int, noise: float, accept_key: str,
                     seed: int) -> list[bool]:
        return self._pool.submit(_success, env_id, policy, episodes, steps, noise, accept_key, seed).result()

    def collect(self, env_id: str, policy: str, trajectories: int, steps: int, noise: float, accept_key: str,
                save_all: bool, seed: int, out: str) -> dict:
        """RoboVerse's scripted_collect.py (its `collect_one_traj`), saved with `np.save` as it does."""
        return self._pool.submit(_collect, env_id, policy, trajectories, steps, noise, accept_key, save_all, seed,
                                 out).result()

    def time_steps(self, env_id: str, actions: np.ndarray, episodes: int, seed: int) -> dict:
        return self._pool.submit(_time_steps, env_id, actions, episodes, seed).result()


# --- in the worker ----------------------------------------------------------------------------

_W: dict = {}


def _init_worker(path: str) -> None:
    import pybullet as p

    sys.path.insert(0, path)
    import roboverse  # noqa: F401  (registers its ids with gym)
    import roboverse.bullet as rb

    def render(height, width, view_matrix, projection_matrix, shadow=1, light_direction=(1, 1, 1),
               renderer=p.ER_BULLET_HARDWARE_OPENGL):
        _, _, img, depth, segmentation = p.getCameraImage(width, height, view_matrix, projection_matrix,
                                                          shadow=shadow, lightDirection=list(light_direction),
                                                          renderer=renderer)
        img = np.asarray(img, dtype=np.uint8).reshape(height, width, 4)
        return img[:, :, :-1], depth, segmentation

    rb.render = render  # the shim: widow250.py calls bullet.render
    _W["path"] = path
    _W["envs"] = {}


def _env(env_id: str):
    """RoboVerse's env built from its spec table (no gym wrappers), one per id, kept for the worker's life."""
    envs = _W["envs"]
    if env_id not in envs:
        for other in list(envs):  # RoboVerse drives pybullet's default client: one env at a time
            envs.pop(other).close()
        from roboverse.envs.registration import ENVIRONMENT_SPECS

        spec = next(s for s in ENVIRONMENT_SPECS if s.get("id") == env_id)
        module, cls = spec["entry_point"].split(":")
        envs[env_id] = getattr(importlib.import_module(module), cls)(**spec["kwargs"], transpose_image=False)
    return envs[env_id]


@contextlib.contextmanager
def _recording(draws: list):
    """Record np.random.randint / uniform calls (RoboVerse's layout draws) while resetting."""
    saved = np.random.randint, np.random.uniform

    def randint(*a, **k):
        r = saved[0](*a, **k)
        draws.append(("randint", a, k, r))
        return r

    def uniform(*a, **k):
        r = saved[1](*a, **k)
        draws.append(("uniform", a, k, r))
        return r

    np.random.randint, np.random.uniform = randint, uniform
    try:
        yield draws
    finally:
        np.random.randint, np.random.uniform = saved


def _arg(args: tuple, kwargs: dict, name: str, i: int):
    return kwargs[name] if name in kwargs else (args[i] if len(args) > i else None)


def _layout(env, draws: list) -> dict:
    """The port's reset options that rebuild the layout the original just drew.

    Drawer slides draw `np.random.randint(low=57, high=61)`; the blocking object of the double
    drawer `np.random.uniform` over a box at height -0.34 (the object over the drawer: -0.2).
    """
    layout = {"object_positions": [float(x) for x in np.asarray(env.original_object_positions[0])]}
    if hasattr(env, "container_position"):
        layout["container_position"] = [float(x) for x in env.container_position]
    if hasattr(env, "drawer_min_x_pos"):
        layout["drawer_slide_steps"] = [int(r) for fn, a, k, r in draws
                                        if fn == "randint" and _arg(a, k, "low", 0) == 57]
    if hasattr(env, "blocking_object"):
        boxes = [r for fn, a, k, r in draws if fn == "uniform" and np.size(_arg(a, k, "low", 0)) == 3
                 and abs(float(np.asarray(_arg(a, k, "low", 0))[2]) + 0.34) < 1e-9]
        layout["blocking_object_position"] = [float(x) for x in boxes[-1]]
    return layout


def _state(env) -> tuple[np.ndarray, np.ndarray]:
    import roboverse.bullet as rb

    ee = rb.get_link_state(env.robot_id, env.end_effector_index)[0]
    obj = rb.get_object_position(env.objects[env.target_object])[0]
    return np.asarray(ee, float), np.asarray(obj, float)


def _policy(name: str, env):
    from roboverse.policies import policies

    return policies[name](env)


def _policy_action(policy, noise: float):
    action, agent_info = policy.get_action()
    if action.shape[0] == POLICY_ACTION_DIM - 1:  # scripted_collect pads 7-dim policies
        action = np.append(action, 0)
    action = action + np.random.normal(scale=noise, size=(POLICY_ACTION_DIM,))
    return np.clip(action, -1 + EPSILON, 1 - EPSILON), agent_info


def _rollout(env_id, seed, steps, policy_name, noise, actions, images):
    env = _env(env_id)
    np.random.seed(seed)
    draws: list = []
    with _recording(draws):
        env.reset()
    layout = _layout(env, draws)
    policy = _policy(policy_name, env) if policy_name else None
    if policy is not None:
        policy.reset()
    ee, obj = _state(env)
    out = {"layout": layout, "ee_pos": [ee], "object_pos": [obj], "actions": [], "infos": [],
           "images": [env.render_obs()] if images else None, "policy": _numbers(policy)}
    for t in range(steps):
        if actions is not None:
            action, agent_info = np.asarray(actions[t], float), {"done": False}
        else:
            action, agent_info = _policy_action(policy, noise)
        _, _, _, info = env.step(action)
        ee, obj = _state(env)
        out["ee_pos"].append(ee)
        out["object_pos"].append(obj)
        out["actions"].append(action)
        out["infos"].append({k: (float(v) if not isinstance(v, (bool, np.bool_)) else bool(v)) for k, v in info.items()})
        if images:
            out["images"].append(env.render_obs())
        if agent_info.get("done"):
            break
    for k in ("ee_pos", "object_pos", "actions"):
        out[k] = np.asarray(out[k])
    if images:
        out["images"] = np.asarray(out["images"])
    return out


def _numbers(obj) -> dict:
    """A policy's numeric attributes after its reset (its random draws), nested policies included."""
    if obj is None:
        return {}
    out = {}
    for k, v in vars(obj).items():
        if isinstance(v, (float, int, np.floating, np.integer)) and not isinstance(v, bool):
            out[k] = float(v)
        elif isinstance(v, np.ndarray) and v.dtype.kind == "f":
            out[k] = v.copy()
        elif hasattr(v, "get_action"):
            out[k] = _numbers(v)
    return out


def _scripted_collect():
    """RoboVerse's scripts/scripted_collect.py as a module, with its one-second sleep per episode removed."""
    if "collect" not in _W:
        path = Path(_W["path"]) / "scripts" / "scripted_collect.py"
        spec = importlib.util.spec_from_file_location("roboverse_scripted_collect", path)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        mod.time = type("NoSleep", (), {"sleep": staticmethod(lambda s: None), "time": staticmethod(time.time)})
        _W["collect"] = mod
    return _W["collect"]


def _success(env_id, policy_name, episodes, steps, noise, accept_key, seed):
    """Success of the original's scripted policy per episode (collect_one_traj), a fresh policy each episode."""
    sc = _scripted_collect()
    env = _env(env_id)
    np.random.seed(seed)
    out = []
    for _ in range(episodes):
        _, success, _ = sc.collect_one_traj(env, _policy(policy_name, env), steps, noise, accept_key)
        out.append(bool(success))
    return out


def _collect(env_id, policy_name, trajectories, steps, noise, accept_key, save_all, seed, out):
    """scripted_collect.py's main loop: collect until `trajectories` are saved, then np.save the list."""
    sc = _scripted_collect()
    env = _env(env_id)
    np.random.seed(seed)
    policy = _policy(policy_name, env)
    data, attempts, successes = [], 0, 0
    while len(data) < trajectories:
        attempts += 1
        traj, success, _ = sc.collect_one_traj(env, policy, steps, noise, accept_key)
        successes += bool(success)
        if success or save_all:
            data.append(traj)
    np.save(out, data)
    return {"attempts": attempts, "successes": successes, "saved": len(data), "path": out}


def _time_steps(env_id, actions, episodes, seed):
    """Seconds in reset and in step (with its 48x48 image) over `episodes` episodes of `actions`, each
    from the same seeded reset (np.random.seed(seed) before it, so the same layout as `rollout`)."""
    env = _env(env_id)
    t_reset = t_step = 0.0
    for _ in range(episodes):
        np.random.seed(seed)
        t0 = time.perf_counter()
        env.reset()
        t1 = time.perf_counter()
        for a in actions:
            env.step(a)
        t_step += time.perf_counter() - t1
        t_reset += t1 - t0
    return {"reset_s": t_reset, "step_s": t_step, "steps": episodes * len(actions), "episodes": episodes}
