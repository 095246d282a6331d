"""The human alignment as a list of stages composed over a raw capture.

A stage is a callable `stage(capture, episode) -> episode` with a `name`; the first stage
(embodiment) makes the `Episode` from the raw capture, the next ones refine it:

  embodiment      root frame, chassis, torso/arm poses, head [yaw, pitch] (alignment.embodiment)
  hands           wrist-local key points -> XHand joints (alignment.hands, dex-retargeting)
  temporal        resampling to N_r on task progress (alignment.temporal)
  action_semantic which action semantics the writer builds (alignment.action_semantic)

`STAGE_LISTS` names the lists the converter's `stage=` option picks: `aligned` is the whole
pipeline, `retargeted_absolute` the same without resampling and with absolute actions. A custom
list (`stages=[embodiment, hands, action_semantic]`) is built the same way.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from dexroam_train.core.action_space import ActionSpace
from dexroam_train.data_adapters.alignment.embodiment import EmbodimentConfig, align_body
from dexroam_train.data_adapters.alignment.temporal import (
    TargetLength,
    TemporalConfig,
    resample_by_progress,
)
from dexroam_train.data_adapters.episode import Episode
from dexroam_train.data_adapters.reader import EpisodeReadError

STAGE_LISTS = {
    "aligned": ("embodiment", "hands", "temporal", "action_semantic"),
    "retargeted_absolute": ("embodiment", "hands", "action_semantic"),
}
"""The stage lists `stage=` names."""


class Capture(Protocol):
    """What the stages read from a raw capture (see human_capture.RawCapture)."""

    file: str

    def __len__(self) -> int: ...

    def joint(self, name: str) -> np.ndarray: ...

    def head_poses(self) -> np.ndarray: ...

    def hand_matrices(self, side: str) -> np.ndarray: ...

    def new_episode(self, **trajectories: np.ndarray) -> Episode: ...


class Stage(Protocol):
    name: str

    def __call__(self, capture: Any, episode: Episode | None) -> Episode: ...


def _alignment(episode: Episode) -> dict[str, Any]:
    return episode.metadata.setdefault("alignment", {})


class EmbodimentStage:
    """Raw capture -> Episode with the body trajectories (hands zero until the hands stage)."""

    name = "embodiment"

    def __init__(self, config: EmbodimentConfig):
        self.config = config

    def __call__(self, capture: Any, episode: Episode | None) -> Episode:
        cfg = self.config
        joints = {j: capture.joint(j) for j in cfg.required_joints}
        body = align_body(joints, capture.head_poses(), cfg)
        T = len(capture)
        episode = capture.new_episode(
            arm_left=body.arm_left,
            arm_right=body.arm_right,
            torso=body.torso,
            head=body.head,
            base_pose=body.base_pose,
            hand_left=np.zeros((T, 12)),
            hand_right=np.zeros((T, 12)),
        )
        _alignment(episode)["embodiment"] = {
            "config": cfg.to_dict(),
            "head_clipped_frames": body.head_clipped,
            "forward_fallback_frames": body.root.fallbacks,
        }
        return episode


class HandsStage:
    """Both hands: wrist-local key points in the XHand hand-link frame, then dex-retargeting.
    Each retargeter is reset at the start of every episode (limit midpoints), so an episode's
    result does not depend on which episodes were converted before it."""

    name = "hands"

    def __init__(
        self,
        hands: dict[str, Any],
        factory: Callable[[dict[str, Any]], dict[str, Any]] | None = None,
        config_name: str = "custom",
    ):
        self.hands, self.config_name = dict(hands), config_name
        self._factory = factory
        self._retargeters: dict[str, Any] | None = None

    def retargeters(self) -> dict[str, Any]:
        if self._retargeters is None:  # building loads the URDF and the optimizers (seconds)
            factory = self._factory
            if factory is None:
                from dexroam_train.data_adapters.alignment.hands import build_hand_retargeters

                factory = build_hand_retargeters
            self._retargeters = factory(self.hands)
        return self._retargeters

    def __call__(self, capture: Any, episode: Episode | None) -> Episode:
        from dexroam_train.data_adapters.alignment.hands import wrist_local_keypoints

        assert episode is not None, "the hands stage needs the embodiment stage before it"
        T = len(episode)
        for side, retargeter in self.retargeters().items():
            keypoints = wrist_local_keypoints(capture.hand_matrices(side), side)
            retargeter.reset()
            q = np.asarray(retargeter.retarget_sequence(keypoints), dtype=np.float64)
            field_name = f"hand_{side}"
            if q.shape != (T, 12) or not np.isfinite(q).all():
                raise EpisodeReadError(
                    capture.file,
                    f"hand retargeting gave shape {q.shape} (finite values expected)",
                    f"body/{side}_hand_matrices_f32",
                )
            setattr(episode, field_name, q)
        _alignment(episode)["hands"] = {
            "config": self.config_name,
            "settings": self.hands,
            "reset_per_episode": True,
        }
        return episode


class TemporalStage:
    """Resample the absolute trajectories to N_r frames evenly in task progress."""

    name = "temporal"

    def __init__(self, config: TemporalConfig):
        self.config = config
        self.target = TargetLength(config)

    def __call__(self, capture: Any, episode: Episode | None) -> Episode:
        assert episode is not None, "the temporal stage needs an episode"
        n_r = self.target(episode.task, len(episode))
        try:
            out = resample_by_progress(episode, n_r, fps=self.target.fps)
        except ValueError as exc:
            raise EpisodeReadError(capture.file, str(exc), "temporal") from exc
        done = out.metadata["alignment"]["temporal"]
        done["mode"] = self.config.mode
        done.update({k: v for k, v in vars(self.config).items() if k not in done})
        return out


class ActionSemanticStage:
    """Fixes the action semantics the writer builds from the (resampled) absolute trajectories:
    relative arm/torso transforms T_t^-1 T_{t+1} and planar base deltas, or absolute poses."""

    name = "action_semantic"

    def __init__(self, action_mode: str = "relative"):
        self.action_mode = ActionSpace.parse(action_mode, where="action_semantic stage").mode

    def __call__(self, capture: Any, episode: Episode | None) -> Episode:
        assert episode is not None, "the action-semantic stage needs an episode"
        _alignment(episode)["action_mode"] = self.action_mode
        return episode


@dataclass
class StageTimes:
    """Seconds and frames per stage over the episodes a pipeline ran (for the benchmark)."""

    seconds: dict[str, float] = field(default_factory=dict)
    frames: dict[str, int] = field(default_factory=dict)

    def add(self, name: str, seconds: float, frames: int) -> None:
        self.seconds[name] = self.seconds.get(name, 0.0) + seconds
        self.frames[name] = self.frames.get(name, 0) + frames

    def frames_per_second(self) -> dict[str, float]:
        return {k: self.frames[k] / s if s > 0 else float("inf") for k, s in self.seconds.items()}


class AlignmentPipeline:
    """Stages run in order over one raw capture."""

    def __init__(self, stages: Sequence[Stage]):
        names = [s.name for s in stages]
        if not names or names[0] != "embodiment":
            raise ValueError(
                f"the first stage must be 'embodiment' (it makes the episode), got {names}"
            )
        self.stages = list(stages)
        self.times = StageTimes()

    @property
    def names(self) -> list[str]:
        return [s.name for s in self.stages]

    @property
    def action_mode(self) -> str:
        for s in self.stages:
            if isinstance(s, ActionSemanticStage):
                return s.action_mode
        return "relative"

    def __call__(self, capture: Any) -> Episode:
        episode = None
        for stage in self.stages:
            tic = time.perf_counter()
            episode = stage(capture, episode)
            self.times.add(stage.name, time.perf_counter() - tic, len(capture))
        assert episode is not None
        _alignment(episode)["stages"] = self.names
        return episode


def build_pipeline(
    names: Sequence[str],
    *,
    embodiment: EmbodimentConfig,
    hands: dict[str, Any] | None = None,
    hands_name: str = "custom",
    temporal: TemporalConfig | None = None,
    action_mode: str = "relative",
    hand_factory: Callable[[dict[str, Any]], dict[str, Any]] | None = None,
) -> AlignmentPipeline:
    """The stages `names` (a `STAGE_LISTS` value or a custom list) built from their configs."""
    known = ("embodiment", "hands", "temporal", "action_semantic")
    bad = [n for n in names if n not in known]
    if bad:
        raise ValueError(f"unknown alignment stage(s) {bad}; known: {list(known)}")
    builders: dict[str, Callable[[], Stage]] = {
        "embodiment": lambda: EmbodimentStage(embodiment),
        "hands": lambda: HandsStage(hands or {}, hand_factory, hands_name),
        "temporal": lambda: TemporalStage(temporal or TemporalConfig()),
        "action_semantic": lambda: ActionSemanticStage(action_mode),
    }
    return AlignmentPipeline([builders[n]() for n in names])
