"""Small synthetic data for the eval tests: smooth joint trajectories of the S1-like model turned
into Episodes (so every pose target is reachable) and written with the project's LeRobot writer."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dexroam_train import layout
from dexroam_train.data_adapters.episode import Episode
from dexroam_train.eval import replay as rp

_ROBOT = None


def robot() -> rp.S1Like:
    global _ROBOT
    if _ROBOT is None:
        _ROBOT = rp.S1Like()
    return _ROBOT


def joint_trajectory(rng: np.random.Generator, T: int, margin: float = 0.15) -> np.ndarray:
    """(T, nq) smooth (minimum-jerk blend) path between two random in-limit configurations."""
    r = robot()
    qa, qb = r.random_configuration(rng, margin), r.random_configuration(rng, margin)
    tau = np.linspace(0.0, 1.0, T)[:, None]
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    return qa + (qb - qa) * s


def make_episode(
    rng: np.random.Generator,
    T: int,
    source: str,
    task: str,
    speed: float = 1.0,
    image_hw: tuple[int, int] = (48, 64),
) -> Episode:
    r = robot()
    q = joint_trajectory(rng, T)
    poses = {c: np.stack([r.fk(qt, c) for qt in q]) for c in rp.POSE_TARGETS}
    head = q[:, r.joint_idx["head"]]
    lo, hi = layout.XHAND_LIMITS[:, 0], layout.XHAND_LIMITS[:, 1]
    phase = np.linspace(0, np.pi, T)[:, None]
    hands = lo + (hi - lo) * (0.2 + 0.6 * np.sin(phase) ** 2) * rng.uniform(0.5, 1.0, 12)
    t = np.arange(T) / 30.0
    base = np.stack([speed * 0.3 * t, 0.05 * np.sin(t), 0.2 * t], axis=1)
    frames = np.full((T,) + image_hw + (3,), 100, dtype=np.uint8)
    return Episode(
        timestamps=t,
        arm_left=poses["arm_left"],
        arm_right=poses["arm_right"],
        torso=poses["torso"],
        hand_left=hands,
        hand_right=hands.copy(),
        head=head,
        images={k: frames for k in layout.IMAGE_KEYS},
        task=task,
        source=source,
        base_pose=base,
        name=f"{source}_{task}",
    )


def write_dataset(path: Path, episodes: list[Episode]) -> Path:
    from dexroam_train.data_adapters.lerobot_writer import write_lerobot_dataset

    write_lerobot_dataset(episodes, path, fps=30, show_progress=False)
    return path
