"""`DexRoamSimEnv`: the simulated DexRoam robot as a gymnasium environment.

Observation (a dict, exactly what a converted dataset holds per frame):
  "observation.state"                     (53,) float32: EE poses and torso in the base frame
                                           (xyz + rot6d), hands (motor-side, rad), head
  "observation.images.head_stereo_left"   (H, W, 3) uint8 RGB, the head's left view
  "observation.images.head_stereo_right"  (H, W, 3) uint8 RGB, 63 mm to its right
Action: the 56-D action, decoded by `ActionSpace(action_mode).decode` against the current
state: arm/torso targets (relative dT or absolute, in the base frame), absolute hand and head
targets (clipped to their limits), and a base motion (dx, dy, dtheta) in the current base frame,
integrated onto the base's position target. Arms and torso follow their targets through the
damped-least-squares IK of `controller` and position servos.
Info: `is_success`, `milestones` (ordered, latched), `progress` (fraction of milestones),
`task`, `step`, `ik_error` (m, rad residual per pose component), `clipped` (values the decoder
clipped).
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering unless the user chose otherwise

import importlib.util  # noqa: E402
from typing import Any  # noqa: E402

import gymnasium as gym  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from dexroam_train.core import geometry as geo  # noqa: E402
from dexroam_train.core import layout  # noqa: E402
from dexroam_train.core.action_space import ActionSpace  # noqa: E402
from dexroam_train.sim import robot_model as rm  # noqa: E402
from dexroam_train.sim.config import SimConfig, SimSettingError  # noqa: E402
from dexroam_train.sim.controller import PoseIK, tune_servos  # noqa: E402
from dexroam_train.sim.robot import RobotBinding  # noqa: E402
from dexroam_train.sim.scene import compile_scene  # noqa: E402
from dexroam_train.sim.tasks import InitialConditions, MilestoneTracker, make_task  # noqa: E402

LEFT_KEY, RIGHT_KEY = layout.IMAGE_KEYS
SETTLE_S = 0.3  # physics time at reset for objects to come to rest, the robot holding still
# A base position target further than this from the measured base is pulled back to it (the
# base was stopped by an obstacle; its target must not run away).
BASE_TARGET_LEASH = (0.1, 0.2)  # m, rad


class DexRoamSimEnv(gym.Env):
    """The simulated robot in one task. See the module docstring for the spaces."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        task: str = "box_lift",
        action_mode: str = "relative",
        image_size: tuple[int, int] = (96, 128),
        control_hz: float = 10.0,
        physics_dt: float = 0.002,
        max_steps: int | None = None,
        terminate_on_success: bool = False,
        scene_spread: float = 1.0,
        render_mode: str | None = None,
        render_size: tuple[int, int] = (240, 320),
    ):
        self.config = SimConfig(
            task=task,
            action_mode=action_mode,
            image_size=image_size,
            control_hz=control_hz,
            physics_dt=physics_dt,
            max_steps=max_steps,
            terminate_on_success=terminate_on_success,
            scene_spread=scene_spread,
        )
        if render_mode not in (None, "rgb_array"):
            raise SimSettingError("render_mode", render_mode, "None or 'rgb_array'")
        self.render_mode = render_mode
        self.render_size = _check_size("render_size", render_size)
        self.metadata = {**self.metadata, "render_fps": self.config.control_hz}
        self.task = make_task(self.config.task, self.config.scene_spread)
        self.action_space_decoder = ActionSpace.parse(self.config.action_mode)
        height, width = self.config.image_size
        self.model = compile_scene(
            self.task.add_objects,
            self.config.physics_dt,
            max(height, self.render_size[0]),
            max(width, self.render_size[1]),
        )
        self.data = mujoco.MjData(self.model)
        self.binding = RobotBinding(self.model)
        self.task.bind(self.model)
        self._tune_servos()
        posture = {arm: np.array(rm.HOME[arm]) for arm in rm.ARMS}
        self.ik = PoseIK(self.model, self.binding, posture)
        b = self.binding
        self._ramped = np.concatenate(
            [g.actuator for g in (b.base, b.torso, b.head, *b.arms.values())]
        )
        # feed-forward through a position servo: kp (q_ref + kv/kp v_ref + I/kp a_ref - q) - kv qdot
        # = kp (q_ref - q) + kv (v_ref - qdot) + I a_ref, so a joint follows its reference
        # (tune_servos: kv = 2 w I, kp = w^2 I, hence I / kp = (kv / kp / 2)^2)
        kp = self.model.actuator_gainprm[self._ramped, 0]
        kv = -self.model.actuator_biasprm[self._ramped, 2]
        self._ff_velocity = kv / kp
        self._ff_acceleration = (self._ff_velocity / 2.0) ** 2
        self.tracker = MilestoneTracker(self.task.milestones)
        self.max_steps = self.config.max_steps or int(
            round(self.task.max_duration_s * self.config.control_hz)
        )
        self.observation_space = gym.spaces.Dict(
            {
                layout.STATE_KEY: gym.spaces.Box(-np.inf, np.inf, (layout.STATE_DIM,), np.float32),
                LEFT_KEY: gym.spaces.Box(0, 255, (height, width, 3), np.uint8),
                RIGHT_KEY: gym.spaces.Box(0, 255, (height, width, 3), np.uint8),
            }
        )
        self.action_space = gym.spaces.Box(-np.inf, np.inf, (layout.ACTION_DIM,), np.float32)
        self._cameras = None  # renderers are created on first use (EGL context)
        self._overview = None
        self.initial_conditions: InitialConditions | None = None
        self.steps = 0

    # ------------------------------------------------------------------ gym API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        self.initial_conditions = self.task.sample(self.np_random)
        self._place_robot(self.initial_conditions.base)
        self.task.place(d, self.initial_conditions)
        self.binding.hold_current(d)
        mujoco.mj_forward(m, d)
        for _ in range(int(round(SETTLE_S / self.config.physics_dt))):
            mujoco.mj_step(m, d)
        self._body_targets = d.ctrl[self._ramped].copy()
        self._body_velocity = np.zeros_like(self._body_targets)
        self.base_target = self.binding.base_planar(d)
        self.tracker.reset()
        self.steps = 0
        self._last_ik_error: dict[str, tuple[float, float]] = {}
        self._last_clipped: dict[str, int] = {}
        return self._observation(), self._info()

    def step(
        self, action: np.ndarray
    ) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        action = _check_action(action)
        commands = self.action_space_decoder.decode(action[None], self.exact_state())
        before, v0 = self._body_targets, self._body_velocity
        self._apply(commands)
        after = self._body_targets = self.data.ctrl[self._ramped].copy()
        period = 1.0 / self.config.control_hz
        v1 = self._body_velocity = (after - before) / period
        # body joints follow a cubic Hermite reference from the last target (at the speed they
        # had) to the new one (at this step's mean speed): no step input, no stop-and-go at the
        # control rate, and with velocity and acceleration feed-forward no lag behind it
        n = self.config.substeps
        for k in range(n):
            q, v, a = _hermite(before, v0, after, v1, period, (k + 1) / n)
            self.data.ctrl[self._ramped] = q + self._ff_velocity * v + self._ff_acceleration * a
            mujoco.mj_step(self.model, self.data)
        self.steps += 1
        info = self._info()
        reward = float(info["is_success"])
        terminated = bool(self.config.terminate_on_success and info["is_success"])
        truncated = self.steps >= self.max_steps
        return self._observation(), reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        """A third-person view (render_size) for rollout videos; None without render_mode."""
        if self.render_mode != "rgb_array":
            return None
        if self._overview is None:
            load_triton_before_egl()
            self._overview = mujoco.Renderer(self.model, *self.render_size)
            self._overview_camera = mujoco.MjvCamera()
            for key, value in self.task.overview.items():
                setattr(self._overview_camera, key, value)
        self._overview.update_scene(self.data, camera=self._overview_camera)
        return self._overview.render().copy()

    def close(self) -> None:
        for r in [*(self._cameras or []), self._overview]:
            if r is not None:
                r.close()
        self._cameras = self._overview = None

    # ------------------------------------------------------------------ robot readout
    def exact_state(self) -> np.ndarray:
        """The 53-D state in float64 (the observation is its float32 copy)."""
        return self.binding.state(self.data)

    def ee_poses(self) -> dict[str, np.ndarray]:
        """{"arm_left", "arm_right": (4, 4) flange pose in the base frame}: the state's frames."""
        return self.binding.ee_poses(self.data)

    def torso_pose(self) -> np.ndarray:
        """(4, 4) torso pose in the base frame."""
        return self.binding.torso_pose(self.data)

    def base_pose(self) -> np.ndarray:
        """(x, y, yaw) of the base in the world."""
        return self.binding.base_planar(self.data)

    @property
    def control_hz(self) -> float:
        return self.config.control_hz

    @property
    def language(self) -> str:
        return self.task.language

    # ------------------------------------------------------------------ internals
    def _tune_servos(self) -> None:
        scratch = mujoco.MjData(self.model)
        self.data = scratch
        self._place_robot(np.zeros(3))
        b = self.binding
        tune_servos(self.model, scratch, [b.base, b.torso, b.head, *b.arms.values()])
        self.data = mujoco.MjData(self.model)

    def _place_robot(self, base: np.ndarray) -> None:
        b, d = self.binding, self.data
        d.qpos[b.base.qpos] = base
        d.qpos[b.torso.qpos] = rm.HOME["torso"]
        d.qpos[b.head.qpos] = rm.HOME["head"]
        for arm in rm.ARMS:
            d.qpos[b.arms[arm].qpos] = rm.HOME[arm]
        for g in b.hands.values():
            d.qpos[g.qpos] = np.clip(0.0, g.lower, g.upper)

    def _apply(self, commands) -> None:
        b, d = self.binding, self.data
        self.base_target = self._next_base_target(commands.base_delta[0])
        b.set_targets(d, b.base, self.base_target)
        arms = {"arm_left": commands.arm_left[0], "arm_right": commands.arm_right[0]}
        solution = self.ik.solve(d.qpos, commands.torso[0], arms)
        b.set_targets(d, b.torso, solution.torso)
        for arm, q in solution.arms.items():
            b.set_targets(d, b.arms[arm], q)
        b.set_targets(d, b.head, commands.head[0])
        b.set_targets(d, b.hands["hand_left"], commands.hand_left[0])
        b.set_targets(d, b.hands["hand_right"], commands.hand_right[0])
        self._last_ik_error = solution.errors
        self._last_clipped = commands.clipped

    def _next_base_target(self, delta: np.ndarray) -> np.ndarray:
        """The base target moved by `delta`, expressed in the base's current frame, then kept
        within a leash of the measured base."""
        measured = self.binding.base_planar(self.data)
        target = geo.integrate_planar(delta[None], start=self.base_target)[-1]
        offset = target[:2] - measured[:2]
        distance = float(np.linalg.norm(offset))
        if distance > BASE_TARGET_LEASH[0]:
            target[:2] = measured[:2] + offset * (BASE_TARGET_LEASH[0] / distance)
        leash = BASE_TARGET_LEASH[1]
        target[2] = measured[2] + np.clip(target[2] - measured[2], -leash, leash)
        return target

    def _render_views(self) -> tuple[np.ndarray, np.ndarray]:
        if self._cameras is None:
            load_triton_before_egl()
            h, w = self.config.image_size
            self._cameras = [mujoco.Renderer(self.model, h, w) for _ in rm.CAMERAS]
        views = []
        for renderer, camera in zip(self._cameras, rm.CAMERAS):
            renderer.update_scene(self.data, camera=camera)
            views.append(renderer.render().copy())
        return views[0], views[1]

    def _observation(self) -> dict[str, np.ndarray]:
        left, right = self._render_views()
        return {
            layout.STATE_KEY: self.exact_state().astype(np.float32),
            LEFT_KEY: left,
            RIGHT_KEY: right,
        }

    def _info(self) -> dict[str, Any]:
        milestones = self.tracker.update(self.task.conditions(self.data))
        return {
            "is_success": self.task.succeeded(self.data, milestones),
            "milestones": milestones,
            "progress": self.tracker.progress,
            "task": self.task.name,
            "step": self.steps,
            "ik_error": dict(self._last_ik_error),
            "clipped": dict(self._last_clipped),
        }


def load_triton_before_egl() -> None:
    """Import triton (when installed) before the first EGL context of the process.

    Mesa's software EGL (llvmpipe) and triton each load an LLVM: importing triton after an EGL
    context exists segfaults the process, and torch imports triton lazily (e.g. when a policy,
    the trainer or the converter's LeRobot writer loads after a rollout). Loaded first, both
    work."""
    if os.environ.get("MUJOCO_GL") == "egl" and importlib.util.find_spec("triton") is not None:
        import triton  # noqa: F401


def _hermite(p0, v0, p1, v1, T: float, s: float):
    """Position, velocity and acceleration at fraction s of the cubic Hermite segment from
    (p0, v0) to (p1, v1) lasting T."""
    s2, s3 = s * s, s * s * s
    q = (2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s) * T * v0 + (3 * s2 - 2 * s3) * p1
    q = q + (s3 - s2) * T * v1
    v = (
        (6 * s2 - 6 * s) * (p0 - p1) + (3 * s2 - 4 * s + 1) * T * v0 + (3 * s2 - 2 * s) * T * v1
    ) / T
    a = ((12 * s - 6) * (p0 - p1) + (6 * s - 4) * T * v0 + (6 * s - 2) * T * v1) / (T * T)
    return q, v, a


def _check_size(name: str, size) -> tuple[int, int]:
    ok = isinstance(size, (tuple, list)) and len(size) == 2
    if not ok or not all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in size):
        raise SimSettingError(name, size, "(height, width), both > 0")
    return int(size[0]), int(size[1])


def _check_action(action) -> np.ndarray:
    action = np.asarray(action, dtype=np.float64)
    if action.shape != (layout.ACTION_DIM,):
        raise ValueError(f"action: expected shape ({layout.ACTION_DIM},), got {action.shape}")
    return action
