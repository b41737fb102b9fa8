"""A scripted expert for the cabinet tasks: waypoints in task space, DLS inverse kinematics.

The expert reads the simulator's state (privileged: handle positions and door joints) and moves
the end-effector site (`end_effector`, between the fingertips) in four phases:

1. approach: in joint space to a pre-grasp pose 8 cm in front of the handle, gripper open and
   pointing into the cabinet (+y), fingers across the vertical handle. The pose comes from inverse
   kinematics that, among the poses with the site there, picks one the arm reaches soonest;
2. reach: in task space onto the handle's axis;
3. close the fingers;
4. open the door, holding the handle: the slide door along its rail (+x), the hinge door along the
   arc its handle describes about the hinge, a little ahead of the door's angle. The gripper may
   turn about the vertical handle (the heading is left free), so the arm follows the door easily.

Task-space phases turn the site's desired linear and angular velocity (proportional to the error,
clipped) into joint velocities with damped least squares on the site's Jacobian (`mujoco.mj_jacSite`),
plus a small null-space pull toward the starting posture. Joint velocities become actions through
the measured speed per unit action, with the action that holds the arm against gravity added.
Without action noise it opens each cabinet within 50 steps (`benchmarks/kitchen_expert.py`:
50 of 50 seeded episodes per task; the hinge opens at step 43, the slide at step 29).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from viva_lerobot.envs.kitchen.env import ACTION_DIM, check_task

# Bump whenever the expert's behaviour changes: generated datasets' shard names include it.
EXPERT_VERSION = 2
ARM_DOFS = 7
# The env turns an action a into a position target for the joints' servos, q + a * 2 rad/s * 0.08 s
# (FrankaRobot.act_rng, dt). The joints' damping lets the servo reach only part of that speed, so
# the expert divides its joint velocities by the speed measured per unit action (below), and adds
# the action whose servo torque holds the arm against gravity.
ACTION_RATE = 2.0  # rad/s per unit action: the servo target's speed
# rad/s per unit action that each arm joint reaches (measured: a steady action of +-1 for 4 steps;
# joints 1-4 have damping 100 and servo gain 870, joints 5-7 damping 10 and gain 120).
VEL_PER_ACTION = np.array([0.85, 0.85, 0.85, 0.85, 1.1, 1.1, 1.1])
OPEN, CLOSE = 1.0, -1.0  # finger action: the fingers' position targets grow (open) or shrink (close)


@dataclass
class ControllerGains:
    kp: float = 12.0  # 1/s: desired site velocity per metre of position error
    kr: float = 6.0  # 1/s: desired angular velocity per radian of orientation error
    v_max: float = 1.0  # m/s
    w_max: float = 2.0  # rad/s
    damping: float = 0.05  # lambda of the damped least squares
    k_null: float = 1.0  # 1/s: null-space pull toward the starting posture


def _quat_err(q_target: np.ndarray, q_current: np.ndarray) -> np.ndarray:
    """The rotation (axis * angle, world frame) that takes q_current to q_target."""
    import mujoco

    neg = np.zeros(4)
    mujoco.mju_negQuat(neg, q_current)
    d = np.zeros(4)
    mujoco.mju_mulQuat(d, q_target, neg)
    if d[0] < 0:
        d = -d
    v = np.zeros(3)
    mujoco.mju_quat2Vel(v, d, 1.0)
    return v


def _rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def yaw_of(rot: np.ndarray) -> float:
    """The heading of the gripper's approach axis (the site's z) in the horizontal plane: 0 is +y."""
    a = rot[:, 2]
    return float(np.arctan2(-a[0], a[1]))


class SiteController:
    """Joint velocities that move a MuJoCo site toward a target pose (weighted damped least squares).

    The task has six rows, the site's linear velocity and its angular velocity in world axes;
    `yaw_weight` scales the row of rotation about the vertical (0: the gripper may turn freely about
    the vertical, as it may when it holds a vertical handle).
    """

    def __init__(self, model, site: str = "end_effector", gains: ControllerGains | None = None):
        import mujoco

        self.m = model
        self.site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
        if self.site < 0:
            raise ValueError(f"the model has no site {site!r}")
        self.g = gains or ControllerGains()
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))
        self.q_home: np.ndarray | None = None

    def pose(self, data) -> tuple[np.ndarray, np.ndarray]:
        """(position, rotation matrix) of the site."""
        return data.site_xpos[self.site].copy(), data.site_xmat[self.site].reshape(3, 3).copy()

    def joint_velocities(self, data, target_pos: np.ndarray, target_rot: np.ndarray,
                         yaw_weight: float = 1.0, null: np.ndarray | None = None) -> np.ndarray:
        """Joint velocities toward the target; `null` (default: the pull toward `q_home`) is a
        joint velocity of which only the part that leaves the site's motion unchanged is added."""
        import mujoco

        g = self.g
        pos, rot = self.pose(data)
        v = g.kp * (target_pos - pos)
        n = np.linalg.norm(v)
        if n > g.v_max:
            v *= g.v_max / n
        qt, qc = np.zeros(4), np.zeros(4)
        mujoco.mju_mat2Quat(qt, target_rot.reshape(-1))
        mujoco.mju_mat2Quat(qc, rot.reshape(-1))
        w = g.kr * _quat_err(qt, qc)
        n = np.linalg.norm(w)
        if n > g.w_max:
            w *= g.w_max / n
        mujoco.mj_jacSite(self.m, data, self._jacp, self._jacr, self.site)
        weights = np.array([1.0, 1.0, 1.0, 1.0, 1.0, yaw_weight])
        J = weights[:, None] * np.vstack([self._jacp[:, :ARM_DOFS], self._jacr[:, :ARM_DOFS]])
        twist = weights * np.concatenate([v, w])
        JJt = J @ J.T + g.damping ** 2 * np.eye(6)
        pinv = J.T @ np.linalg.inv(JJt)
        qdot = pinv @ twist
        if null is None and self.q_home is not None:
            null = g.k_null * (self.q_home - data.qpos[:ARM_DOFS])
        if null is not None:
            qdot += (np.eye(ARM_DOFS) - pinv @ J) @ null
        return qdot

    def solve_ik(self, data, target_pos: np.ndarray, target_rot: np.ndarray, speeds: np.ndarray,
                 yaw_weight: float = 1.0, iterations: int = 300, p: int = 10) -> np.ndarray:
        """Arm joint angles that put the site at the target pose and that the arm reaches soonest
        from the current ones, moving every joint at its speed (`speeds`, rad/s).

        Newton steps of the weighted least squares toward the pose; in its null space, gradient
        steps on a smooth maximum (a p-norm) of the joints' travel times |q - q_now| / speed. A
        copy of `data` is moved, not `data`.
        """
        import mujoco

        scratch = mujoco.MjData(self.m)
        scratch.qpos[:] = data.qpos
        q_now = data.qpos[:ARM_DOFS].copy()
        lo, hi = self.m.jnt_range[:ARM_DOFS, 0], self.m.jnt_range[:ARM_DOFS, 1]
        for _ in range(iterations):
            mujoco.mj_kinematics(self.m, scratch)
            mujoco.mj_comPos(self.m, scratch)
            d = (scratch.qpos[:ARM_DOFS] - q_now) / speeds
            f = np.linalg.norm(d, p) + 1e-9
            grad = (np.abs(d) / f) ** (p - 1) * np.sign(d) / speeds  # d f / d q
            null = -0.05 * grad / (np.linalg.norm(grad) + 1e-9)  # 0.05 rad per iteration
            step = self.joint_velocities(scratch, target_pos, target_rot, yaw_weight, null * self.g.kp) / self.g.kp
            scratch.qpos[:ARM_DOFS] = np.clip(scratch.qpos[:ARM_DOFS] + step, lo, hi)
        return scratch.qpos[:ARM_DOFS].copy()


def _site_pos(model, data, name: str) -> np.ndarray:
    import mujoco

    return data.site_xpos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name)].copy()


def _joint(model, name: str) -> tuple[int, np.ndarray]:
    """(qpos address, anchor body id) of a joint."""
    import mujoco

    j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
    return int(model.jnt_qposadr[j]), j


class CabinetExpert:
    """The scripted expert of one task; `act(env)` gives the next action (call `reset()` per episode)."""

    # Approach: the handles face the robot (-y); the gripper points +y with its fingers across x.
    STANDOFF = 0.08  # m in front of the handle before moving onto it
    GRASP_DEPTH = 0.0  # m: the site this far beyond the handle's axis along the heading
    YAW_WEIGHT = 0.3  # weight of the heading row (rotation about the vertical) before the handle is held
    CLOSE_STEPS = 1  # the fingers go on closing while the door moves
    GRASP_HEIGHT = 0.0  # m: grasp this far above the middle of the handle (0.16 m each way)
    JOINT_GAIN = 10.0  # 1/s: joint velocity per radian still to go in the joint-space approach
    JOINT_AT = 0.04  # rad: the pre-grasp pose is reached when every joint is this close
    AT = 0.025  # m: a waypoint is reached within this distance
    # rad: the hinge target runs this far ahead of the door's angle (0.2-0.3 opened it soonest;
    # turning the gripper with the door, even softly, made the pull slower: it was left free)
    HINGE_LEAD = 0.3
    HINGE_OPEN = 1.5  # rad: pull until the target reaches this
    SLIDE_OPEN = 0.30  # m of slide travel to aim for (success at 0.07, the joint stops at 0.44)

    def __init__(self, task: str, gains: ControllerGains | None = None):
        check_task(task)
        self.task = task
        self.gains = gains or ControllerGains()
        self.ctrl = None

    def reset(self) -> None:
        self.phase = "approach"
        self.closing = 0
        self.ctrl = None

    def _setup(self, model, data) -> None:
        self.ctrl = SiteController(model, gains=self.gains)
        self.ctrl.q_home = data.qpos[:ARM_DOFS].copy()
        # Gripper pointing +y (the site's z), fingers across x (its y), its x up: the start's
        # orientation squared to the world axes.
        self.rot0 = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
        pregrasp = self._handle(model, data) - np.array([0.0, self.STANDOFF, 0.0])
        self.q_pregrasp = self.ctrl.solve_ik(data, pregrasp, self.rot0, VEL_PER_ACTION, self.YAW_WEIGHT)
        if self.task == "hinge":
            self.q_door, jid = _joint(model, "right_hinge_cabinet")
            self.hinge_axis_pt = data.xanchor[jid].copy()
            handle = self._handle(model, data)
            door = data.qpos[self.q_door]
            self.handle_rel0 = _rot_z(-door) @ (handle - self.hinge_axis_pt)  # at door angle 0
        else:
            self.q_door, _ = _joint(model, "slide_cabinet")

    @staticmethod
    def _hold(model, data, dt: float) -> np.ndarray:
        """The action whose servo torque (gain * target offset) cancels gravity and Coriolis forces."""
        kp = model.actuator_gainprm[:ARM_DOFS, 0]
        return data.qfrc_bias[:ARM_DOFS] / (kp * ACTION_RATE * dt)

    def _handle(self, model, data) -> np.ndarray:
        """The point of the handle's (vertical) axis to grasp: GRASP_HEIGHT from its middle."""
        site = _site_pos(model, data, "hinge_site2" if self.task == "hinge" else "slide_site")
        return site + np.array([0.0, 0.0, self.GRASP_HEIGHT])

    def act(self, env) -> np.ndarray:
        m, d = env.model, env.data
        if self.ctrl is None:
            self._setup(m, d)
        pos, rot = self.ctrl.pose(d)
        yaw = yaw_of(rot)
        approach = np.array([-np.sin(yaw), np.cos(yaw), 0.0])  # the gripper's heading, horizontal
        handle = self._handle(m, d)
        finger = OPEN
        heading, yaw_weight = 0.0, self.YAW_WEIGHT  # face the cabinet (softly) until the handle is held
        qdot = None
        if self.phase == "approach":
            # In joint space, straight to the pre-grasp pose: every joint arrives together, at the
            # speed of the slowest (the shortest time the joints allow).
            dq = self.q_pregrasp - d.qpos[:ARM_DOFS]
            if np.abs(dq).max() < self.JOINT_AT:
                self.phase = "reach"
            else:
                qdot = self.JOINT_GAIN * dq
        if self.phase == "reach":
            target = handle + self.GRASP_DEPTH * approach
            if np.linalg.norm(target - pos) < self.AT:
                self.phase = "close"
        if self.phase == "close":
            target, finger = handle + self.GRASP_DEPTH * approach, CLOSE
            self.closing += 1
            if self.closing >= self.CLOSE_STEPS:
                self.phase = "open_door"
        if self.phase == "open_door":
            # Move the handle (and the grasp with it) to a point ahead on its path; the heading is free.
            finger, heading, yaw_weight = CLOSE, yaw, 0.0
            door = d.qpos[self.q_door]
            if self.task == "slide":
                ahead = handle + np.array([max(self.SLIDE_OPEN - door, 0.0), 0.0, 0.0])
            else:
                ahead = self.hinge_axis_pt + _rot_z(min(door + self.HINGE_LEAD, self.HINGE_OPEN)) @ self.handle_rel0
            target = pos + (ahead - handle)
        if qdot is None:
            turn = float(np.clip(heading - yaw, -0.3, 0.3))  # a bounded step toward the heading
            qdot = self.ctrl.joint_velocities(d, target, _rot_z(yaw + turn) @ self.rot0, yaw_weight)
        a = np.zeros(ACTION_DIM)
        arm = qdot / VEL_PER_ACTION
        peak = np.abs(arm).max()
        if peak > 1.0:  # scale the whole arm command, keeping its direction (clipping would bend it)
            arm /= peak
        a[:ARM_DOFS] = arm + self._hold(m, d, env.kitchen.robot_env.dt)
        a[ARM_DOFS:] = finger
        return np.clip(a, -1.0, 1.0)
