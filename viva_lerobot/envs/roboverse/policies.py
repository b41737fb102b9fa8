"""Scripted policies for the RoboVerse tasks, and RoboVerse's collection noise.

The policies follow the logic of RoboVerse's `roboverse/policies/` (the ones that wrote the COG
data) but read only what the environment returns: the observation (`state`, `object_position`,
the drawer and container positions) and the info flags. Proportional moves toward a point use
gain 7 (RoboVerse's `xyz_action_scale` of its policies).

    env = gym.make("viva/Widow250PickTray-v0")
    policy = make_policy("pickplace", env, rng=np.random.default_rng(0))
    obs, info = env.reset(seed=0)
    policy.reset(obs, info)
    for _ in range(40):
        action, agent_info = policy(obs, info)
        obs, reward, terminated, truncated, info = env.step(add_noise(action, policy.rng, 0.1))

| name | does | RoboVerse's |
|---|---|---|
| `grasp` | go above the object, close the gripper, lift | `Grasp` |
| `grasp_suboptimal` | `grasp`, aiming at a random point half of the time | (`GraspTransferSuboptimal`) |
| `grasp_transfer` | the same, with the neutral action while lifting | `GraspTransfer` |
| `pickplace` | grasp, lift, carry over the container, open the gripper | `PickPlace` |
| `place` | carry the held object over the container, open the gripper | `Place` |
| `drawer_open` | reach the handle, pull the drawer open, rise, neutral | `DrawerOpenTransfer` |
| `drawer_close_open` | push the top drawer shut, then `drawer_open` | `DrawerCloseOpenTransfer` |
| `pickplace_open` | move the obstacle into the tray, neutral, then `drawer_open` | `PickPlaceOpen` |
| `take_out` | the task's drawer policy, then `grasp` (take the object out) | (none: this toolkit's) |

One difference: RoboVerse draws the noisy height at which `pickplace` counts the object as
lifted (N(-0.31, 0.01)) once per policy object, so once per collection run; here it is drawn at
every `reset`, so every episode gets its own draw.
"""

from __future__ import annotations

import numpy as np

GAIN = 7.0  # the policies' xyz_action_scale
NOISE_CLIP = 0.9  # scripted_collect.py: actions clipped to +-(1 - EPSILON), EPSILON = 0.1
GRIPPER_CLOSE, GRIPPER_OPEN, NEUTRAL = -0.7, 0.7, 0.7
NEAR = 0.02  # a point counts as reached within this distance
XY_FIRST = 0.03  # farther than this in xy: move in xy only (do not descend yet)


def add_noise(action: np.ndarray, rng: np.random.Generator, std: float) -> np.ndarray:
    """RoboVerse's collection noise: N(0, std) on every dimension, then clipped to +-0.9."""
    return np.clip(action + rng.normal(0.0, std, size=action.shape), -NOISE_CLIP, NOISE_CLIP)


def _action(xyz=(0.0, 0.0, 0.0), gripper: float = 0.0, neutral: float = 0.0) -> np.ndarray:
    return np.concatenate((np.asarray(xyz, float), np.zeros(3), [gripper, neutral]))


def _gripper_open(obs) -> bool:
    return bool(obs["state"][9] > 0.5)


def _approach(target: np.ndarray, ee: np.ndarray) -> np.ndarray:
    """A move toward `target`, kept level while still more than 3 cm away in xy."""
    xyz = (target - ee) * GAIN
    if np.linalg.norm(xyz[:2] / GAIN) > XY_FIRST:
        xyz[2] = 0.0
    return xyz


class ScriptedPolicy:
    """`reset(obs, info)` at the start of an episode, then `policy(obs, info) -> (action (8,), agent_info)`.

    `agent_info["done"]` says the policy has finished (RoboVerse's collector stops the episode then).
    """

    name = ""

    def __init__(self, env, rng: np.random.Generator | None = None):
        self.env = env.unwrapped
        self.rng = rng if rng is not None else np.random.default_rng()

    def reset(self, obs: dict, info: dict) -> None:
        pass

    def __call__(self, obs: dict, info: dict) -> tuple[np.ndarray, dict]:
        raise NotImplementedError


class Grasp(ScriptedPolicy):
    name = "grasp"
    lifted_height = -0.23  # the object counts as lifted above this
    pick_z = -0.31
    neutral_while_lifting = False

    def reset(self, obs, info):
        self.pick_point = np.array(obs["object_position"], float)
        self.pick_point[2] = self.pick_z + self.rng.normal(0.0, 0.01)

    def __call__(self, obs, info):
        ee = obs["state"][:3]
        lifted = obs["object_position"][2] > self.lifted_height
        if _gripper_open(obs):
            if np.linalg.norm(self.pick_point - ee) > NEAR:
                return _action(_approach(self.pick_point, ee)), {"done": False}
            return _action((self.pick_point - ee) * GAIN, GRIPPER_CLOSE), {"done": False}
        if not lifted:
            neutral = NEUTRAL if self.neutral_while_lifting else 0.0
            return _action((self.env.ee_pos_init - ee) * GAIN, neutral=neutral), {"done": False}
        return _action(), {"done": False}  # hold


class GraspSuboptimal(Grasp):
    """`grasp`, but half of the attempts aim at a random point of the table instead of the object.

    RoboVerse's GraspTransferSuboptimal idea (a random pick point with probability 0.5) with the
    wider box its GraspTransfer defines for it ((0.39, 0.18)-(0.85, 0.27)); most of those attempts
    miss, which gives COG's prior its mix of grasps and failures (about 40% succeed on the port).
    """

    name = "grasp_suboptimal"
    random_low, random_high = (0.39, 0.18, -0.30), (0.85, 0.27, -0.30)

    def reset(self, obs, info):
        super().reset(obs, info)
        if self.rng.uniform() > 0.5:
            self.pick_point = self.rng.uniform(self.random_low, self.random_high)
            self.pick_point[2] = self.pick_z + self.rng.normal(0.0, 0.01)


class GraspTransfer(Grasp):
    name = "grasp_transfer"
    pick_z = -0.32
    neutral_while_lifting = True


class PickPlace(ScriptedPolicy):
    name = "pickplace"
    pick_z = -0.32
    drop_z = -0.2

    def reset(self, obs, info):
        self.lifted_height = -0.31 + self.rng.normal(0.0, 0.01)
        self.pick_point = np.array(obs["object_position"], float)
        self.pick_point[2] = self.pick_z
        self.drop_point = np.array(obs["container_position"], float)
        self.drop_point[2] = self.drop_z
        self.place_attempted = False

    def _object(self, obs):
        return obs["object_position"]

    def __call__(self, obs, info):
        ee = obs["state"][:3]
        if self.place_attempted:
            return self._after_place(obs, info)
        lifted = self._object(obs)[2] > self.lifted_height
        if _gripper_open(obs):
            if np.linalg.norm(self.pick_point - ee) > NEAR:
                xyz, grip = _approach(self.pick_point, ee), 0.0
            else:
                xyz, grip = (self.pick_point - ee) * GAIN, GRIPPER_CLOSE
        elif not lifted:
            xyz, grip = (self.env.ee_pos_init - ee) * GAIN, 0.0
        elif np.linalg.norm(self.drop_point - ee) > NEAR:
            xyz, grip = (self.drop_point - ee) * GAIN, 0.0
        else:
            xyz, grip = np.zeros(3), GRIPPER_OPEN
            self.place_attempted = True
        return _action(xyz, grip), {"place_attempted": self.place_attempted, "done": False}

    def _after_place(self, obs, info):
        return _action(), {"place_attempted": True, "done": False}  # one attempt only


class Place(PickPlace):
    name = "place"

    def __call__(self, obs, info):
        ee = obs["state"][:3]
        if np.linalg.norm(self.drop_point - ee) > NEAR:
            xyz, grip = (self.drop_point - ee) * GAIN, 0.0
        else:
            xyz, grip = np.zeros(3), GRIPPER_OPEN
            self.place_attempted = True
        return _action(xyz, grip), {"place_attempted": self.place_attempted, "done": False}


class DrawerOpen(ScriptedPolicy):
    """Reach the handle (level first), pull it open along +x, rise to z -0.25, then neutral and done."""

    name = "drawer_open"
    handle_offset = np.array([0.01, 0.0, -0.01])  # a left-opening drawer
    near_handle_xy = 0.04
    near_handle = 0.06
    end_z = -0.25

    def __call__(self, obs, info):
        ee = obs["state"][:3]
        handle = obs["drawer_handle_position"] + self.handle_offset
        opened = info["drawer_opened_success"]
        if not opened and np.linalg.norm(handle[:2] - ee[:2]) > self.near_handle_xy:
            xyz = (handle - ee) * GAIN
            xyz[2] = 0.0
            return _action(xyz), {"done": False}
        if not opened and np.linalg.norm(handle - ee) > self.near_handle:
            return _action((handle - ee) * GAIN), {"done": False}
        if not opened:
            return _action((1.0, 0.0, 0.0)), {"done": False}
        if ee[2] < self.end_z:
            return _action((0.0, 0.0, 0.5)), {"done": False}
        return _action(neutral=NEUTRAL), {"done": True}


class DrawerCloseOpen(ScriptedPolicy):
    """Push the half-open top drawer shut from the side, then open the bottom drawer (`DrawerOpen`)."""

    name = "drawer_close_open"
    push_offset = np.array([0.15, 0.0, 0.05])  # get right of and below this point of the top drawer first
    push_target = np.array([0.0, 0.0, 0.02])

    def __init__(self, env, rng=None):
        super().__init__(env, rng)
        self.opener = DrawerOpen(env, self.rng)

    def reset(self, obs, info):
        self.reached_push_region = False
        self.opener.reset(obs, info)

    def __call__(self, obs, info):
        ee = obs["state"][:3]
        top = obs["drawer_top_position"]
        ready = ee[0] > (top + self.push_offset)[0] and ee[2] < (top + self.push_offset)[2]
        if info["drawer_top_closed_success"]:
            return self.opener(obs, info)
        if not self.reached_push_region and not ready:
            return _action((0.3, -0.2, -0.15)), {"done": False}
        self.reached_push_region = True
        xyz = (top + self.push_target - ee) * GAIN
        xyz[0] *= 3
        xyz[1] *= 0.6
        return _action(xyz), {"done": False}


class PickPlaceOpen(PickPlace):
    """Move the obstacle on the drawer into the side tray, go to neutral, then open the drawer."""

    name = "pickplace_open"

    def __init__(self, env, rng=None):
        super().__init__(env, rng)
        self.opener = DrawerOpen(env, self.rng)

    def reset(self, obs, info):
        self.lifted_height = -0.31 + self.rng.normal(0.0, 0.01)
        self.pick_point = np.array(obs["blocking_object_position"], float)
        self.pick_point[2] = self.pick_z
        self.drop_point = np.array(obs["tray_position"], float)
        self.drop_point[2] = self.drop_z
        self.place_attempted = False
        self.neutral_taken = False
        self.opener.reset(obs, info)

    def _object(self, obs):
        return obs["blocking_object_position"]

    def _after_place(self, obs, info):
        if self.neutral_taken:
            action, agent_info = self.opener(obs, info)
            return action, {"place_attempted": True, "done": agent_info["done"]}
        self.neutral_taken = True
        return _action(neutral=NEUTRAL), {"place_attempted": True, "done": False}


class TakeOut(ScriptedPolicy):
    """Open the drawer as the task needs (`drawer_open`, `drawer_close_open` or `pickplace_open`),
    then grasp the object from it and lift it (`grasp`, from where the object is then)."""

    name = "take_out"

    def __init__(self, env, rng=None):
        super().__init__(env, rng)
        task = self.env.task
        if task.scene == "pick_place":
            raise ValueError("take_out needs a drawer task")
        if task.start_top_opened:
            self.opener = DrawerCloseOpen(env, self.rng)
        elif task.scene == "double_drawer" and not task.blocking_object_in_tray:
            self.opener = PickPlaceOpen(env, self.rng)
        else:
            self.opener = DrawerOpen(env, self.rng)
        self.grasp = Grasp(env, self.rng)

    def reset(self, obs, info):
        self.opener.reset(obs, info)
        self.phase = "open"

    def __call__(self, obs, info):
        if self.phase == "open":
            action, agent_info = self.opener(obs, info)
            if agent_info["done"]:  # its last action (neutral) is taken; grasp from the next step on
                self.phase = "start_grasp"
            return action, {"done": False}
        if self.phase == "start_grasp":
            self.grasp.reset(obs, info)
            self.phase = "grasp"
        return self.grasp(obs, info)[0], {"done": False}


POLICIES: dict[str, type[ScriptedPolicy]] = {
    cls.name: cls for cls in (Grasp, GraspSuboptimal, GraspTransfer, PickPlace, Place, DrawerOpen, DrawerCloseOpen,
                              PickPlaceOpen, TakeOut)
}


def make_policy(name: str, env, rng: np.random.Generator | None = None) -> ScriptedPolicy:
    if name not in POLICIES:
        raise ValueError(f"unknown scripted policy {name!r}; known: {sorted(POLICIES)}")
    return POLICIES[name](env, rng)
