"""Console hygiene for the command-line entry points (`python -m dexroam_train`, the demo).

A few third-party messages show up on every CPU run and say nothing actionable to a user of this
command, so the entry points (never the library code) filter exactly these:
- torchvision's "video decoding and encoding capabilities of torchvision are deprecated"
  UserWarning, raised once LeRobot's video utilities import `torchvision.io` (we decode with
  pyav through LeRobot; nothing here uses torchvision's video API);
- LeRobot's root-logger warning "No accelerated backend detected. Using default cpu, this will
  be slow." from `lerobot.utils.utils.auto_select_torch_device` (a CPU run is chosen on purpose
  with `device=cpu` or by having no GPU; the summary line says where the run went);
- LeRobot's root-logger INFO "Using video codec: ..." printed each time a dataset is opened
  (it concerns encoding; training only decodes).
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


class _DropKnownLeRobotRecords(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        msg = str(record.msg)
        return not any(
            record.levelno == lvl and msg.startswith(prefix) for lvl, prefix in DROPPED_ROOT_RECORDS
        )


_FILTER = _DropKnownLeRobotRecords()


def quiet_known_warnings() -> None:
    """Install the filters (idempotent). Call from an entry point's main()."""
    warnings.filterwarnings("ignore", message=TORCHVISION_VIDEO_DEPRECATION, category=UserWarning)
    root = logging.getLogger()  # LeRobot logs this one through the root logger (logging.warning)
    if _FILTER not in root.filters:
        root.addFilter(_FILTER)
