"""The video codec the converter reports is the one its files are written with (LeRobot's
writer would otherwise report the HEVC of a depth encoder a DexRoam dataset never uses)."""

from __future__ import annotations

import logging

import av
import pytest

from dexroam_train.data_adapters.dexroam_hdf5 import DexRoamHDF5Reader
from dexroam_train.data_adapters.lerobot_builder import VideoSettings
from dexroam_train.data_adapters.lerobot_writer import write_lerobot_dataset


@pytest.mark.parametrize("vcodec", ["h264", "hevc"])
def test_logged_codec_is_the_codec_of_the_files(tmp_path, caplog, write_h5, raw_arrays, vcodec):
    path = write_h5(tmp_path / "in" / "ep.hdf5", raw_arrays(T=6))
    out = tmp_path / "out"
    with caplog.at_level(logging.INFO, logger="lerobot.configs.video"):
        write_lerobot_dataset(
            DexRoamHDF5Reader(),
            out,
            inputs=[path],
            task="t",
            video=VideoSettings(vcodec=vcodec),
            encode_workers=1,
            show_progress=False,
        )
    logged = {
        m.removeprefix("Using video codec: ")
        for m in caplog.messages
        if m.startswith("Using video codec: ")
    }
    written = set()
    for mp4 in out.glob("videos/**/*.mp4"):
        with av.open(str(mp4)) as container:
            written.add(container.streams.video[0].codec_context.name)
    assert written == {vcodec}
    assert logged == {vcodec}
