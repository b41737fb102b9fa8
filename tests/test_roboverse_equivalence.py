"""The port against the original RoboVerse (benchmarks/roboverse_original.py runs it as an oracle).

- Trajectories: the original runs its own scripted policy from a seeded reset; the port rebuilds
  the same layout (the original's recorded random draws) and replays the same actions. The
  end-effector and object positions must stay within 1 cm at every step (they agree to about
  1e-12 m: the port makes the same pybullet calls), the info flags and the camera image equal.
- Policies: at every step of those runs the port's scripted policy, given the port's observation
  and the original policy's random draws, must output the original policy's action.
- Success rates of the scripted policies over 50 episodes within 10 points (slow); the default
  selection runs a 4-episode version with a loose bound.

Skipped, with the reason, where the original's source (../shared/vendor/roboverse) or gym 0.26 is absent.
"""

from __future__ import annotations

import numpy as np
import pytest

from roboverse_original import Original, unavailable_reason

REASON = unavailable_reason()
pytestmark = pytest.mark.skipif(REASON is not None, reason=REASON or "")

TOLERANCE_M = 0.01  # the bound asked of the port; the observed gap is ~1e-12 m
CLIP = 0.9  # scripted_collect clips every action to +-0.9

# (env id, the original's policy, the port's policy, the original policy's draws -> the port's attribute)
CASES = {
    "pick_tray": ("Widow250PickTray-v0", "pickplace", "pickplace", {"pick_height_thresh_noisy": "lifted_height"}),
    "place_tray": ("Widow250PlaceTray-v0", "place", "place", {}),
    "drawer_open_grasp": ("Widow250DrawerOpenGrasp-v0", "drawer_open_transfer", "drawer_open", {}),
    "double_drawer_open": ("Widow250DoubleDrawerOpenGraspNeutral-v0", "drawer_open_transfer", "drawer_open", {}),
    "double_drawer_grasp": ("Widow250DoubleDrawerGraspNeutral-v0", "grasp", "grasp", {"pick_point": "pick_point"}),
    "double_drawer_close_open": ("Widow250DoubleDrawerCloseOpenGraspNeutral-v0", "drawer_close_open_transfer",
                                 "drawer_close_open", {}),
    "double_drawer_pick_place_open": ("Widow250DoubleDrawerPickPlaceOpenGraspNeutral-v0", "pickplace_open",
                                      "pickplace_open", {"pick_height_thresh_noisy": "lifted_height"}),
}
DEFAULT_CASES = ("pick_tray", "double_drawer_close_open")  # the paper's task and the richest contacts
STEPS = 40


@pytest.fixture(scope="module")
def original():
    with Original() as o:
        yield o


def _port_replay(env_id, run, policy_name=None, draws=None):
    """Replay the original's actions on the port from its layout; the port policy's actions alongside."""
    import gymnasium as gym

    import viva_lerobot.envs.roboverse  # noqa: F401
    from viva_lerobot.envs.roboverse.policies import make_policy

    env = gym.make(f"viva/{env_id}")
    try:
        obs, info = env.reset(options=run["layout"])
        policy = None
        if policy_name:
            policy = make_policy(policy_name, env, np.random.default_rng(0))
            policy.reset(obs, info)
            for theirs, ours in (draws or {}).items():
                setattr(policy, ours, np.copy(run["policy"][theirs]))
        ee, obj, infos, images, predicted = [obs["state"][:3]], [obs["object_position"]], [], [obs["image"]], []
        for a in run["actions"]:
            if policy is not None:
                predicted.append(np.clip(policy(obs, info)[0], -CLIP, CLIP))
            obs, _, _, _, info = env.step(a)
            ee.append(obs["state"][:3])
            obj.append(obs["object_position"])
            infos.append(info)
            images.append(obs["image"])
        return {"ee_pos": np.array(ee), "object_pos": np.array(obj), "infos": infos, "images": np.array(images),
                "predicted": np.array(predicted)}
    finally:
        env.close()


def _check_same_run(run, port, tol=TOLERANCE_M):
    assert len(port["ee_pos"]) == len(run["ee_pos"]) >= 2
    ee_gap = np.abs(port["ee_pos"] - run["ee_pos"]).max(axis=1)
    obj_gap = np.abs(port["object_pos"] - run["object_pos"]).max(axis=1)
    assert ee_gap.max() < tol, f"end effector apart by {ee_gap.max():.3g} m (per step: {np.round(ee_gap, 5)})"
    assert obj_gap.max() < tol, f"object apart by {obj_gap.max():.3g} m (per step: {np.round(obj_gap, 5)})"
    for t, (theirs, ours) in enumerate(zip(run["infos"], port["infos"])):
        for k, v in theirs.items():
            if isinstance(v, bool):
                assert ours[k] == v, f"step {t}: info {k} is {ours[k]} in the port, {v} in the original"
            else:
                assert ours[k] == pytest.approx(v, abs=1e-6), f"step {t}: info {k}"
    return ee_gap.max(), obj_gap.max()


def _equivalence(original, name, seed):
    env_id, theirs, ours, draws = CASES[name]
    run = original.rollout(env_id, seed=seed, steps=STEPS, policy=theirs, noise=0.0, images=True)
    port = _port_replay(env_id, run, ours, draws)
    _check_same_run(run, port)
    # the camera image of every step, pixel for pixel (the same TinyRenderer scene)
    assert port["images"].shape == run["images"].shape
    assert np.abs(port["images"].astype(int) - run["images"].astype(int)).max() <= 1
    # the port's policy gives the original's (noise-free, clipped) action at every step
    np.testing.assert_allclose(port["predicted"], run["actions"], atol=1e-6,
                               err_msg=f"{ours} departs from RoboVerse's {theirs}")
    return run


@pytest.mark.parametrize("name", DEFAULT_CASES)
def test_same_trajectories_images_and_policy_actions(original, name):
    run = _equivalence(original, name, seed=3)
    if name == "pick_tray":  # the run does something: the shed ends in the tray
        assert run["infos"][-1]["place_success_target"]


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(set(CASES) - set(DEFAULT_CASES)))
def test_same_trajectories_every_id(original, name):
    _equivalence(original, name, seed=3)


def test_same_trajectories_under_random_actions(original):
    """Uniform random actions (gripper toggles of 75 substeps, neutral moves) on the paper's task."""
    actions = np.random.default_rng(7).uniform(-1, 1, size=(STEPS, 8))
    run = original.rollout("Widow250PickTray-v0", seed=5, steps=STEPS, actions=actions)
    port = _port_replay("Widow250PickTray-v0", run)
    ee_gap, obj_gap = _check_same_run(run, port)
    assert ee_gap < 1e-6 and obj_gap < 1e-6  # in fact ~1e-12: the same simulation, not just a close one
    # the arm did move about: the run is not trivially still
    assert np.linalg.norm(run["ee_pos"] - run["ee_pos"][0], axis=1).max() > 0.03


# --- success rates ------------------------------------------------------------------------------

RATE_CASES = {  # (env id, the original's policy, the port's policy, horizon, accept key)
    "pickplace_prior": ("Widow250PickTray-v0", "grasp", "grasp", 40, "grasp_success_target"),
    "pick_tray": ("Widow250PickTray-v0", "pickplace", "pickplace", 40, "place_success_target"),
    "pickplace_task": ("Widow250PlaceTray-v0", "place", "place", 40, "place_success_target"),
    "drawer_task": ("Widow250DoubleDrawerGraspNeutral-v0", "grasp", "grasp", 50, "grasp_success_target"),
    "closed_drawer_prior": ("Widow250DoubleDrawerOpenGraspNeutral-v0", "drawer_open_transfer", "drawer_open", 50,
                            "drawer_opened_success"),
    "blocked_drawer_1_prior": ("Widow250DoubleDrawerCloseOpenGraspNeutral-v0", "drawer_close_open_transfer",
                               "drawer_close_open", 80, "drawer_opened_success"),
    "blocked_drawer_2_prior": ("Widow250DoubleDrawerPickPlaceOpenGraspNeutral-v0", "pickplace_open",
                               "pickplace_open", 80, "drawer_opened_success"),
}


def port_success(env_id, policy_name, episodes, steps, noise, accept_key, seed) -> list[bool]:
    import gymnasium as gym

    import viva_lerobot.envs.roboverse  # noqa: F401
    from viva_lerobot.envs.roboverse.collect import collect_trajectory
    from viva_lerobot.envs.roboverse.policies import make_policy

    env = gym.make(f"viva/{env_id}")
    rng = np.random.default_rng(seed)
    policy = make_policy(policy_name, env, rng)
    try:
        return [collect_trajectory(env, policy, steps, noise, accept_key, rng, seed=seed * 1000 + e)[1]
                for e in range(episodes)]
    finally:
        env.close()


def _rates(original, name, episodes, seed):
    env_id, theirs, ours, steps, key = RATE_CASES[name]
    o = original.success_rate(env_id, theirs, episodes, steps, 0.1, key, seed=seed)
    p = port_success(env_id, ours, episodes, steps, 0.1, key, seed=seed)
    return float(np.mean(o)), float(np.mean(p))


def test_success_rate_short(original):
    """4 episodes of the paper's task each side: a quick check that both rates are of one size
    (the 50-episode comparison is the slow test below)."""
    theirs, ours = _rates(original, "pick_tray", 4, seed=11)
    assert abs(theirs - ours) <= 0.5, (theirs, ours)
    assert ours >= 0.4  # the scripted pick-and-place does succeed on the port


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(RATE_CASES))
def test_success_rates_50_episodes(original, name):
    theirs, ours = _rates(original, name, 50, seed=21)
    print(f"success over 50 episodes, {name}: original {theirs:.2f}, port {ours:.2f}")
    assert abs(theirs - ours) <= 0.10, f"{name}: original {theirs:.2f}, port {ours:.2f}"
