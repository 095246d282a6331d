"""The entry points' console filters (dexroam_train/console.py): LeRobot's TorchCodec /
FFmpeg fallback warning is dropped (the project decodes with pyav), nothing else of that logger
is, and export and serve install the filters before their work starts."""

from __future__ import annotations

import logging
import signal

import pytest

from dexroam_train import console

FALLBACK = logging.getLogger(console.TORCHCODEC_FALLBACK_LOGGER)
# LeRobot 0.7.1's two texts (lerobot/utils/import_utils.py, get_safe_default_video_backend)
LEROBOT_TEXTS = (
    "TorchCodec could not load the FFmpeg libraries.\n'torchcodec' is installed but cannot "
    "decode videos (see the error above). Falling back to 'pyav' as a default decoder.",
    "'torchcodec' is not available in your platform, falling back to 'pyav' as a default decoder",
)


@pytest.fixture
def no_filters():
    """Run without the process-wide filters (another test may have installed them), restored
    afterwards."""
    root, saved = logging.getLogger(), {}
    for logger in (root, FALLBACK):
        saved[logger] = list(logger.filters)
        for f in saved[logger]:
            logger.removeFilter(f)
    yield
    for logger, filters in saved.items():
        for f in list(logger.filters):
            logger.removeFilter(f)
        for f in filters:
            logger.addFilter(f)


def _fallback_records(caplog) -> list[str]:
    return [
        r.getMessage()
        for r in caplog.records
        if r.name == console.TORCHCODEC_FALLBACK_LOGGER and "pyav" in r.getMessage()
    ]


def test_the_torchcodec_fallback_warning_is_dropped_once_installed(no_filters, caplog) -> None:
    from lerobot.utils.import_utils import get_safe_default_video_backend

    with caplog.at_level(logging.WARNING):
        for text in LEROBOT_TEXTS:
            FALLBACK.warning(text)
        assert len(_fallback_records(caplog)) == 2  # shown without the filters
        caplog.clear()
        console.quiet_known_warnings()
        console.quiet_known_warnings()  # idempotent: one filter
        assert FALLBACK.filters.count(console._TORCHCODEC_FILTER) == 1
        for text in LEROBOT_TEXTS:
            FALLBACK.warning(text)
        get_safe_default_video_backend()  # LeRobot's own call, wherever FFmpeg is missing
        FALLBACK.warning("another message of that logger")
    assert _fallback_records(caplog) == []
    assert [r.getMessage() for r in caplog.records] == ["another message of that logger"]


@pytest.mark.parametrize("entry", ["export", "serve"])
def test_export_and_serve_install_the_filters(no_filters, tmp_path, entry) -> None:
    import importlib

    main = importlib.import_module(f"dexroam_train.{entry}").main
    argv = (
        [str(tmp_path / "missing"), str(tmp_path / "out")]
        if entry == "export"
        else [str(tmp_path / "missing")]
    )
    handlers = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        with pytest.raises(SystemExit):  # not a checkpoint / bundle: fails after the filters
            main(argv)
    finally:  # serve installs its own SIGINT / SIGTERM handlers
        for sig, handler in handlers.items():
            signal.signal(sig, handler)
    assert console._TORCHCODEC_FILTER in FALLBACK.filters
    assert console._FILTER in logging.getLogger().filters
