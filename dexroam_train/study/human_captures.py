"""The simulated human's demonstrations as DexRoam recorder captures.

`sim.human` plays a task with a human body (its own proportions, a five-finger hand, walking, a
head camera at eye height) in MuJoCo; this module writes each successful episode as the DexRoam
recorder writes a real one (`data_adapters.synthetic.recorder.write_recorder_capture`): Quest 3
head, body and hand joint matrices in the recorder's stored axes with tracking noise, and the
ZED side-by-side JPEGs rendered from the human's head. What the human's body did is written
beside each capture as ground truth (`episodeNNNN.gt.npz`, ignored by the converter). They are
converted by `python -m dexroam_train.convert source=human_capture`, through embodiment
alignment, hand retargeting and temporal alignment, as real captures are. Like real human data,
an episode is kept when it succeeds in the human's own scene; it is never tried on the robot.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from dexroam_train.core import geometry as geo

SUMMARY_FILE = "human_summary.json"
TASK_MAP_FILE = "tasks.yaml"


def root_frames(pelvis: np.ndarray) -> np.ndarray:
    """(T, 4, 4) the paper's human root frame F_H in the world: the pelvis dropped to the floor,
    heading = the pelvis's forward axis on the floor (x forward, y left, z up)."""
    return geo.planar_to_matrix(geo.matrix_to_planar(pelvis))


def episode_motion(episode: Any) -> Any:
    """A `sim.human.HumanEpisode` as the `TaskMotion` ground truth the recorder writer takes: the
    wrists are the robot-flange-equivalent poses (where the robot's flange must be to put its hand
    where the human's is), so alignment recovers them in the root frame."""
    from dexroam_train.data_adapters.synthetic.motion import PHASES, TaskMotion

    root = root_frames(episode.pelvis)
    base_pose = geo.matrix_to_planar(root)
    base_pose[:, 2] = geo.unwrap_yaw(base_pose[:, 2])
    T = len(episode.timestamps)
    return TaskMotion(
        task=episode.task,
        fps=float(episode.fps),
        timestamps=np.asarray(episode.timestamps, dtype=np.float64),
        base_pose=base_pose,
        root=root,
        pelvis=episode.pelvis,
        chest=episode.chest,
        head=episode.head,
        wrist_left=episode.flange["left"],
        wrist_right=episode.flange["right"],
        grasp_left=np.zeros(T),  # the hands are the simulated hands' tracks (below)
        grasp_right=np.zeros(T),
        head_yaw_pitch=episode.head_yaw_pitch,
        phase=np.full(T, PHASES.index("idle")),
        metadata={
            "source": "dexroam_train.sim.human",
            "sim_task": episode.task,
            "sim_seed": int(episode.seed),
            "gap": dataclasses.asdict(episode.gap),
            "success": bool(episode.success),
            "milestones": {k: bool(v) for k, v in episode.milestones.items()},
        },
    )


def side_by_side(episode: Any) -> np.ndarray:
    """(T, H, 2W, 3) RGB ZED side-by-side frames: left view | right view."""
    return np.concatenate([episode.images_left, episode.images_right], axis=2)


def write_human_capture(
    path: str | Path, episode: Any, tracking_noise: bool = True, rng: Any = None
) -> Path:
    """One episode as a recorder capture at `path` (and its ground truth beside it)."""
    from dexroam_train.data_adapters.synthetic.performer import DemonstratorParams
    from dexroam_train.data_adapters.synthetic.recorder import write_recorder_capture

    params = DemonstratorParams()  # the Quest's tracking noise (2 mm, 0.01 rad), no dropouts
    if not tracking_noise:
        params = dataclasses.replace(params, position_noise=0.0, rotation_noise=0.0)
    hands = {
        side: (episode.hand_link[side], episode.hand_keypoints[side]) for side in ("left", "right")
    }
    return write_recorder_capture(
        path,
        episode_motion(episode),
        params,
        rng if rng is not None else np.random.default_rng([int(episode.seed), 0x9E2]),
        hands=hands,
        frames=side_by_side(episode),
    )


def record_human_captures(
    out_dir: str | Path,
    task: str = "box_lift",
    episodes: int = 20,
    seed: int = 5000,
    gap: Any = None,
    image_size: tuple[int, int] = (96, 128),
    fps: float = 30.0,
    max_attempts: int | None = None,
    tracking_noise: bool = True,
    demonstrator_id: str = "sim_human",
    scene_spread: float = 1.0,
    on_attempt: Callable[[dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """Play consecutive seeds from `seed` until `episodes` successful ones are written to
    `out_dir` as episode0001.h5, ... (at most `max_attempts`, default twice as many); failures
    are reported and not kept. Writes `tasks.yaml` (each file's task and demonstrator, which the
    recorder does not store) and `human_summary.json`; returns the summary."""
    import yaml

    from dexroam_train.sim.human import HumanDemonstrator, HumanGap
    from dexroam_train.sim.tasks import TASKS

    gap = gap if gap is not None else HumanGap()
    gap.check()
    if not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be a positive integer, got {episodes!r}")
    max_attempts = max_attempts or 2 * episodes
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    language = TASKS[task]().language
    started = time.perf_counter()
    human = HumanDemonstrator(
        task=task, gap=gap, image_size=image_size, fps=fps, scene_spread=scene_spread
    )
    attempts, written, mapping, frames = [], [], {}, 0
    for s in range(seed, seed + max_attempts):
        if len(written) == episodes:
            break
        t0 = time.perf_counter()
        ep = human.run(seed=s)
        row = {
            "seed": s,
            "success": bool(ep.success),
            "frames": len(ep.timestamps),
            "milestones": {k: bool(v) for k, v in ep.milestones.items()},
            "seconds": time.perf_counter() - t0,
            "path": None,
        }
        if ep.success:
            path = write_human_capture(
                out / f"episode{len(written) + 1:04d}.h5", ep, tracking_noise
            )
            row["path"] = path.name
            written.append(path)
            frames += len(ep.timestamps)
            mapping[path.name] = {"task": language, "demonstrator": demonstrator_id}
        attempts.append(row)
        if on_attempt is not None:
            on_attempt(row)
    (out / TASK_MAP_FILE).write_text(
        "# capture file -> task and demonstrator (the recorder stores neither)\n"
        + yaml.safe_dump(mapping, sort_keys=True)
    )
    summary = {
        "task": task,
        "language": language,
        "out_dir": str(out),
        "written": len(written),
        "attempts": len(attempts),
        "success_rate": sum(a["success"] for a in attempts) / max(len(attempts), 1),
        "failed_seeds": [a["seed"] for a in attempts if not a["success"]],
        "frames": frames,
        "fps": fps,
        "image_size": list(image_size),
        "gap": dataclasses.asdict(gap),
        "tracking_noise": tracking_noise,
        "scene_spread": human.task.scene_spread,
        "seconds": time.perf_counter() - started,
        "episodes": attempts,
    }
    (out / SUMMARY_FILE).write_text(json.dumps(summary, indent=2))
    if len(written) < episodes:
        raise RuntimeError(
            f"{out}: only {len(written)} of {episodes} human episodes succeeded in "
            f"{len(attempts)} attempts (failed seeds {summary['failed_seeds']}); see {SUMMARY_FILE}"
        )
    return summary
