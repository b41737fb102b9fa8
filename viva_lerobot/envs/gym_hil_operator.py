"""A scripted operator for gym-hil's pick-cube (LeRobot's HIL-SERL simulator), so that LeRobot's own recorder
(`gym_manipulator --mode=record`) records successes and failures with nobody at a keyboard.

LeRobot records gym-hil episodes from the operator: its control loop steps the env with a neutral action and
records the action the operator took instead (`info["teleop_action"]` where `info["is_intervention"]`), which
gym-hil's `InputsControlWrapper` fills from a keyboard or a gamepad. `ScriptedPickOperator` takes that wrapper's
place and contract: every step it intervenes with a scripted pick (above the cube, down, close the gripper,
lift) plus Gaussian noise. In a share `miss_rate` of the episodes (drawn at reset) it aims `miss_offset` metres
beside the cube, so the gripper closes on nothing and the episode runs out (a failure); the others lift the
cube 10 cm (gym-hil's success: `next.reward` = 1, the episode ends). The noise, the misses and their direction
come from one generator seeded by `seed`, so a recording is the same every time.

Registered as `gym_hil/PandaPickCubeScripted-v0` (the namespace lerobot's `make_robot_env` builds ids in:
`--env.name=gym_hil --env.task=PandaPickCubeScripted-v0`); `viva-hilserl` imports it. The id takes
`gym.make`'s keyword arguments lerobot passes (image_obs, render_mode, use_gripper, gripper_penalty) and the
operator's own. Written here rather than taken from gym-hil: gym-hil 0.1.14 has no scripted or replayed
operator, only the keyboard and the gamepad.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

ENV_ID = "gym_hil/PandaPickCubeScripted-v0"
MAX_STEPS = 100  # gym-hil's own limit for pick-cube
STEP_M = 0.025  # gym-hil's end-effector step for an action of 1 (DEFAULT_EE_STEP_SIZE)
HOVER_M = 0.08  # the height above the cube the gripper comes down from
CLOSE_STEPS = 4  # steps with the gripper closing before the lift
GRIPPER_OPEN, GRIPPER_STAY, GRIPPER_CLOSE = 0.0, 1.0, 2.0  # gym-hil's gripper command in [0, 2]


class ScriptedPickOperator(gym.Wrapper):
    """gym-hil's pick-cube with a scripted operator intervening every step (gym-hil's InputsControlWrapper's
    `info` contract: is_intervention, teleop_action, rerecord_episode)."""

    def __init__(self, env: gym.Env, *, miss_rate: float = 0.5, miss_offset: float = 0.06, noise: float = 0.1,
                 seed: int = 0, fast_render: bool = True):
        super().__init__(env)
        if not 0.0 <= miss_rate <= 1.0:
            raise ValueError(f"miss_rate must be in [0, 1], got {miss_rate}")
        if miss_offset < 0 or noise < 0:
            raise ValueError(f"miss_offset and noise must be >= 0, got {miss_offset}, {noise}")
        self.miss_rate, self.miss_offset, self.noise = float(miss_rate), float(miss_offset), float(noise)
        self.rng = np.random.default_rng(seed)
        self.aim = np.zeros(3)
        self.phase, self.closing = "hover", 0
        self.episode_misses: list[bool] = []  # one per episode begun: whether the operator aimed beside the cube
        if fast_render:
            self._plain_render()

    def _plain_render(self) -> None:
        """Shadows and reflections off in gym-hil's renderer (software rendering: 0.2 s a two-camera step
        instead of about 1.5 s); the physics is the same, every frame of a recording looks alike."""
        import mujoco

        viewer = getattr(self.env.unwrapped, "_viewer", None)
        if viewer is not None:
            viewer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
            viewer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0

    def _sensor(self, name: str) -> np.ndarray:
        return np.array(self.env.unwrapped._data.sensor(name).data, dtype=np.float64)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        miss = bool(self.rng.random() < self.miss_rate)
        angle = self.rng.uniform(0, 2 * np.pi)
        self.aim = self.miss_offset * np.array([np.cos(angle), np.sin(angle), 0.0]) if miss else np.zeros(3)
        self.phase, self.closing = "hover", 0
        self.episode_misses.append(miss)
        return obs, info

    def operator_action(self) -> np.ndarray:
        """The operator's action [dx, dy, dz, gripper] (gym-hil's 4-d end-effector action) for the current state."""
        tcp, target = self._sensor("2f85/pinch_pos"), self._sensor("block_pos") + self.aim
        gripper = GRIPPER_OPEN
        if self.phase == "hover":
            goal = target + [0.0, 0.0, HOVER_M]
            if np.linalg.norm(goal - tcp) < 0.015:
                self.phase = "descend"
        if self.phase == "descend":
            goal = target + [0.0, 0.0, -0.005]
            if np.linalg.norm(goal - tcp) < 0.012:
                self.phase = "close"
        if self.phase == "close":
            goal, gripper = tcp, GRIPPER_CLOSE
            self.closing += 1
            if self.closing > CLOSE_STEPS:
                self.phase = "lift"
        if self.phase == "lift":
            goal, gripper = tcp + [0.0, 0.0, 2 * STEP_M], GRIPPER_CLOSE
        move = np.clip((goal - tcp) / STEP_M, -1, 1) + self.rng.normal(0.0, self.noise, 3)
        return np.array([*np.clip(move, -1, 1), gripper], dtype=np.float32)

    def step(self, action):
        action = self.operator_action()  # the operator always intervenes: the policy's action is not used
        obs, reward, terminated, truncated, info = self.env.step(action)
        info["is_intervention"] = True
        info["teleop_action"] = action
        info["rerecord_episode"] = False
        return obs, reward, terminated, truncated, info


def make_scripted_pick_cube(*, miss_rate: float = 0.5, miss_offset: float = 0.06, noise: float = 0.1,
                            seed: int = 0, fast_render: bool = True, **kwargs) -> gym.Env:
    """gym-hil's pick-cube (its own wrappers: gripper penalty, end-effector actions) with `ScriptedPickOperator`
    in place of its keyboard / gamepad and no reset delay (the delay is for a person)."""
    from gym_hil.wrappers.factory import make_env

    env = make_env("gym_hil/PandaPickCubeBase-v0", use_inputs_control=False, reset_delay_seconds=0.0,
                   gripper_penalty=kwargs.pop("gripper_penalty", -0.05), use_gripper=kwargs.pop("use_gripper", True),
                   **kwargs)
    return ScriptedPickOperator(env, miss_rate=miss_rate, miss_offset=miss_offset, noise=noise, seed=seed,
                                fast_render=fast_render)
