"""Kinematic replay of transferred trajectories on the S1-like robot model (paper Tab. "replay").

The absolute targets of a trajectory (arm and torso EE poses in the base frame, head yaw/pitch)
are tracked frame by frame with damped-least-squares IK (pinocchio), warm-started from the
previous frame's solution. The report gives, per component, the position (mm) and rotation
(degree) error between the reached and the target pose, the IK failures (frames whose residual
exceeds a threshold) and how many episodes completed without any failure.

Targets come from
- an Episode (its absolute trajectories),
- a dataset's states (the arm/torso pose9 slots, head yaw/pitch), or
- actions decoded by the dataset's `ActionSpace` (relative: composed onto each state, T_t dT_t,
  or integrated open loop from the first state, the full transferred trajectory; absolute: the
  action's targets).

Order per frame: the torso (4 joints) is solved first; each arm (7 joints) is then solved with
the torso joints held at that solution, since arm targets are expressed in the base frame.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Literal

import numpy as np
import pinocchio as pin

from dexroam_train.core import geometry as geo
from dexroam_train.core import layout
from dexroam_train.core.action_space import ActionSpace

URDF_NAME = "s1_like.urdf"
POSE_TARGETS = ("torso", "arm_left", "arm_right")  # solved in this order
COMPONENT_FRAMES = {"torso": "torso_link", "arm_left": "arm_left_ee", "arm_right": "arm_right_ee"}
COMPONENT_JOINTS = {
    "torso": [f"torso_joint{i}" for i in range(1, 5)],
    "arm_left": [f"arm_left_joint{i}" for i in range(1, 8)],
    "arm_right": [f"arm_right_joint{i}" for i in range(1, 8)],
    "head": ["head_yaw_joint", "head_pitch_joint"],
}
REPORT_COMPONENTS = ("torso", "arm_left", "arm_right", "head")


def default_urdf() -> Path:
    """Path of the bundled S1-like URDF (package data of dexroam_train.core, assets/)."""
    return Path(str(resources.files("dexroam_train.core") / "assets" / URDF_NAME))


# --------------------------------------------------------------------------- targets
@dataclass
class Targets:
    """Absolute targets of one trajectory, length T, in the robot base frame."""

    poses: dict[str, np.ndarray]  # {"torso"|"arm_left"|"arm_right": (T, 4, 4)}
    head: np.ndarray  # (T, 2) yaw, pitch (rad)
    name: str = ""
    task: str = ""

    def __len__(self) -> int:
        return len(self.head)


def targets_from_states(state: np.ndarray, name: str = "", task: str = "") -> Targets:
    """Targets from a (T, 53) state sequence (arm/torso pose9 in the base frame, head)."""
    state = np.asarray(state, dtype=np.float64)
    if state.ndim != 2 or state.shape[1] != layout.STATE_DIM:
        raise ValueError(f"{name or 'state'}: expected (T, {layout.STATE_DIM}), got {state.shape}")
    parts = layout.split_state(state)
    poses = {c: geo.pose9_to_matrix(parts[c]) for c in POSE_TARGETS}
    return Targets(poses, parts["head"].copy(), name, task)


def targets_from_actions(
    state: np.ndarray,
    action: np.ndarray,
    mode: Literal["closed_loop", "open_loop"] = "closed_loop",
    semantics: ActionSpace | str = "relative",
    name: str = "",
    task: str = "",
) -> Targets:
    """Targets a controller receives from (T, 56) actions, decoded by `ActionSpace.decode`.

    closed_loop: each action is a one-step chunk decoded from its own state (relative:
    target_t = T_t(state) @ dT_t, one step ahead of each state);
    open_loop: the actions are one chunk decoded from the first state (relative:
    target_t = T_0 dT_0 ... dT_t, the whole transferred trajectory, errors accumulate);
    absolute: the action's pose9 slots are the targets either way. Head targets are the
    action's head (not clipped: the replay measures what was recorded)."""
    state = np.asarray(state, dtype=np.float64)
    action = np.asarray(action, dtype=np.float64)
    if action.ndim != 2 or action.shape[1] != layout.ACTION_DIM or len(action) != len(state):
        raise ValueError(
            f"{name or 'action'}: expected ({len(state)}, {layout.ACTION_DIM}), got {action.shape}"
        )
    space = ActionSpace.parse(semantics, where=f"{name or 'replay'} action_mode")
    if mode == "closed_loop":
        cmd = space.decode(action[:, None], state, clip_hands=False, clip_head=False)
        poses = {c: getattr(cmd, c)[:, 0] for c in POSE_TARGETS}
        head = cmd.head[:, 0]
    elif mode == "open_loop":
        cmd = space.decode(action, state[0], clip_hands=False, clip_head=False)
        poses = {c: getattr(cmd, c) for c in POSE_TARGETS}
        head = cmd.head
    else:
        raise ValueError(f"mode must be 'closed_loop' or 'open_loop', got {mode!r}")
    return Targets(poses, head, name, task)


# --------------------------------------------------------------------------- robot + IK
@dataclass
class IKSettings:
    damping: float = 1e-4  # lambda^2 of the damped least squares step
    max_iterations: int = 60
    first_frame_iterations: int = 200
    restarts: int = 8  # random restarts on the first frame when the neutral start fails
    tolerance_position_m: float = 1e-5
    tolerance_rotation_rad: float = 1e-5
    # Residuals above these count as an IK failure of that component at that frame.
    fail_position_m: dict[str, float] = field(
        default_factory=lambda: {"torso": 0.03, "arm_left": 0.01, "arm_right": 0.01}
    )
    fail_rotation_deg: dict[str, float] = field(
        default_factory=lambda: {"torso": 5.0, "arm_left": 5.0, "arm_right": 5.0}
    )
    centering_gain: float = 0.05  # null-space pull toward mid-range (redundant chains)
    restart_every: int = 10  # frames between restarts while a target stays unreachable
    seed: int = 0


class S1Like:
    """The kinematic S1-like robot: FK and per-component damped-least-squares IK."""

    def __init__(self, urdf: str | Path | None = None):
        path = Path(urdf) if urdf is not None else default_urdf()
        if not path.is_file():
            raise FileNotFoundError(f"robot model not found: {path}")
        self.model = pin.buildModelFromUrdf(str(path))
        self.data = self.model.createData()
        self.frame_ids = {c: self._frame(f, path) for c, f in COMPONENT_FRAMES.items()}
        self.joint_idx = {c: self._joints(js, path) for c, js in COMPONENT_JOINTS.items()}
        self.lower = self.model.lowerPositionLimit.copy()
        self.upper = self.model.upperPositionLimit.copy()

    def _frame(self, name: str, path: Path) -> int:
        if not self.model.existFrame(name):
            raise KeyError(f"{path}: frame {name!r} missing")
        return self.model.getFrameId(name)

    def _joints(self, names: Sequence[str], path: Path) -> np.ndarray:
        idx = []
        for n in names:
            if not self.model.existJointName(n):
                raise KeyError(f"{path}: joint {n!r} missing")
            j = self.model.joints[self.model.getJointId(n)]
            if j.nq != 1 or j.nv != 1:
                raise ValueError(f"{path}: joint {n!r} must be 1-DoF")
            idx.append(j.idx_q)
        return np.asarray(idx)

    def neutral(self) -> np.ndarray:
        """All joints at 0 clipped into their limits (torso limits exclude 0 on one side)."""
        return np.clip(pin.neutral(self.model), self.lower, self.upper)

    def random_configuration(self, rng: np.random.Generator, margin: float = 0.0) -> np.ndarray:
        """Uniform in the joint limits shrunk by `margin` (fraction of the range) at each end;
        the planar base stays at the origin (targets live in the base frame)."""
        lo, hi = self.lower, self.upper
        span = hi - lo
        q = rng.uniform(lo + margin * span, hi - margin * span)
        q[:3] = 0.0
        return q

    def limit_margin(self, q: np.ndarray, component: str) -> float:
        """Smallest distance of a component's joints to a limit, as a fraction of the range."""
        cols = self.joint_idx[component]
        span = self.upper[cols] - self.lower[cols]
        return float(
            np.min(np.minimum(q[cols] - self.lower[cols], self.upper[cols] - q[cols]) / span)
        )

    def fk(self, q: np.ndarray, component: str) -> np.ndarray:
        """(4, 4) pose of a component's frame in the base frame."""
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.frame_ids[component]].homogeneous.copy()

    def solve(
        self,
        q: np.ndarray,
        component: str,
        target: np.ndarray,
        settings: IKSettings,
        iterations: int,
    ) -> tuple[np.ndarray, float, float]:
        """DLS IK for one component's joints (others held), from q. Returns (q, position
        error m, rotation error rad) of the best iterate."""
        fid, cols = self.frame_ids[component], self.joint_idx[component]
        target_se3 = pin.SE3(target[:3, :3], target[:3, 3])
        q = q.copy()
        best = (q.copy(), np.inf, np.inf)
        eye = np.eye(6)
        for _ in range(iterations + 1):
            pin.framesForwardKinematics(self.model, self.data, q)
            current = self.data.oMf[fid]
            pos_err = float(np.linalg.norm(target_se3.translation - current.translation))
            rot_err = float(geo.rotation_angle(current.rotation.T @ target_se3.rotation))
            if pos_err + rot_err < best[1] + best[2]:
                best = (q.copy(), pos_err, rot_err)
            if (
                pos_err < settings.tolerance_position_m
                and rot_err < settings.tolerance_rotation_rad
            ):
                break
            # Error twist in the local frame: log(current^-1 target); its Jacobian w.r.t. the
            # joints is Jlog6 * J_local (right-trivialized), the standard pinocchio IK form.
            delta = current.actInv(target_se3)
            err = pin.log6(delta).vector
            J = pin.computeFrameJacobian(self.model, self.data, q, fid, pin.LOCAL)[:, cols]
            J = pin.Jlog6(delta.inverse()) @ J
            J_pinv = J.T @ np.linalg.solve(J @ J.T + settings.damping * eye, eye)
            dq = J_pinv @ err
            # Redundancy (7-DoF arms): drift toward the middle of the joint range inside the
            # task null space, so that a warm-started solution does not walk into a limit.
            if settings.centering_gain > 0 and len(cols) > 6:
                mid = 0.5 * (self.lower[cols] + self.upper[cols])
                span = self.upper[cols] - self.lower[cols]
                pull = settings.centering_gain * (mid - q[cols]) / (0.5 * span) ** 2
                dq = dq + (np.eye(len(cols)) - J_pinv @ J) @ pull
            q_new = np.clip(q[cols] + dq, self.lower[cols], self.upper[cols])
            stalled = float(np.abs(q_new - q[cols]).max()) < 1e-10  # least-squares optimum or limit
            q[cols] = q_new
            if stalled:
                break
        return best


# --------------------------------------------------------------------------- replay
@dataclass
class ReplayResult:
    """Per-frame errors of one trajectory replay."""

    name: str
    task: str
    position_mm: dict[str, np.ndarray]  # {"torso"|"arm_left"|"arm_right": (T,)}
    rotation_deg: dict[str, np.ndarray]  # {... and "head": (T,)}
    ik_failures: dict[str, int]
    joints: np.ndarray  # (T, nq) solved configurations
    failed_frames: dict[str, list[int]] = field(default_factory=dict)
    # frames whose residual stayed above 10x the solver tolerance: within the failure threshold
    # (so not failures) but not converged either, reported apart
    not_converged: dict[str, int] = field(default_factory=dict)

    @property
    def num_frames(self) -> int:
        return len(self.joints)

    @property
    def failure_frames(self) -> list[int]:
        """Distinct frames at which any component failed."""
        return sorted({t for frames in self.failed_frames.values() for t in frames})

    @property
    def completed(self) -> bool:
        return sum(self.ik_failures.values()) == 0


def _head_rotation(yaw_pitch: np.ndarray) -> np.ndarray:
    """Head orientation of the S1-like chain: yaw about z, then pitch about the yawed y axis."""
    return geo.rot_z(yaw_pitch[..., 0]) @ geo.rot_y(yaw_pitch[..., 1])


def replay(
    targets: Targets, robot: S1Like | None = None, settings: IKSettings | None = None
) -> ReplayResult:
    """Track one trajectory's targets frame by frame (warm-started IK)."""
    robot = robot or S1Like()
    settings = settings or IKSettings()
    rng = np.random.default_rng(settings.seed)
    T = len(targets)
    for c in POSE_TARGETS:
        if targets.poses[c].shape != (T, 4, 4):
            raise ValueError(f"{targets.name}: target {c!r} has shape {targets.poses[c].shape}")
    q = robot.neutral()
    pos = {c: np.zeros(T) for c in POSE_TARGETS}
    rot = {c: np.zeros(T) for c in REPORT_COMPONENTS}
    failures = {c: 0 for c in POSE_TARGETS}
    failed_frames: dict[str, list[int]] = {c: [] for c in POSE_TARGETS}
    not_converged = {c: 0 for c in POSE_TARGETS}
    joints = np.zeros((T, robot.model.nq))
    was_converged = {c: True for c in POSE_TARGETS}
    for t in range(T):
        for c in POSE_TARGETS:
            target = targets.poses[c][t]
            iters = settings.first_frame_iterations if t == 0 else settings.max_iterations
            q_c, e_p, e_r = robot.solve(q, c, target, settings, iters)
            # No warm start on the first frame, and a frame the warm start cannot reach: random
            # restarts of this component's joints; among converged solutions keep the one
            # farthest from the joint limits (it tracks the rest of the trajectory best).
            # A target that stays unreachable (e.g. a 6-D torso pose for 4 joints) retries only
            # every `restart_every` frames, which keeps long unreachable stretches cheap.
            converged = _ok(e_p, e_r, c, settings, strict=True)
            if t == 0 or (not converged and (was_converged[c] or t % settings.restart_every == 0)):
                iters_restart = (
                    settings.first_frame_iterations if t == 0 else 2 * settings.max_iterations
                )
                q_c, e_p, e_r = _restart(
                    robot, q, (q_c, e_p, e_r), c, target, settings, rng, iters_restart
                )
                converged = _ok(e_p, e_r, c, settings, strict=True)
            was_converged[c] = converged
            q = q_c
            pos[c][t] = 1000.0 * e_p
            rot[c][t] = np.degrees(e_r)
            if not _ok(e_p, e_r, c, settings):
                failures[c] += 1
                failed_frames[c].append(t)
            elif not converged:
                not_converged[c] += 1
        # The head is commanded in joint space: clipping to the limits is its only error.
        head_cols = robot.joint_idx["head"]
        q[head_cols] = np.clip(targets.head[t], robot.lower[head_cols], robot.upper[head_cols])
        rot["head"][t] = np.degrees(
            geo.rotation_angle(_head_rotation(q[head_cols]).T @ _head_rotation(targets.head[t]))
        )
        joints[t] = q
    return ReplayResult(
        targets.name, targets.task, pos, rot, failures, joints, failed_frames, not_converged
    )


def _restart(
    robot: S1Like,
    q: np.ndarray,
    first: tuple,
    c: str,
    target: np.ndarray,
    settings: IKSettings,
    rng: np.random.Generator,
    iterations: int,
) -> tuple:
    """Best of the given solution and `settings.restarts` random starts of component c's joints;
    among the (near-)best residuals the solution farthest from the joint limits."""
    cols = robot.joint_idx[c]
    candidates = [first]
    for _ in range(settings.restarts):
        q_try = q.copy()
        q_try[cols] = robot.random_configuration(rng, 0.05)[cols]
        candidates.append(robot.solve(q_try, c, target, settings, iterations))
    best = min(x[1] + x[2] for x in candidates)
    slack = settings.tolerance_position_m + settings.tolerance_rotation_rad
    near_best = [x for x in candidates if x[1] + x[2] <= best + slack]
    return max(near_best, key=lambda x: robot.limit_margin(x[0], c))


def _ok(e_p: float, e_r: float, c: str, s: IKSettings, strict: bool = False) -> bool:
    if strict:
        return e_p < 10 * s.tolerance_position_m and e_r < 10 * s.tolerance_rotation_rad
    return e_p <= s.fail_position_m[c] and np.degrees(e_r) <= s.fail_rotation_deg[c]


# --------------------------------------------------------------------------- report
def summarize(results: Sequence[ReplayResult]) -> dict:
    """Mean position (mm) / rotation (deg) error per component over all frames of all episodes,
    IK failures and not-converged frames per component, distinct failing frames and their rate
    over all frames, completed episodes."""
    out: dict = {"episodes": len(results), "completed": sum(r.completed for r in results)}
    frames = sum(r.num_frames for r in results)
    failing = sum(len(r.failure_frames) for r in results)
    out.update(
        frames=frames,
        ik_failure_frames=failing,
        ik_failure_rate=failing / frames if frames else 0.0,
    )
    for c in REPORT_COMPONENTS:
        if c in POSE_TARGETS:
            p = np.concatenate([r.position_mm[c] for r in results])
            out[f"{c}.position_mm"] = float(p.mean())
            out[f"{c}.position_mm_max"] = float(p.max())
            out[f"{c}.ik_failures"] = int(sum(r.ik_failures[c] for r in results))
            out[f"{c}.not_converged"] = int(sum(r.not_converged.get(c, 0) for r in results))
        rr = np.concatenate([r.rotation_deg[c] for r in results])
        out[f"{c}.rotation_deg"] = float(rr.mean())
        out[f"{c}.rotation_deg_max"] = float(rr.max())
    out["ik_failures"] = int(sum(sum(r.ik_failures.values()) for r in results))
    return out


def episode_report(result: ReplayResult) -> dict:
    """One episode: completed, IK failures with the frames they occur at, mean/max errors."""
    return {
        "name": result.name,
        "task": result.task,
        "completed": result.completed,
        "failed_frames": {c: list(v) for c, v in result.failed_frames.items() if v},
        **summarize([result]),
    }


_ROWS = [
    ("Torso", "Position", "torso.position_mm"),
    ("", "Rotation", "torso.rotation_deg"),
    ("Left Arm", "Position", "arm_left.position_mm"),
    ("", "Rotation", "arm_left.rotation_deg"),
    ("Right Arm", "Position", "arm_right.position_mm"),
    ("", "Rotation", "arm_right.rotation_deg"),
    ("Head", "Rotation", "head.rotation_deg"),
]


def format_table(by_task: dict[str, Sequence[ReplayResult]]) -> str:
    """Markdown table like the paper's replay table: one column per task plus the average."""
    tasks = list(by_task)
    summaries = {t: summarize(by_task[t]) for t in tasks}
    everything = summarize([r for t in tasks for r in by_task[t]])
    head = "| Component | Metric | " + " | ".join(tasks) + " | Average |"
    lines = [head, "|---|---|" + "---|" * (len(tasks) + 1)]
    for comp, metric, key in _ROWS:
        vals = [f"{summaries[t][key]:.2f}" for t in tasks]
        avg = np.mean([summaries[t][key] for t in tasks])
        lines.append(f"| {comp} | {metric} | " + " | ".join(vals) + f" | {avg:.2f} |")
    fails = [
        f"{summaries[t]['ik_failure_frames']} ({100 * summaries[t]['ik_failure_rate']:.1f}%)"
        for t in tasks
    ]
    lines.append(
        "| IK failure frames (rate) | | "
        + " | ".join(fails)
        + f" | {everything['ik_failure_frames']} ({100 * everything['ik_failure_rate']:.1f}%) |"
    )
    nc = [str(sum(summaries[t][f"{c}.not_converged"] for c in POSE_TARGETS)) for t in tasks]
    lines.append(
        "| IK not converged (component-frames) | | "
        + " | ".join(nc)
        + f" | {sum(everything[f'{c}.not_converged'] for c in POSE_TARGETS)} |"
    )
    done = [f"{summaries[t]['completed']}/{summaries[t]['episodes']}" for t in tasks]
    lines.append(
        "| Completed | | "
        + " | ".join(done)
        + f" | {everything['completed']}/{everything['episodes']} |"
    )
    return "\n".join(lines)
