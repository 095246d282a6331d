"""Episodes of the simulated robot written in the DexRoam robot HDF5 format (docs/dexroam_hdf5.md),
exactly the keys, shapes and units `python -m dexroam_train.convert source=dexroam_hdf5` reads:

  /time                                            (T,)   s, one frame per control step
  /fk_poses_dict_from_state/astribot_arm_{left,right}, astribot_torso
                                                   (T, 7) flange / torso pose in the base frame,
                                                          xyz + quaternion xyzw (sign-continuous)
  /fk_poses_relative_action/{same three}           (T, 7) T_t^-1 T_{t+1} of those poses (identity
                                                          at the last frame)
  /dex_hand_dict/{left,right}/state                (T, 12) XHand joints in DEGREES, SDK order
  /joints_dict/joints_position_command             (T, 20) torso (4), left arm (7), right arm (7),
                                                          head yaw, pitch (last two): the measured
                                                          joint angles (the servos track their
                                                          commands), so that the converted head
                                                          state is what the env observes
  /mobile_dict/relative_position                   (T, 3) base (dx, dy, dtheta) from frame t to
                                                          t+1 in the base frame at t (0 at the end)
  /images_dict/stereo_{left,right}/rgb             (T, H, W, 3) uint8, stored BGR as the real
                                                          recorder stores them
Attributes: task (the language string), demonstrator_id, and the simulator's record (sim_task,
sim_seed, control_hz, physics_dt, action_mode, success, milestones as JSON).
"""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np

from dexroam_train.core import geometry as geo
from dexroam_train.core import layout

POSE_KEYS = {
    "arm_left": "astribot_arm_left",
    "arm_right": "astribot_arm_right",
    "torso": "astribot_torso",
}
STATE_GROUP = "/fk_poses_dict_from_state"
RELATIVE_GROUP = "/fk_poses_relative_action"
HAND_KEYS = {"hand_left": "/dex_hand_dict/left/state", "hand_right": "/dex_hand_dict/right/state"}
JOINTS_KEY = "/joints_dict/joints_position_command"
BASE_KEY = "/mobile_dict/relative_position"
IMAGE_KEYS = {
    layout.IMAGE_KEYS[0]: "/images_dict/stereo_left/rgb",
    layout.IMAGE_KEYS[1]: "/images_dict/stereo_right/rgb",
}


class EpisodeRecorder:
    """Collects one frame per observation of a `DexRoamSimEnv` (after reset and after every
    step) and writes the episode as one DexRoam HDF5 file."""

    def __init__(self, env):
        self.env = env
        self.frames: list[dict[str, np.ndarray]] = []

    def __len__(self) -> int:
        return len(self.frames)

    def record(self, observation: dict[str, np.ndarray]) -> None:
        env = self.env
        b, d = env.binding, env.data
        poses = {**env.ee_poses(), "torso": env.torso_pose()}
        joints = np.concatenate(
            [d.qpos[g.qpos] for g in (b.torso, b.arms["arm_left"], b.arms["arm_right"], b.head)]
        )
        self.frames.append(
            {
                "time": np.array(env.steps / env.control_hz),
                **{name: poses[name] for name in POSE_KEYS},
                **b.hand_positions(d),
                "joints": joints,
                "base": env.base_pose(),
                **{key: observation[key] for key in IMAGE_KEYS},
            }
        )

    def arrays(self) -> dict[str, np.ndarray]:
        """The episode's datasets, keyed by HDF5 path."""
        if not self.frames:
            raise ValueError("no frames recorded")
        stack = {k: np.stack([f[k] for f in self.frames]) for k in self.frames[0]}
        out: dict[str, np.ndarray] = {"/time": stack["time"].astype(np.float64)}
        for name, ds in POSE_KEYS.items():
            T = stack[name]
            pose7 = geo.matrix_to_pose7(T)
            pose7[:, 3:] = geo.continuous_quaternions(pose7[:, 3:])
            out[f"{STATE_GROUP}/{ds}"] = pose7
            relative = np.broadcast_to(np.eye(4), T.shape).copy()
            relative[:-1] = geo.consecutive_relative(T)
            out[f"{RELATIVE_GROUP}/{ds}"] = geo.matrix_to_pose7(relative)
        for hand, key in HAND_KEYS.items():
            out[key] = np.rad2deg(stack[hand])
        out[JOINTS_KEY] = stack["joints"]
        base = np.zeros_like(stack["base"])
        base[:-1] = geo.planar_delta_xyyaw(stack["base"][:-1], stack["base"][1:])
        out[BASE_KEY] = base
        for obs_key, key in IMAGE_KEYS.items():
            out[key] = np.ascontiguousarray(stack[obs_key][..., ::-1])  # RGB -> BGR
        return out

    def write(self, path: str | Path, attrs: dict[str, object]) -> Path:
        """The episode as one HDF5 file at `path` (parents created); images one gzip chunk per
        frame, as recorders write them (cheap lazy per-frame reads)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        partial = path.with_suffix(".partial")
        with h5py.File(partial, "w") as f:
            for key, value in self.arrays().items():
                if value.ndim == 4:
                    f.create_dataset(
                        key,
                        data=value,
                        chunks=(1,) + value.shape[1:],
                        compression="gzip",
                        compression_opts=4,
                    )
                else:
                    f.create_dataset(key, data=value)
            for key, value in attrs.items():
                f.attrs[key] = value if isinstance(value, (str, int, float)) else json.dumps(value)
        partial.replace(path)  # a reader never sees a half-written episode
        return path
