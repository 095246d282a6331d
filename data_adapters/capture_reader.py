"""What every reader of human capture files shares: the alignment stages, the task map, finding
the files (with the ones passed over and why), and parallel episodes (`pool.ReadAhead`).

A capture reader for a new recording format subclasses `CaptureReader`: it sets `suffixes` (and
`worker_preload`, `what`), implements `read_capture(path)` returning a raw capture with lazy
frames (`alignment.pipeline.Capture`: joints, head poses, hand matrices, `new_episode`) and may
override `skip_reason(path)`; everything else (stage lists, temporal options, task and
demonstrator, `discover`, `read`, workers) comes from here. `human_capture.HumanCaptureReader`
is the DexRoam recorder's.
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from dexroam_train.core.action_space import ActionSpace
from dexroam_train.data_adapters.alignment.embodiment import EmbodimentConfig
from dexroam_train.data_adapters.alignment.pipeline import STAGE_LISTS, build_pipeline
from dexroam_train.data_adapters.alignment.temporal import TemporalConfig
from dexroam_train.data_adapters.episode import Episode
from dexroam_train.data_adapters.pool import ReadAhead, ReadsAhead
from dexroam_train.data_adapters.reader import EpisodeReadError, discover_files
from dexroam_train.data_adapters.task_map import TaskMap

logger = logging.getLogger(__name__)


def load_hands_config(hands: str | dict | None) -> dict[str, Any]:
    """conf/hands/<name>.yaml (packaged), a YAML path, or a mapping -> the retargeter config."""
    if hands is None or isinstance(hands, dict):
        return dict(hands or {})
    from importlib.resources import files

    import yaml

    path = Path(hands)
    if not path.suffix:
        path = Path(str(files("dexroam_train.conf"))) / "hands" / f"{hands}.yaml"
    if not path.is_file():
        raise FileNotFoundError(f"hands config {hands!r} not found ({path})")
    return dict(yaml.safe_load(path.read_text()) or {})


# --------------------------------------------------------------------------- stages
class CaptureAlignment:
    """The alignment stages a capture goes through, from the reader's settings.

    stage: `aligned` | `retargeted_absolute` (`STAGE_LISTS`), or `stages`: a custom list.
    action_mode: relative | absolute (retargeted_absolute is absolute by definition).
    embodiment: conf/embodiment/<name>.yaml, a path, or a mapping of overrides.
    hands: conf/hands/<name>.yaml or a mapping (the dex-retargeting settings).
    temporal: `TemporalConfig` keys; without an N_r option (or with enabled=false) the temporal
        stage is dropped and the episode metadata says why.
    """

    def __init__(
        self,
        stage: str = "aligned",
        stages: list[str] | None = None,
        action_mode: str | None = None,
        embodiment: str | dict | EmbodimentConfig = "s1",
        hands: str | dict | None = "xhand",
        temporal: dict | TemporalConfig | None = None,
        hand_factory: Any = None,
    ):
        if stages is None:
            if stage not in STAGE_LISTS:
                raise ValueError(f"stage must be one of {sorted(STAGE_LISTS)}, got {stage!r}")
            stages = list(STAGE_LISTS[stage])
        # the retargeted-absolute stage has absolute actions by definition
        self.action_mode = ActionSpace.parse(
            "absolute" if stage == "retargeted_absolute" else (action_mode or "relative"),
            where="human_capture reader action_mode",
        ).mode
        self.stage = stage
        self.embodiment = EmbodimentConfig.resolve(embodiment)
        self.temporal = (
            temporal
            if isinstance(temporal, TemporalConfig)
            else TemporalConfig.from_dict(dict(temporal) if temporal is not None else None)
        )
        stages, self.temporal_note = self._temporal_stage(stages)
        self.hands_name = hands if isinstance(hands, str) else "custom"
        self.pipeline = build_pipeline(
            stages,
            embodiment=self.embodiment,
            hands=load_hands_config(hands),
            hands_name=self.hands_name,
            temporal=self.temporal,
            action_mode=self.action_mode,
            hand_factory=hand_factory,
        )

    def _temporal_stage(self, stages: list[str]) -> tuple[list[str], str | None]:
        """The stage list without `temporal` when it has nothing to do, and why."""
        if "temporal" not in stages:
            return stages, None
        without = [s for s in stages if s != "temporal"]
        if not self.temporal.enabled:
            return (
                without,
                "disabled (source.reader.temporal.enabled=false)",
            )  # the paper's ablation
        if self.temporal.mode is None:
            # as the public alignment without --robot-dir/--target-length/--speed-factor
            logger.warning(
                "human_capture: no temporal N_r option (source.reader.temporal.robot_dir, "
                "robot_dataset, target_length, speed_factor or length_ratio): episodes are not "
                "resampled"
            )
            return without, "not resampled: no N_r option given"
        return stages, None

    def __call__(self, capture: Any) -> Episode:
        """The aligned, validated episode of a raw capture."""
        episode = self.pipeline(capture)
        episode.metadata["alignment"]["stage"] = self.stage
        if self.temporal_note is not None:
            episode.metadata["alignment"]["temporal"] = {
                "enabled": False,
                "note": self.temporal_note,
            }
        try:
            episode.validate()
        except ValueError as exc:
            raise EpisodeReadError(capture.file, str(exc)) from exc
        return episode


# --------------------------------------------------------------------------- files
def discover_captures(
    inputs: list[Path],
    suffixes: tuple[str, ...],
    skip_reason: Any,
    what: str,
    skipped: list[tuple[str, str]],
) -> list[Path]:
    """Capture files among `inputs` (folders searched recursively); the files found in folders
    that are passed over are appended to `skipped` with `skip_reason(path)` (also when nothing
    is left and this raises); a file named explicitly is always read. Raises when an input does
    not exist or no capture is found."""
    explicit = {Path(p).resolve() for p in inputs if Path(p).is_file()}
    for p in inputs:
        if not Path(p).expanduser().exists():
            raise EpisodeReadError(p, "input does not exist")
    try:
        candidates = discover_files(inputs, suffixes)
    except EpisodeReadError:  # nothing with a capture suffix: reported below
        candidates = []
    found = []
    for p in candidates:
        reason = None if p.resolve() in explicit else skip_reason(p)
        if reason:
            skipped.append((str(p), reason))
        else:
            found.append(p)
    if not found:
        detail = "; ".join(f"{p}: {r}" for p, r in skipped)
        names = ", ".join(str(i) for i in inputs) or "<no input>"
        raise EpisodeReadError(
            names,
            f"no {what} files ({'/'.join(suffixes)}) found"
            + (f" (skipped: {detail})" if detail else ""),
        )
    return found


# --------------------------------------------------------------------------- the base reader
class CaptureReader(ReadsAhead):
    """`EpisodeReader` base for human capture files (see module docstring).

    settings: the subclass's own constructor arguments (a worker process builds its copy of the
        reader from them).
    task / default_task / task_map / demonstrator_id: see data_adapters.task_map (a reader `task`
        overrides everything; the mapping file names files or folders; `default_task` is the
        converter's task=...).
    stage, stages, action_mode, embodiment, hands, temporal, hand_factory: `CaptureAlignment`.
    workers: > 1 reads, aligns and encodes that many episodes in parallel processes (the
        converter sets the output settings through `configure_output`); start_method: how they
        start (data_adapters.pool).
    """

    source = "human"
    suffixes: tuple[str, ...] = ()
    what = "capture"  # in messages: "no <what> files (.h5/.hdf5) found"
    worker_preload: Sequence[str] = ()

    def __init__(
        self,
        settings: dict[str, Any],
        *,
        task: str | None = None,
        default_task: str | None = None,
        task_map: str | None = None,
        demonstrator_id: str | None = None,
        stage: str = "aligned",
        stages: list[str] | None = None,
        action_mode: str | None = None,
        embodiment: str | dict | EmbodimentConfig = "s1",
        hands: str | dict | None = "xhand",
        temporal: dict | TemporalConfig | None = None,
        hand_factory: Any = None,
        workers: int = 1,
        start_method: str = "forkserver",
    ):
        self.alignment = CaptureAlignment(
            stage, stages, action_mode, embodiment, hands, temporal, hand_factory
        )
        self.tasks = TaskMap(
            task=task,
            default_task=default_task,
            mapping_file=task_map,
            demonstrator_id=demonstrator_id,
        )
        if hand_factory is not None and int(workers) > 1:
            raise ValueError("workers > 1 needs the default (dex-retargeting) retargeters")
        self.ahead = ReadAhead(
            functools.partial(type(self), **settings),
            workers,
            start_method,
            self.worker_preload,
        )
        self.skipped: list[tuple[str, str]] = []

    # the alignment's settings, as the reader's
    @property
    def action_mode(self) -> str:
        return self.alignment.action_mode

    @property
    def embodiment(self) -> EmbodimentConfig:
        return self.alignment.embodiment

    @property
    def pipeline(self) -> Any:
        return self.alignment.pipeline

    # -- to implement
    def read_capture(self, path: str | Path) -> Any:
        """The raw capture of one file, frames lazy (the subclass's format)."""
        raise NotImplementedError

    def skip_reason(self, path: Path) -> str | None:
        """Why a file found in a folder is not converted (None: a capture to convert)."""
        return None

    # -- protocol
    def discover(self, inputs: list[Path]) -> list[Path]:
        """Capture files among `inputs` (folders searched recursively). Files a folder holds
        that `skip_reason` names are listed in `self.skipped`; a file named explicitly is always
        read (and refused by `read_capture` if it is not a capture to convert)."""
        self.skipped = []
        found = discover_captures(inputs, self.suffixes, self.skip_reason, self.what, self.skipped)
        self.ahead.expect(found)
        return found

    def read(self, path: Path) -> list[Episode]:
        """One episode per file. With `workers > 1` the discovered files are read, aligned and
        encoded ahead in worker processes; results come back in order."""
        if self.ahead.active:
            return self.ahead.read(Path(path))
        capture = self.read_capture(path)
        try:
            return [self.align(capture)]
        except BaseException:
            capture.frames.close()
            raise

    def align(self, capture: Any) -> Episode:
        return self.alignment(capture)

    def task_entry(self, path: str | Path) -> tuple[str, str, str]:
        """(task, demonstrator_id, where the task came from) of a capture file."""
        entry = self.tasks.lookup(Path(path))
        return entry.task, entry.demonstrator_id, entry.origin
