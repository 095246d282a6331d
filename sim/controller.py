"""How the torso and the arms follow pose targets: damped-least-squares differential IK.

Once per control step, from the measured joint angles, on a scratch copy of the model whose base
sits at the origin (so the world frame is the base frame the targets are given in):

1. torso: the 4 torso joints are iterated toward the torso target (`torso_link` pose). Four
   joints cannot reach an arbitrary 6-D pose (three parallel pitch joints and a yaw: the torso
   moves in its sagittal plane, pitches and yaws); the least-squares solution is taken.
2. arms: with the torso at its solution, each arm's 7 joints are iterated toward its flange
   target (`arm_{side}_ee`, the frame the state reports). One redundant DoF per arm is spent on
   a posture term in the exact null space of the task Jacobian, pulling toward the home posture
   (the elbow's swivel), so the same target gives the same joint solution from nearby starts.

Each iteration is dq = J^T (J J^T + lambda^2 I)^-1 e (e = position error and rotation vector,
in the base frame, from `mj_jacSite`/`mj_jacBody`), clamped to a maximum step; a joint that
would pass its limit is held there and the step solved again without it, so the free joints
make up for it. The joint solution becomes the position servos' targets (`tune_servos`).

What it can do: solve reachable targets to a ~1e-5 m residual, stay within joint limits, degrade
gracefully at the edge of the workspace and at singularities (damping: the closest pose is
reached, the residual is reported).
What it cannot do: use the torso to extend an arm's reach (the torso follows its own target),
avoid collisions (the arms pass through tables; only the hands and base collide), plan around
joint limits (a target behind a limit is approached as far as the limit allows; a target far
from the current posture may land on another IK branch), or move faster than the servos.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from dexroam_train.sim import robot_model as rm
from dexroam_train.sim.robot import JointGroup, RobotBinding


@dataclass(frozen=True)
class IKConfig:
    iterations: int = 40
    damping: float = 0.02  # lambda, in m (rotation errors count 1 rad = 1 m)
    max_step: float = 0.25  # rad per iteration per joint
    posture_gain: float = 0.3  # of the null-space pull per iteration
    limit_margin: float = 1e-3  # rad kept from each joint limit
    tolerance: float = 1e-5  # |e| at which the iteration stops
    rotation_weight: float = 0.5  # m per rad in the error that the damping weighs


@dataclass
class IKResult:
    torso: np.ndarray  # (4,) joint targets
    arms: dict[str, np.ndarray]  # {arm: (7,)} joint targets
    errors: dict[str, tuple[float, float]] = field(default_factory=dict)  # (m, rad) residuals


def rotation_error(R_target: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Rotation vector of R_target R^T (world-frame error that rotates R onto R_target)."""
    E = R_target @ R.T
    cos = np.clip((np.trace(E) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arccos(cos)
    axis = np.array([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]])
    if angle < 1e-7:
        return 0.5 * axis
    if np.pi - angle < 1e-4:  # near pi the antisymmetric part vanishes: use the symmetric part
        w = np.sqrt(np.maximum((np.diag(E) + 1.0) / 2.0, 0.0))
        i = int(np.argmax(w))
        v = E[:, i] + E[i, :]
        v[i] = 2.0 * w[i] ** 2
        return angle * v / np.linalg.norm(v)
    return angle * axis / (2.0 * np.sin(angle))


class PoseIK:
    """Damped-least-squares IK of the torso and both arms on a scratch `MjData`."""

    def __init__(
        self,
        model: mujoco.MjModel,
        binding: RobotBinding,
        arm_posture: dict[str, np.ndarray],
        config: IKConfig | None = None,
    ):
        self.model = model
        self.binding = binding
        self.config = config or IKConfig()
        self.arm_posture = {k: np.asarray(v, dtype=np.float64) for k, v in arm_posture.items()}
        self.scratch = mujoco.MjData(model)
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))

    def solve(
        self,
        qpos: np.ndarray,
        torso_target: np.ndarray,
        arm_targets: dict[str, np.ndarray],
    ) -> IKResult:
        """Joint targets for the torso target and the arm flange targets (4x4, base frame),
        starting from the measured `qpos`."""
        d = self.scratch
        d.qpos[:] = qpos
        d.qpos[self.binding.base.qpos] = 0.0  # world frame = base frame
        b = self.binding
        errors = {}
        errors["torso"] = self._iterate(
            b.torso, torso_target, lambda: self._body_frame(b.torso_body), posture=None
        )
        arms = {}
        for arm, target in arm_targets.items():
            site = b.ee_site[arm]
            errors[arm] = self._iterate(
                b.arms[arm],
                target,
                lambda site=site: self._site_frame(site),
                posture=self.arm_posture[arm],
            )
            arms[arm] = d.qpos[b.arms[arm].qpos].copy()
        return IKResult(torso=d.qpos[b.torso.qpos].copy(), arms=arms, errors=errors)

    # ------------------------------------------------------------------ internals
    def _forward(self) -> None:
        mujoco.mj_kinematics(self.model, self.scratch)
        mujoco.mj_comPos(self.model, self.scratch)

    def _site_frame(self, site: int):
        d = self.scratch
        mujoco.mj_jacSite(self.model, d, self._jacp, self._jacr, site)
        return d.site_xpos[site], d.site_xmat[site].reshape(3, 3)

    def _body_frame(self, body: int):
        d = self.scratch
        mujoco.mj_jacBody(self.model, d, self._jacp, self._jacr, body)
        return d.xpos[body], d.xmat[body].reshape(3, 3)

    def _iterate(
        self, group: JointGroup, target: np.ndarray, frame, posture: np.ndarray | None
    ) -> tuple[float, float]:
        cfg = self.config
        d = self.scratch
        lo = group.lower + cfg.limit_margin
        hi = group.upper - cfg.limit_margin
        w = cfg.rotation_weight
        pos_err = rot_err = np.inf
        for _ in range(cfg.iterations):
            self._forward()
            p, R = frame()
            e_pos = target[:3, 3] - p
            e_rot = rotation_error(target[:3, :3], R)
            pos_err, rot_err = float(np.linalg.norm(e_pos)), float(np.linalg.norm(e_rot))
            if pos_err < cfg.tolerance and rot_err * w < cfg.tolerance:
                break
            J = np.vstack([self._jacp[:, group.dof], w * self._jacr[:, group.dof]])
            e = np.concatenate([e_pos, w * e_rot])
            q = d.qpos[group.qpos]
            dq = self._limited_step(J, e, q, lo, hi, posture)
            d.qpos[group.qpos] = np.clip(q + dq, lo, hi)
        return pos_err, rot_err

    def _limited_step(
        self,
        J: np.ndarray,
        e: np.ndarray,
        q: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        posture: np.ndarray | None,
    ) -> np.ndarray:
        """One DLS step (with the null-space posture pull) in which a joint that would pass its
        limit is held there and the step is solved again without it, so the free joints make up
        for it (a clamped joint would otherwise leave the task short)."""
        cfg = self.config
        free = np.ones(len(q), dtype=bool)
        dq = np.zeros(len(q))
        for _ in range(len(q)):
            Jf = J[:, free]
            dq_free = Jf.T @ np.linalg.solve(Jf @ Jf.T + cfg.damping**2 * np.eye(6), e)
            if posture is not None:
                # an exact projector: the damped inverse's would leak the posture pull into the
                # task and leave a steady error
                null = np.eye(Jf.shape[1]) - np.linalg.pinv(Jf, rcond=1e-4) @ Jf
                dq_free += null @ (cfg.posture_gain * (posture - q)[free])
            dq = np.zeros(len(q))
            dq[free] = np.clip(dq_free, -cfg.max_step, cfg.max_step)
            blocked = free & (((q + dq) < lo - 1e-9) | ((q + dq) > hi + 1e-9))
            if not blocked.any():
                break
            free &= ~blocked
            e = e - J[:, blocked] @ (np.clip(q + dq, lo, hi) - q)[blocked]
            if not free.any():
                break
        return np.clip(q + dq, lo, hi) - q


def tune_servos(
    model: mujoco.MjModel, data: mujoco.MjData, groups: list[JointGroup], damping_ratio: float = 1.0
) -> None:
    """Set each joint's servo kp, kv for a critically damped response (at `damping_ratio`) of
    its servo's bandwidth, on the joint's inertia in `data`'s posture (diagonal of the mass
    matrix, armature included): the joints settle well within one control step, which keeps
    the arms where the targets put them and makes replaying recorded motion faithful."""
    mujoco.mj_forward(model, data)
    for group in groups:
        for name, dof, actuator in zip(group.names, group.dof, group.actuator):
            bandwidth = rm.servo_of(name).bandwidth
            if bandwidth is None:
                continue
            inertia = _mass_matrix_diagonal(model, data, dof)
            kp = bandwidth**2 * inertia
            kv = 2.0 * damping_ratio * bandwidth * inertia
            model.actuator_gainprm[actuator, 0] = kp
            model.actuator_biasprm[actuator, 1] = -kp  # position actuator: bias = -kp q - kv qdot
            model.actuator_biasprm[actuator, 2] = -kv


def _mass_matrix_diagonal(model: mujoco.MjModel, data: mujoco.MjData, dof: int) -> float:
    """M[dof, dof] through mj_mulM (whose signature MuJoCo 3 and 4 share)."""
    unit = np.zeros(model.nv)
    unit[dof] = 1.0
    out = np.zeros(model.nv)
    mujoco.mj_mulM(model, data, out, unit)
    return float(out[dof])
