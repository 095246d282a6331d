"""Console hygiene for the command-line entry points (train = `python -m dexroam_train`, convert,
evaluate, export, serve, the demo).

A few third-party messages show up on every CPU run and say nothing actionable to a user of this
command, so the entry points (never the library code) filter exactly these:
- torchvision's "video decoding and encoding capabilities of torchvision are deprecated"
  UserWarning, raised once LeRobot's video utilities import `torchvision.io` (we decode with
  pyav through LeRobot; nothing here uses torchvision's video API);
- LeRobot's root-logger warning "No accelerated backend detected. Using default cpu, this will
  be slow." from `lerobot.utils.utils.auto_select_torch_device` (a CPU run is chosen on purpose
  with `device=cpu` or by having no GPU; the summary line says where the run went);
- LeRobot's root-logger INFO "Using video codec: ..." printed each time a dataset is opened
  (it concerns encoding; training only decodes);
- LeRobot's "TorchCodec could not load the FFmpeg libraries ... Falling back to 'pyav' as a
  default decoder" (or "'torchcodec' is not available in your platform") warning of
  `lerobot.utils.import_utils.get_safe_default_video_backend`, logged each time a dataset object
  is made without a `video_backend` (the converter's `LeRobotDataset.create`, LeRobot's own
  config defaults), i.e. up to twice per command. It does not apply: it concerns LeRobot's
  *default* decoder, and this project decodes with pyav, named explicitly wherever it reads
  video (the training config's `data.video_backend: pyav`, the readers and evaluation); a
  command that writes never decodes at all. A user who sets `video_backend=torchcodec` on a
  machine without FFmpeg gets LeRobot's decoding error, which is not filtered.
Everything else (our own warnings, other libraries' warnings and log records) is untouched.
"""

from __future__ import annotations

import logging
import warnings

TORCHVISION_VIDEO_DEPRECATION = (
    r"The video decoding and encoding capabilities of torchvision are deprecated"
)
DROPPED_ROOT_RECORDS = (  # (level, message prefix) of LeRobot's root-logger records
    (logging.WARNING, "No accelerated backend detected"),
    (logging.INFO, "Using video codec: "),
)


# (logger, message fragment) of LeRobot's default-decoder fallback warnings (see above)
TORCHCODEC_FALLBACK_LOGGER = "lerobot.utils.import_utils"
TORCHCODEC_FALLBACK_MESSAGES = (
    "'torchcodec' is installed but cannot decode videos",
    "'torchcodec' is not available in your platform",
)


class _DropTorchcodecFallback(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        msg = str(record.msg)
        return not any(fragment in msg for fragment in TORCHCODEC_FALLBACK_MESSAGES)


class _DropKnownLeRobotRecords(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        msg = str(record.msg)
        return not any(
            record.levelno == lvl and msg.startswith(prefix) for lvl, prefix in DROPPED_ROOT_RECORDS
        )


_FILTER = _DropKnownLeRobotRecords()
_TORCHCODEC_FILTER = _DropTorchcodecFallback()


def quiet_known_warnings() -> None:
    """Install the filters (idempotent). Call from an entry point's main()."""
    warnings.filterwarnings("ignore", message=TORCHVISION_VIDEO_DEPRECATION, category=UserWarning)
    root = logging.getLogger()  # LeRobot logs these through the root logger (logging.warning)
    if _FILTER not in root.filters:
        root.addFilter(_FILTER)
    # a named logger: its records reach the root's handlers but never the root's filters
    fallback = logging.getLogger(TORCHCODEC_FALLBACK_LOGGER)
    if _TORCHCODEC_FILTER not in fallback.filters:
        fallback.addFilter(_TORCHCODEC_FILTER)
