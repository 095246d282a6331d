"""`python -m dexroam_train.convert`: any source -> LeRobot v3.0 dataset (a Hydra app).

    python -m dexroam_train.convert source=dexroam_hdf5 input=/data/dexroam output=/data/lerobot \
        task="pick up the cup" [fps=30 resize=[480,640] action_mode=relative on_error=skip ...]

`source` picks conf/convert/source/<name>.yaml, whose `reader` (an `EpisodeReader`) is built with
hydra.utils.instantiate. `source=human_capture` reads DexRoam recorder captures (`stage=`,
`workers=`); `source=dexroam_hdf5` tags the public alignment's outputs `source=human`
(`source.reader.source_tag`).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import hydra
from hydra.utils import instantiate
from omegaconf import DictConfig, ListConfig, OmegaConf

from dexroam_train.cli import USAGE_ERROR, hydra_argv, refuse_unknown_keys, split_argv
from dexroam_train.core import layout
from dexroam_train.core.dataset_meta import DEXROAM_INFO
from dexroam_train.data_adapters.lerobot_builder import ConversionError, VideoSettings
from dexroam_train.data_adapters.lerobot_writer import ConversionSummary, write_lerobot_dataset
from dexroam_train.data_adapters.reader import EpisodeReader, EpisodeReadError


def _inputs(value) -> list[Path]:
    if isinstance(value, (list, tuple, ListConfig)):
        items = list(value)
    else:
        items = [s for s in str(value).split(",") if s.strip()]
    return [Path(str(i).strip()) for i in items]


def run(cfg: DictConfig) -> ConversionSummary:
    """Convert as configured; returns the summary (raises on bad input)."""
    missing = [k for k in ("input", "output") if OmegaConf.is_missing(cfg, k)]
    if missing:
        raise ConversionError(
            f"missing {' and '.join(f'{k}=...' for k in missing)}; usage: python -m "
            "dexroam_train.convert source=dexroam_hdf5 input=<dir or files> output=<dir> "
            'task="..." (--help lists the options)'
        )
    reader = instantiate(cfg.source.reader)
    if not isinstance(reader, EpisodeReader):
        raise ConversionError(f"source.reader {type(reader).__name__} is not an EpisodeReader")
    video = VideoSettings(**OmegaConf.to_container(cfg.video, resolve=True))
    resize = cfg.resize
    if resize is True:  # resize=true: the unified 640x480 views
        resize = [layout.IMAGE_HEIGHT, layout.IMAGE_WIDTH]
    elif resize is False:
        resize = None
    elif resize is not None:
        resize = [int(v) for v in resize]
    configure = getattr(reader, "configure_output", None)
    if callable(configure):  # readers that encode in worker processes need the output settings
        configure(
            int(cfg.fps), None if resize is None else tuple(resize), video, resize is not None
        )
    try:
        summary = write_lerobot_dataset(
            reader,
            cfg.output,
            inputs=_inputs(cfg.input),
            repo_id=cfg.repo_id,
            fps=int(cfg.fps),
            task=cfg.task or "",
            # a reader whose stage fixes the action semantics (e.g. human_capture's
            # stage=retargeted_absolute) says so in `action_mode`; otherwise the converter's setting
            action_mode=getattr(reader, "action_mode", None) or cfg.action_mode,
            image_size=resize,
            on_error=cfg.on_error,
            overwrite=bool(cfg.overwrite),
            video=video,
            robot_type=cfg.robot_type,
            encode_workers=int(cfg.encode_workers),
            show_progress=bool(cfg.progress),
        )
    finally:
        close = getattr(reader, "close", None)
        if callable(close):
            close()
    # files a reader passed over while discovering (pending/aborted captures) are listed too,
    # in the summary and in the dataset's meta/dexroam.json
    passed_over = [list(s) for s in getattr(reader, "skipped", []) or []]
    if passed_over:
        summary.skipped[:0] = [tuple(s) for s in passed_over]
        info_path = Path(summary.output_dir) / DEXROAM_INFO
        info = json.loads(info_path.read_text())
        info["skipped"] = passed_over + list(info.get("skipped") or [])
        info_path.write_text(json.dumps(info, indent=2))
    return summary


_task_started = False  # False while Hydra composes


@hydra.main(config_path="pkg://dexroam_train.conf", config_name="convert", version_base="1.3")
def _convert(cfg: DictConfig) -> None:
    global _task_started
    _task_started = True
    try:
        summary = run(cfg)
    except (ConversionError, EpisodeReadError, ValueError, FileExistsError) as exc:
        # bad input or settings: one clear line, no traceback, exit 2 (dexroam_train/cli.py)
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(USAGE_ERROR)
    print(summary)


def main() -> None:
    """The command line (Hydra's flags anywhere; an unknown key refused, appended or not)."""
    from dexroam_train.console import quiet_known_warnings

    quiet_known_warnings()
    flags, overrides = split_argv(hydra_argv(sys.argv[1:]))
    refuse_unknown_keys("convert", overrides, "dexroam_train.convert")
    sys.argv = [sys.argv[0], *flags, *overrides]
    try:
        _convert()
    except SystemExit as exc:
        # Hydra exits 1 on a bad override before the task starts: a settings error (2); once the
        # conversion runs, 1 is a failure while running
        if exc.code == 1 and not _task_started:
            raise SystemExit(USAGE_ERROR) from None
        raise


if __name__ == "__main__":
    main()
