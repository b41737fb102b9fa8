"""The RoboVerse world on one pybullet client: constants, asset loading, control and the camera.

Every number here is RoboVerse's (commit a443f79: `envs/widow250.py`, `envs/objects.py`,
`bullet/*.py`, `assets/shapenet_object_lists.py`), and the pybullet calls that change the
simulation are made with the same arguments and in the same order as there, so that the port
reproduces the original's trajectories (`tests/test_roboverse_equivalence.py` checks it). The
code is this toolkit's own; each function works on the pybullet client it is given
(`Client`), so several environments can live in one process.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ASSETS = Path(__file__).resolve().parent / "assets"
ROBOT_URDF = ASSETS / "interbotix_descriptions" / "urdf" / "wx250s.urdf"
DRAWER_URDF = ASSETS / "bullet-objects" / "drawer" / "drawer_with_tray_inside.urdf"
DRAWER_NO_HANDLE_URDF = ASSETS / "bullet-objects" / "drawer" / "drawer_no_handle.urdf"
SHAPENET_DIR = ASSETS / "bullet-objects" / "ShapeNetCore"
# The saved world of Widow250PlaceTray-v0 (the object already in the gripper).
OBJECT_IN_GRIPPER_STATE = (ASSETS / "bullet-objects" / "bullet_saved_states" / "objects_in_gripper"
                           / "object_in_gripper_reset.bullet")

# --- physics (bullet/core.py: setup_headless) ---
TIMESTEP = 1.0 / 240
SOLVER_ITERATIONS = 150
GRAVITY = -10.0

# --- the robot: a WidowX 250 6-DoF (envs/widow250.py) ---
ROBOT_BASE_POSITION = (0.6, 0.0, -0.4)
END_EFFECTOR_INDEX = 8
RESET_JOINT_INDICES = (0, 1, 2, 3, 4, 5, 7, 10, 11)
RESET_JOINT_VALUES = (1.57, -0.6, -0.6, 0.0, -1.57, 0.0, 0.0, 0.036, -0.036)
RESET_JOINT_VALUES_GRIPPER_CLOSED = (1.57, -0.6, -0.6, 0.0, -1.57, 0.0, 0.0, 0.015, -0.015)
JOINT_LIMIT_LOWER = (-3.14, -1.88, -1.60, -3.14, -2.14, -3.14, -3.14, 0.015, -0.037)
JOINT_LIMIT_UPPER = (3.14, 1.99, 2.14, 3.14, 1.74, 3.14, 3.14, 0.037, -0.015)
# RoboVerse's loop that builds the joint ranges swaps its names and so hands the IK lower - upper
# (negative ranges). Kept: the IK solutions, and so the trajectories, depend on it.
JOINT_RANGE = tuple(lo - hi for lo, hi in zip(JOINT_LIMIT_LOWER, JOINT_LIMIT_UPPER))
GRIPPER_LIMITS_LOW = JOINT_LIMIT_LOWER[-2:]
GRIPPER_LIMITS_HIGH = JOINT_LIMIT_UPPER[-2:]
GRIPPER_OPEN_STATE = (0.036, -0.036)
GRIPPER_CLOSED_STATE = (0.015, -0.015)
IK_DAMPING = 0.001
IK_MAX_ITERATIONS = 100
IK_RESIDUAL = 0.01
ARM_FORCE, GRIPPER_FORCE, NEUTRAL_FORCE = 5.0, 500.0, 100.0
POSITION_GAIN = 0.03
NEUTRAL_SIM_STEPS = 75

# --- fixed furniture (envs/objects.py) ---
QUAT_Z90 = (0.0, 0.0, 0.707107, 0.707107)  # the orientation of the table, trays and drawers
TABLE_POSITION = (0.75, -0.2, -1.0)
DRAWER_SCALE = 0.1
TOP_DRAWER_OFFSET = (0.0, 0.0, 0.07)
DRAWER_WAIT_STEPS = 30  # bullet/drawer_utils.py: slide_drawer
DRAWER_SLIDE_STEPS = (57, 61)  # [low, high): the random number of steps of each slide
DRAWER_SLIDE_SPEED = 0.5
DRAWER_MOTOR_FORCE = 5.0


@dataclass(frozen=True)
class ShapeNetObject:
    """A ShapeNetCore model (assets/shapenet_object_lists.py and the ShapeNet metadata)."""

    path: str  # <synset>/<model id>
    path_scaling: float

    @property
    def collision_mesh(self) -> Path:
        return SHAPENET_DIR / "ShapeNetCore_vhacd" / self.path / "model.obj"

    @property
    def visual_mesh(self) -> Path:
        return SHAPENET_DIR / "ShapeNetCore.v2" / self.path / "models" / "model_normalized.obj"


SHAPENET_OBJECTS = {
    "gatorade": ShapeNetObject("02876657/d9aee510fd5e8afb93fb5c975e8de2b7", 0.23366564984081412),
    "ball": ShapeNetObject("03991062/8d87b950d8e192f5f51f77a6d7299806", 0.1530489868639284),
    "shed": ShapeNetObject("02843684/7dd57384aa290a835821cea205f2a4bb", 0.19103898957992915),
}
SHAPENET_SCALE = 0.5
SHAPENET_MASS = 0.05
DEFAULT_OBJECT_QUAT = (0.0, 0.0, 1.0, 0.0)


@dataclass(frozen=True)
class ContainerConfig:
    """Where a container goes and when an object counts as placed in it (CONTAINER_CONFIGS)."""

    position_low: tuple[float, float, float]
    position_high: tuple[float, float, float]
    position_default: tuple[float, float, float]
    position_z: float
    orientation: tuple[float, float, float, float]
    scale: float
    place_success_height_threshold: float
    place_success_radius_threshold: float
    min_distance_from_object: float


# The tray of Widow250PickTray-v0 (pybullet_data's tray/tray.urdf).
TRAY = ContainerConfig(
    position_low=(0.5, 0.25, -0.30), position_high=(0.7, 0.25, -0.30), position_default=(0.5, 0.25, -0.30),
    position_z=-0.37, orientation=QUAT_Z90, scale=0.18, place_success_height_threshold=-0.32,
    place_success_radius_threshold=0.04, min_distance_from_object=0.11,
)
DOUBLE_DRAWER_TRAY_POSITION = (0.8, 0.0, -0.37)  # the tray beside the double drawer
DOUBLE_DRAWER_TRAY_SCALE = 0.3


def require_pybullet():
    """pybullet, or one line naming the `roboverse` extra."""
    from viva_lerobot.extras import require

    return require("pybullet", "roboverse", "the RoboVerse port (COG's Widow250 tasks)")


def pybullet_data_path(name: str) -> str:
    require_pybullet()
    import pybullet_data

    return str(Path(pybullet_data.getDataPath()) / name)


# --- the world --------------------------------------------------------------------------------

class Client:
    """pybullet bound to one headless physics client of its own: `p.loadURDF(...)` and so on.

    What pybullet_utils' BulletClient does, except that it connects without an `options`
    string: given one (BulletClient passes ""), pybullet prints "argv[0]=" to stdout.
    """

    def __init__(self):
        pybullet = require_pybullet()

        self._pb = pybullet
        self._id = pybullet.connect(pybullet.DIRECT)
        self._bound: dict = {}

    def __getattr__(self, name: str):
        if name.startswith("_"):
            raise AttributeError(name)
        attr = getattr(self._pb, name)
        if not callable(attr):
            return attr  # a constant (p.GEOM_MESH, ...)
        fn = self._bound.get(name)
        if fn is None:
            fn = self._bound[name] = functools.partial(attr, physicsClientId=self._id)
        return fn

    def close(self) -> None:
        if "_pb" not in self.__dict__:  # __init__ stopped before connecting (pybullet missing)
            return
        if self._pb.isConnected(physicsClientId=self._id):
            self._pb.disconnect(physicsClientId=self._id)

    __del__ = close


def new_client() -> Client:
    return Client()


def reset_world(p) -> None:
    """An empty world with RoboVerse's physics settings (bullet/core.py: reset, setup_headless)."""
    p.resetSimulation()
    p.setPhysicsEngineParameter(numSolverIterations=SOLVER_ITERATIONS)
    p.setTimeStep(TIMESTEP)
    p.setGravity(0, 0, GRAVITY)
    p.stepSimulation()


def step(p, n: int) -> None:
    for _ in range(n):
        p.stepSimulation()


def load_table(p) -> int:
    return p.loadURDF(pybullet_data_path("table/table.urdf"), basePosition=TABLE_POSITION,
                      baseOrientation=QUAT_Z90, globalScaling=1.0)


def load_robot(p) -> int:
    # Loaded with a free base, as RoboVerse does (its URDF has no world link).
    return p.loadURDF(str(ROBOT_URDF), basePosition=ROBOT_BASE_POSITION,
                      baseOrientation=p.getQuaternionFromEuler((0.0, 0.0, 0.0)))


def load_tray(p, position, scale: float, orientation=QUAT_Z90) -> int:
    return p.loadURDF(pybullet_data_path("tray/tray.urdf"), basePosition=position, baseOrientation=orientation,
                      globalScaling=scale)


def load_drawer(p, position, orientation, handle: bool = True) -> int:
    urdf = DRAWER_URDF if handle else DRAWER_NO_HANDLE_URDF
    return p.loadURDF(str(urdf), basePosition=position, baseOrientation=orientation, globalScaling=DRAWER_SCALE)


def load_shapenet(p, name: str, position, orientation, scale: float) -> int:
    """A ShapeNet object: V-HACD collision mesh, textured visual mesh, mass 0.05 kg."""
    try:
        obj = SHAPENET_OBJECTS[name]
    except KeyError:
        raise ValueError(f"unknown object {name!r}; the port ships {sorted(SHAPENET_OBJECTS)}") from None
    s = SHAPENET_SCALE * scale * obj.path_scaling
    mesh_scale = [s, s, s]
    collision = p.createCollisionShape(p.GEOM_MESH, fileName=str(obj.collision_mesh), meshScale=mesh_scale)
    visual = p.createVisualShape(p.GEOM_MESH, fileName=str(obj.visual_mesh), meshScale=mesh_scale)
    body = p.createMultiBody(SHAPENET_MASS, collision, visual)
    p.resetBasePositionAndOrientation(body, position, orientation)
    return body


def reset_robot(p, robot: int) -> None:
    for joint, value in zip(RESET_JOINT_INDICES, RESET_JOINT_VALUES):
        p.resetJointState(robot, joint, value)


def movable_joints(p, body: int) -> list[int]:
    return [j for j in range(p.getNumJoints(body)) if p.getJointInfo(body, j)[2] != p.JOINT_FIXED]


def link_state(p, body: int, link: int) -> tuple[np.ndarray, np.ndarray]:
    pos, quat = p.getLinkState(body, link)[:2]
    return np.asarray(pos), np.asarray(quat)


def base_pose(p, body: int) -> tuple[np.ndarray, np.ndarray]:
    pos, quat = p.getBasePositionAndOrientation(body)
    return np.asarray(pos), np.asarray(quat)


def joint_positions(p, body: int, joints) -> np.ndarray:
    return np.asarray([s[0] for s in p.getJointStates(body, joints)])


# --- control (bullet/control.py) --------------------------------------------------------------

# x * 180 / pi, not x * (180 / pi): the same rounding as RoboVerse, so the same IK targets.
def quat_to_deg(p, quat) -> np.ndarray:
    return np.asarray(p.getEulerFromQuaternion(quat)) * 180.0 / np.pi


def deg_to_quat(p, deg) -> tuple:
    return p.getQuaternionFromEuler(np.asarray(deg) * np.pi / 180.0)


def apply_action_ik(p, robot: int, joints: list[int], target_pos, target_quat, gripper_target, sim_steps: int) -> None:
    """Inverse kinematics to the end-effector target, position control of every joint, `sim_steps` steps."""
    poses = p.calculateInverseKinematics(
        robot, END_EFFECTOR_INDEX, target_pos, target_quat,
        lowerLimits=JOINT_LIMIT_LOWER, upperLimits=JOINT_LIMIT_UPPER, jointRanges=JOINT_RANGE,
        restPoses=RESET_JOINT_VALUES, jointDamping=[IK_DAMPING] * len(joints), solver=0,
        maxNumIterations=IK_MAX_ITERATIONS, residualThreshold=IK_RESIDUAL)
    n = len(joints)
    p.setJointMotorControlArray(robot, joints, controlMode=p.POSITION_CONTROL, targetPositions=poses,
                                forces=[ARM_FORCE] * n, positionGains=[POSITION_GAIN] * n)
    for joint, target in zip(joints[-2:], gripper_target):
        p.setJointMotorControl2(robot, joint, controlMode=p.POSITION_CONTROL, targetPosition=target,
                                force=GRIPPER_FORCE, positionGain=POSITION_GAIN)
    step(p, sim_steps)


def move_to_neutral(p, robot: int, gripper_open: bool) -> None:
    values = RESET_JOINT_VALUES if gripper_open else RESET_JOINT_VALUES_GRIPPER_CLOSED
    n = len(RESET_JOINT_INDICES)
    p.setJointMotorControlArray(robot, RESET_JOINT_INDICES, controlMode=p.POSITION_CONTROL, targetPositions=values,
                                forces=[NEUTRAL_FORCE] * n, positionGains=[POSITION_GAIN] * n)
    step(p, NEUTRAL_SIM_STEPS)


# --- drawers (bullet/drawer_utils.py) ---------------------------------------------------------

@dataclass(frozen=True)
class DrawerLinks:
    """Indices in a drawer body: the sliding joint (whose link is the moving drawer) and the handle link."""

    slide_joint: int
    handle_link: int | None

    @classmethod
    def of(cls, p, drawer: int) -> DrawerLinks:
        infos = [p.getJointInfo(drawer, j) for j in range(p.getNumJoints(drawer))]
        joint_names = [i[1].decode() for i in infos]
        link_names = [i[12].decode() for i in infos]
        handle = link_names.index("handle_r") if "handle_r" in link_names else None
        return cls(slide_joint=joint_names.index("base_frame_joint"), handle_link=handle)


def slide_drawer(p, drawer: int, links: DrawerLinks, direction: int, steps: int, half: bool = False) -> np.ndarray:
    """Drive the drawer open (-1) or closed (+1) for `steps` steps (half as many if `half`), then stop it
    and let it settle as long; returns the drawer's position before it moved."""
    n = steps // 2 if half else steps
    step(p, DRAWER_WAIT_STEPS)
    p.setJointMotorControl2(drawer, links.slide_joint, controlMode=p.VELOCITY_CONTROL,
                            targetVelocity=DRAWER_SLIDE_SPEED * direction, force=DRAWER_MOTOR_FORCE)
    before = link_state(p, drawer, links.slide_joint)[0]
    step(p, n)
    p.setJointMotorControl2(drawer, links.slide_joint, controlMode=p.VELOCITY_CONTROL, targetVelocity=0,
                            force=DRAWER_MOTOR_FORCE)
    step(p, n)
    return before


# --- checks (bullet/object_utils.py) ----------------------------------------------------------

def is_grasped(object_pos: np.ndarray, ee_pos: np.ndarray, height_threshold: float, distance_threshold: float) -> bool:
    return bool(object_pos[2] > height_threshold and np.linalg.norm(object_pos - ee_pos) < distance_threshold)


def is_in_container(object_pos: np.ndarray, container_pos, height_threshold: float, radius: float) -> bool:
    return bool(object_pos[2] < height_threshold
                and np.linalg.norm(object_pos[:2] - np.asarray(container_pos)[:2]) < radius)


# --- the camera (bullet/render.py) ------------------------------------------------------------

@dataclass(frozen=True)
class Camera:
    target: tuple[float, float, float] = (0.6, 0.2, -0.28)
    distance: float = 0.29
    yaw: float = 180.0
    pitch: float = -40.0
    roll: float = 0.0
    fov: float = 60.0
    near: float = 0.1
    far: float = 2.0

    def matrices(self, p, width: int, height: int) -> tuple:
        view = p.computeViewMatrixFromYawPitchRoll(self.target, self.distance, self.yaw, self.pitch, self.roll, 2)
        projection = p.computeProjectionMatrixFOV(self.fov, width / height, self.near, self.far)
        return view, projection


def render(p, width: int, height: int, view, projection) -> np.ndarray:
    """(height, width, 3) uint8 RGB, no shadow (pybullet's TinyRenderer in a headless client)."""
    _, _, rgba, _, _ = p.getCameraImage(width, height, view, projection, shadow=0, lightDirection=[1, 1, 1],
                                        renderer=p.ER_BULLET_HARDWARE_OPENGL,
                                        flags=p.ER_NO_SEGMENTATION_MASK)
    # A pybullet built without numpy returns a flat tuple; with numpy an (h, w, 4) array.
    return np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3].copy()
