"""`Widow250Env`: RoboVerse's WidowX 250 tasks as a gymnasium environment.

One class serves every registered id; a `Widow250Task` (tasks.py) holds what differs between them (the
scene, the object and where it may start, the container or drawers, the reward). The
constants, the order of the simulation calls and the random draws follow RoboVerse's
`Widow250Env`, `Widow250PickPlaceEnv`, `Widow250DrawerEnv` and `Widow250DoubleDrawerEnv`
(commit a443f79), with the discrete gripper that all of these ids use.

Actions (8, in [-1, 1]): end-effector xyz delta (x 0.2 m), euler delta (x 20 degrees), gripper
(> 0.5 opens, < -0.5 closes, each a 75-substep move; otherwise 10 substeps), neutral (> 0.5 moves
the arm back to its reset pose, where the task allows it). Observations (a dict): `image` (48, 48,
3) uint8 RGB from RoboVerse's camera; `state` (10): end-effector position, quaternion, the two
finger joints, gripper-open flag; and the positions a scripted policy reads (the target object,
the container or drawers). `info` carries RoboVerse's flags (`grasp_success`,
`grasp_success_target`, `place_success`, `place_success_target`, `drawer_*`) and `success`, the
task's flag, which is also the reward (sparse, 0 or 1). Episodes never terminate; the registered
ids cut them with gymnasium's `TimeLimit` at the horizon of the COG experiments.

`reset(options={...})` fixes any part of the random layout: `object_positions` (one xyz row),
`container_position`, `drawer_slide_steps` (the random step counts of the drawer motions at
reset, in order), `blocking_object_position`. The layout an episode used is `env.unwrapped.layout`.
"""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np

from viva_lerobot.envs.render_switch import RenderSwitch
from viva_lerobot.envs.roboverse import scene as S
from viva_lerobot.envs.roboverse.tasks import TASKS, Widow250Task

# Control (envs/widow250.py): the same for every task.
XYZ_ACTION_SCALE = 0.2
ABC_ACTION_SCALE = 20.0
NUM_SIM_STEPS = 10
NUM_SIM_STEPS_RESET = 50
NUM_SIM_STEPS_GRIPPER = 75  # a discrete gripper open or close
EE_POS_LOW = (0.4, -0.2, -0.34)
EE_POS_HIGH = (0.8, 0.4, -0.1)
GRASP_HEIGHT_THRESHOLD = -0.25  # grasp_success: object above this height ...
GRASP_DISTANCE_THRESHOLD = 0.1  # ... and within this distance of the end effector
DRAWER_OPENED_THRESHOLD = 0.95  # drawer_opened_success: opened fraction above this
DRAWER_CLOSED_THRESHOLD = 0.05  # drawer_top_closed_success: opened fraction below this
IMAGE_SIZE = 48
ACTION_DIM = 8
MIN_OBJECT_DISTANCE = 0.07  # generate_object_positions
BLOCKING_OBJECT = "gatorade"
BLOCKING_IN_TRAY_RANGE = ((0.79, 0.0, -0.34), (0.81, 0.0, -0.34))
BLOCKING_ON_DRAWER_RANGE = ((0.63, 0.2, -0.34), (0.65, 0.2, -0.34))
MAX_LAYOUT_ATTEMPTS = 1000


class Widow250Env(RenderSwitch, gym.Env):
    """A RoboVerse WidowX 250 task (see the module docstring); `task` is a `Widow250Task` or a name in TASKS."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, task: Widow250Task | str = "pick_tray", render_mode: str | None = None,
                 render_size: int = 256, image_size: int = IMAGE_SIZE, camera: S.Camera | None = None, **overrides):
        if isinstance(task, str):
            if task not in TASKS:
                raise ValueError(f"unknown task {task!r}; known: {sorted(TASKS)}")
            task = TASKS[task]
        self.task = dataclasses.replace(task, **overrides) if overrides else task
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.render_size = render_size
        self.image_size = image_size
        self.camera = camera or S.Camera()
        self.action_space = gym.spaces.Box(-1.0, 1.0, (ACTION_DIM,), dtype=np.float32)
        self.render_images = True  # builds observation_space; False: no camera (RenderSwitch)
        self._p = S.new_client()
        self._view, self._projection = self.camera.matrices(self._p, image_size, image_size)
        self._render_matrices = None
        self.layout: dict = {}
        self.is_gripper_open = True
        self.ee_pos_init: np.ndarray | None = None

    # --- spaces ---
    def _observation_spaces(self) -> dict:
        def vec(n, bound=100.0):
            return gym.spaces.Box(-bound, bound, (n,), dtype=np.float64)

        spaces = {
            "image": gym.spaces.Box(0, 255, (self.image_size, self.image_size, 3), dtype=np.uint8),
            "state": vec(10),  # xyz + quaternion + two finger joints + gripper-open flag
            "object_position": vec(3),
            "object_orientation": vec(4),
        }
        if not self.render_images:
            del spaces["image"]
        if self.task.scene == "pick_place":
            spaces["container_position"] = vec(3)
        else:
            spaces["drawer_position"] = vec(3)
            spaces["drawer_handle_position"] = vec(3)
        if self.task.scene == "double_drawer":
            spaces["drawer_top_position"] = vec(3)
            spaces["blocking_object_position"] = vec(3)
            spaces["tray_position"] = vec(3)
        return spaces

    # --- gymnasium API ---
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.layout = self._sample_layout(dict(options or {}))
        self._build_world()
        obs = self._observation()
        self.ee_pos_init = obs["state"][:3].copy()  # RoboVerse's ee_pos_init (the lift target of its policies)
        return obs, self._info()

    def step(self, action):
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (ACTION_DIM,):
            raise ValueError(f"action must have shape ({ACTION_DIM},), got {action.shape}")
        if np.isnan(action).any():
            raise ValueError(f"action has NaN entries: {action}")
        action = np.clip(action, -1, +1)
        p = self._p
        ee_pos, ee_quat = S.link_state(p, self.robot, S.END_EFFECTOR_INDEX)
        target_pos = ee_pos + XYZ_ACTION_SCALE * action[:3]
        target_quat = S.deg_to_quat(p, S.quat_to_deg(p, ee_quat) + ABC_ACTION_SCALE * action[3:6])
        gripper, neutral = action[6], action[7]
        sim_steps = NUM_SIM_STEPS
        if gripper > 0.5 and not self.is_gripper_open:
            sim_steps, self.is_gripper_open = NUM_SIM_STEPS_GRIPPER, True
        elif gripper < -0.5 and self.is_gripper_open:
            sim_steps, self.is_gripper_open = NUM_SIM_STEPS_GRIPPER, False
        gripper_target = np.clip(S.GRIPPER_OPEN_STATE if self.is_gripper_open else S.GRIPPER_CLOSED_STATE,
                                 S.GRIPPER_LIMITS_LOW, S.GRIPPER_LIMITS_HIGH)
        target_pos = np.clip(target_pos, EE_POS_LOW, EE_POS_HIGH)
        S.apply_action_ik(p, self.robot, self.joints, target_pos, target_quat, gripper_target, sim_steps)
        if self.task.use_neutral_action and neutral > 0.5:
            S.move_to_neutral(p, self.robot, self.task.neutral_gripper_open)
        info = self._info()
        reward = float(info["success"])
        return self._observation(), reward, False, False, info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._render_matrices is None:
            self._render_matrices = self.camera.matrices(self._p, self.render_size, self.render_size)
        return S.render(self._p, self.render_size, self.render_size, *self._render_matrices)

    def close(self):
        if getattr(self, "_p", None) is not None:
            self._p.close()
            self._p = None

    # --- the random layout ---
    def _sample_layout(self, options: dict) -> dict:
        rng = self.np_random
        t = self.task
        known = {"object_positions", "container_position", "drawer_slide_steps", "blocking_object_position"}
        unknown = set(options) - known
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown)}; known: {sorted(known)}")
        low, high = t.object_range()
        layout: dict = {}
        fixed_obj = options.get("object_positions")
        fixed_obj = None if fixed_obj is None else np.asarray(fixed_obj, float).reshape(3)
        if t.scene == "pick_place":
            c = t.container
            c_low, c_high = ((c.position_default, c.position_default) if t.fixed_container_position
                             else (c.position_low, c.position_high))
            fixed_c = options.get("container_position")
            for _ in range(MAX_LAYOUT_ATTEMPTS):
                container = np.asarray(fixed_c, float) if fixed_c is not None else rng.uniform(c_low, c_high)
                obj = fixed_obj if fixed_obj is not None else rng.uniform(low, high)
                if fixed_obj is not None or np.linalg.norm(obj - container) > c.min_distance_from_object:
                    break
            else:
                raise RuntimeError("could not place the object away from the container")
            layout["container_position"] = container.tolist()
        else:
            obj = fixed_obj if fixed_obj is not None else rng.uniform(low, high)
            slides = 2 + int(t.start_opened) + int(t.scene == "double_drawer" and t.start_top_opened)
            steps = options.get("drawer_slide_steps")
            if steps is None:
                steps = rng.integers(*S.DRAWER_SLIDE_STEPS, size=slides)
            if len(steps) != slides:
                raise ValueError(f"drawer_slide_steps needs {slides} numbers for this task, got {list(steps)}")
            layout["drawer_slide_steps"] = [int(s) for s in steps]
            if t.scene == "double_drawer":
                b = options.get("blocking_object_position")
                b_range = BLOCKING_IN_TRAY_RANGE if t.blocking_object_in_tray else BLOCKING_ON_DRAWER_RANGE
                layout["blocking_object_position"] = (np.asarray(b, float) if b is not None
                                                      else rng.uniform(*b_range)).tolist()
        layout["object_positions"] = [obj.tolist()]
        return layout

    # --- building the world (the order of RoboVerse's _load_meshes and reset) ---
    def _build_world(self) -> None:
        p, t, lay = self._p, self.task, self.layout
        S.reset_world(p)
        self.table = S.load_table(p)
        self.robot = S.load_robot(p)
        obj_pos = lay["object_positions"][0]
        if t.scene == "pick_place":
            c = t.container
            self.container_position = np.asarray(lay["container_position"], float)
            self.container_position[2] = c.position_z
            self.container = S.load_tray(p, self.container_position, c.scale, c.orientation)
            S.step(p, NUM_SIM_STEPS_RESET)
            self.object = self._load_object(obj_pos)
        else:
            slides = iter(lay["drawer_slide_steps"])
            self.drawer = S.load_drawer(p, t.drawer_position, t.drawer_orientation)
            self.drawer_links = S.DrawerLinks.of(p, self.drawer)
            closed_x = S.slide_drawer(p, self.drawer, self.drawer_links, -1, next(slides))[0]
            self.object = self._load_object(obj_pos)
            opened_x = S.slide_drawer(p, self.drawer, self.drawer_links, +1, next(slides))[0]
            self.drawer_min_x, self.drawer_max_x = closed_x, opened_x  # a left-opening drawer
            if t.start_opened:
                S.slide_drawer(p, self.drawer, self.drawer_links, -1, next(slides))
            if t.scene == "double_drawer":
                top_pos = np.asarray(t.drawer_position) + np.array(S.TOP_DRAWER_OFFSET)
                self.drawer_top = S.load_drawer(p, top_pos, t.drawer_orientation, handle=False)
                self.drawer_top_links = S.DrawerLinks.of(p, self.drawer_top)
                self.tray_position = np.asarray(S.DOUBLE_DRAWER_TRAY_POSITION, float)
                self.tray = S.load_tray(p, self.tray_position, S.DOUBLE_DRAWER_TRAY_SCALE)
                self.blocking_object = S.load_shapenet(p, BLOCKING_OBJECT, lay["blocking_object_position"],
                                                       S.DEFAULT_OBJECT_QUAT, 1.0)
                S.step(p, NUM_SIM_STEPS_RESET)
                if t.start_top_opened:
                    S.slide_drawer(p, self.drawer_top, self.drawer_top_links, -1, next(slides), half=True)
        self.joints = S.movable_joints(p, self.robot)
        S.reset_robot(p, self.robot)
        self.is_gripper_open = True
        if t.start_object_in_gripper:
            p.restoreState(fileName=str(S.OBJECT_IN_GRIPPER_STATE))
            self.is_gripper_open = False

    def _load_object(self, position) -> int:
        t = self.task
        body = S.load_shapenet(self._p, t.object_name, position, t.object_orientation, t.object_scale)
        S.step(self._p, NUM_SIM_STEPS_RESET)
        return body

    # --- what the agent and the scripted policies see ---
    def ee_pose(self) -> tuple[np.ndarray, np.ndarray]:
        return S.link_state(self._p, self.robot, S.END_EFFECTOR_INDEX)

    def drawer_position(self, top: bool = False) -> np.ndarray:
        body, links = (self.drawer_top, self.drawer_top_links) if top else (self.drawer, self.drawer_links)
        return S.link_state(self._p, body, links.slide_joint)[0]

    def drawer_opened_fraction(self, top: bool = False) -> float:
        x = self.drawer_position(top)[0]
        return float((x - self.drawer_min_x) / (self.drawer_max_x - self.drawer_min_x))

    def _observation(self) -> dict:
        p = self._p
        ee_pos, ee_quat = self.ee_pose()
        fingers = S.joint_positions(p, self.robot, self.joints[-2:])
        obj_pos, obj_quat = S.base_pose(p, self.object)
        obs = {
            "state": np.concatenate((ee_pos, ee_quat, fingers, [float(self.is_gripper_open)])),
            "object_position": obj_pos,
            "object_orientation": obj_quat,
        }
        if self.render_images:
            obs["image"] = S.render(p, self.image_size, self.image_size, self._view, self._projection)
        if self.task.scene == "pick_place":
            obs["container_position"] = self.container_position.copy()
        else:
            obs["drawer_position"] = self.drawer_position()
            obs["drawer_handle_position"] = S.link_state(p, self.drawer, self.drawer_links.handle_link)[0]
        if self.task.scene == "double_drawer":
            obs["drawer_top_position"] = self.drawer_position(top=True)
            obs["blocking_object_position"] = S.base_pose(p, self.blocking_object)[0]
            obs["tray_position"] = self.tray_position.copy()
        return obs

    def _info(self) -> dict:
        t = self.task
        ee_pos = self.ee_pose()[0]
        obj_pos = S.base_pose(self._p, self.object)[0]
        grasped = S.is_grasped(obj_pos, ee_pos, GRASP_HEIGHT_THRESHOLD, GRASP_DISTANCE_THRESHOLD)
        # The task has one object, so "any object" and "the target" flags are the same.
        info = {"grasp_success": grasped, "grasp_success_target": grasped}
        if t.scene == "pick_place":
            c = t.container
            placed = S.is_in_container(obj_pos, self.container_position, c.place_success_height_threshold,
                                       c.place_success_radius_threshold)
            info.update(place_success=placed, place_success_target=placed)
        else:
            frac = self.drawer_opened_fraction()
            info.update(drawer_x_pos=float(self.drawer_position()[0]), drawer_opened_percentage=frac,
                        drawer_opened_success=bool(frac > DRAWER_OPENED_THRESHOLD))
        if t.scene == "double_drawer":
            frac_top = self.drawer_opened_fraction(top=True)
            info.update(drawer_top_x_pos=float(self.drawer_position(top=True)[0]),
                        drawer_top_opened_percentage=frac_top,
                        drawer_top_closed_success=bool(frac_top < DRAWER_CLOSED_THRESHOLD))
        info["success"] = bool(info[t.success_key])
        return info
