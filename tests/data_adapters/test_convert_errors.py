"""Bad input (issue 2 item 6): each error names the file, key and frame; nothing is left behind;
an existing output is untouched; on_error=skip converts the good files and lists the bad ones."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dexroam_train.data_adapters.dexroam_hdf5 import DexRoamHDF5Reader
from dexroam_train.data_adapters.lerobot_builder import ConversionError
from dexroam_train.data_adapters.lerobot_records import read_episode_metadata
from dexroam_train.data_adapters.lerobot_writer import OutputExistsError, write_lerobot_dataset
from dexroam_train.data_adapters.reader import EpisodeReadError

LEFT_IMG = "/images_dict/stereo_left/rgb"
T = 20
TASK = "open the drawer"


def _missing_key(a):
    del a["/mobile_dict/relative_position"]


def _wrong_shape(a):
    a["/dex_hand_dict/left/state"] = a["/dex_hand_dict/left/state"][:, :11]


def _wrong_image_shape(a):
    a[LEFT_IMG] = np.zeros((T, 48, 64, 4), np.uint8)


def _lengths_differ(a):
    a["/joints_dict/joints_position_command"] = a["/joints_dict/joints_position_command"][:-3]


def _nan(a):
    a["/dex_hand_dict/right/state"][7, 3] = np.nan


def _inf(a):
    a["/fk_poses_dict_from_state/astribot_torso"][11, 2] = np.inf


def _non_monotonic_time(a):
    a["/time"][9] = a["/time"][8]


def _head_in_degrees(a):
    a["/joints_dict/joints_position_command"][13, -2] = 40.0  # yaw 40 "rad": degrees, not radians


# (corruption, key the message must name, frame the message must name or None)
CASES = {
    "head_in_degrees": (_head_in_degrees, "/joints_dict/joints_position_command", 13),
    "missing_key": (_missing_key, "/mobile_dict/relative_position", None),
    "wrong_shape": (_wrong_shape, "/dex_hand_dict/left/state", None),
    "wrong_image_shape": (_wrong_image_shape, LEFT_IMG, None),
    "lengths_differ": (_lengths_differ, "/joints_dict/joints_position_command", None),
    "nan": (_nan, "/dex_hand_dict/right/state", 7),
    "inf": (_inf, "/fk_poses_dict_from_state/astribot_torso", 11),
    "non_monotonic_time": (_non_monotonic_time, "/time", 9),
}
MESSAGE = {
    "head_in_degrees": "degrees where radians are expected",
    "missing_key": "missing key",
    "wrong_shape": "wrong shape",
    "wrong_image_shape": "wrong shape",
    "lengths_differ": "lengths differ",
    "nan": "NaN or inf",
    "inf": "NaN or inf",
    "non_monotonic_time": "not strictly increasing",
}


@pytest.fixture
def _inputs(write_h5, raw_arrays):
    """Factory `_inputs(tmp_path, case) -> (input folder, bad file)`: a good episode (converted
    first, so the temp dataset exists when the bad one fails) and a bad one."""

    def inputs(tmp_path: Path, case: str) -> tuple[Path, Path]:
        write_h5(tmp_path / "in" / "a_good.hdf5", raw_arrays(T=T, seed=1))
        bad = tmp_path / "in" / "b_bad.hdf5"
        if case == "unreadable":
            bad.write_bytes(b"this is not an HDF5 file" * 10)
        else:
            a = raw_arrays(T=T, seed=2)
            CASES[case][0](a)
            write_h5(bad, a)
        return tmp_path / "in", bad

    return inputs


def _existing_output(tmp_path: Path) -> tuple[Path, dict]:
    out = tmp_path / "dataset"
    out.mkdir()
    (out / "keep.txt").write_text("precious")
    return out, {p.name: p.read_bytes() for p in out.iterdir()}


@pytest.mark.parametrize("case", [*CASES, "unreadable"])
def test_bad_input_names_file_key_frame_and_leaves_nothing(tmp_path, case, _inputs, leftovers):
    inputs, bad = _inputs(tmp_path, case)
    out, before = _existing_output(tmp_path)
    with pytest.raises(EpisodeReadError) as info:
        # overwrite=true: the existing dataset would be replaced only by a complete conversion
        write_lerobot_dataset(
            DexRoamHDF5Reader(),
            out,
            inputs=[inputs],
            task=TASK,
            overwrite=True,
            show_progress=False,
        )
    msg = str(info.value)
    assert str(bad) in msg
    if case == "unreadable":
        assert "unreadable file" in msg
    else:
        _, key, frame = CASES[case]
        assert repr(key) in msg and MESSAGE[case] in msg, msg
        if frame is not None:
            assert f"frame {frame}" in msg, msg
            assert info.value.frame == frame
        assert info.value.key == key
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # untouched
    assert leftovers(tmp_path) == []


def test_existing_output_is_refused_and_untouched(tmp_path, write_h5, raw_arrays, leftovers):
    write_h5(tmp_path / "in" / "a.hdf5", raw_arrays(T=T))
    out, before = _existing_output(tmp_path)
    with pytest.raises(OutputExistsError, match="already exists") as info:
        write_lerobot_dataset(
            DexRoamHDF5Reader(), out, inputs=[tmp_path / "in"], task=TASK, show_progress=False
        )
    assert str(out) in str(info.value)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert leftovers(tmp_path) == []
    # the CLI says the same and exits non-zero
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "dexroam_train.convert",
            f"input={tmp_path / 'in'}",
            f"output={out}",
            f"task={TASK}",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "HF_HUB_OFFLINE": "1"},
    )
    assert proc.returncode == 2 and "already exists" in proc.stderr and str(out) in proc.stderr
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_missing_input_path(tmp_path, leftovers):
    with pytest.raises(EpisodeReadError, match="does not exist"):
        write_lerobot_dataset(
            DexRoamHDF5Reader(),
            tmp_path / "out",
            inputs=[tmp_path / "nope"],
            task=TASK,
            show_progress=False,
        )
    assert not (tmp_path / "out").exists() and leftovers(tmp_path) == []


class _FailingFrames:
    """A frame source whose frame 5 cannot be read (a corrupt chunk in the middle of a video)."""

    def __init__(self, frames):
        self.frames = frames

    def __len__(self):
        return len(self.frames)

    def __getitem__(self, i):
        if i == 5:
            raise EpisodeReadError("corrupt.hdf5", "cannot read image: bad chunk", LEFT_IMG, 5)
        return self.frames[i]


def test_on_error_skip_converts_good_files_and_lists_bad(tmp_path, raw_arrays, write_h5, leftovers):
    for i in range(2):
        write_h5(tmp_path / "in" / f"good_{i}.hdf5", raw_arrays(T=T, seed=i))
    nan = raw_arrays(T=T, seed=5)
    _nan(nan)
    write_h5(tmp_path / "in" / "bad_nan.hdf5", nan)
    (tmp_path / "in" / "bad_unreadable.h5").write_bytes(b"\x00" * 64)
    out, _ = _existing_output(tmp_path)
    summary = write_lerobot_dataset(
        DexRoamHDF5Reader(),
        out,
        inputs=[tmp_path / "in"],
        task=TASK,
        on_error="skip",
        overwrite=True,
        show_progress=False,
    )
    assert summary.episodes == 2 and summary.frames == 2 * T
    skipped = dict(summary.skipped)
    assert set(Path(f).name for f in skipped) == {"bad_nan.hdf5", "bad_unreadable.h5"}
    nan_reason = next(r for f, r in skipped.items() if f.endswith("bad_nan.hdf5"))
    assert "/dex_hand_dict/right/state" in nan_reason and "frame 7" in nan_reason
    assert "skipped 2 file(s)" in str(summary) and "bad_unreadable.h5" in str(summary)
    assert not (out / "keep.txt").exists()  # overwrite=true replaced the old directory
    rows = read_episode_metadata(out)
    assert [Path(r["source_file"]).name for r in rows] == ["good_0.hdf5", "good_1.hdf5"]
    assert len(json.loads((out / "meta/dexroam.json").read_text())["skipped"]) == 2
    assert leftovers(tmp_path) == []

    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("local/skip", root=out, video_backend="pyav")
    assert ds.num_episodes == 2 and len(ds) == 2 * T
    _ = ds[len(ds) - 1]


def test_skip_mid_video_read_failure_cleans_encoder_files(
    tmp_path, write_h5, leftovers, raw_arrays
):
    reader = DexRoamHDF5Reader()
    good = reader.read(write_h5(tmp_path / "in" / "good.hdf5", raw_arrays(T=T, seed=1)))[0]
    bad = reader.read(write_h5(tmp_path / "in" / "corrupt.hdf5", raw_arrays(T=T, seed=2)))[0]
    bad.images = {k: _FailingFrames(v) for k, v in bad.images.items()}
    out = tmp_path / "out"
    summary = write_lerobot_dataset(
        [good, bad], out, task=TASK, on_error="skip", show_progress=False
    )
    assert summary.episodes == 1
    ((name, reason),) = summary.skipped
    assert name.endswith("corrupt.hdf5") and "frame 5" in reason and LEFT_IMG in reason
    assert not list(out.glob("encode-*")) and leftovers(tmp_path) == []
    assert sorted(p.name for p in (out / "videos").iterdir()) == [
        "observation.images.head_stereo_left",
        "observation.images.head_stereo_right",
    ]


def test_skip_with_every_episode_failing_mid_encode_writes_nothing(
    tmp_path, write_h5, leftovers, raw_arrays
):
    """The first (and only) episode fails while its video is encoded: no empty dataset is
    published, the error lists the skipped file, nothing is left behind."""
    bad = DexRoamHDF5Reader().read(
        write_h5(tmp_path / "in" / "corrupt.hdf5", raw_arrays(T=T, seed=2))
    )[0]
    bad.images = {k: _FailingFrames(v) for k, v in bad.images.items()}
    out = tmp_path / "out"
    with pytest.raises(
        ConversionError, match=r"no episode could be converted.*corrupt\.hdf5.*frame 5"
    ):
        write_lerobot_dataset([bad], out, task=TASK, on_error="skip", show_progress=False)
    assert not out.exists() and leftovers(tmp_path) == []


def test_failure_while_committing_is_not_skipped(
    tmp_path, monkeypatch, write_h5, raw_arrays, leftovers
):
    """An error after LeRobot started writing an episode (e.g. a full disk) stops the conversion
    even with on_error=skip: the dataset would otherwise be inconsistent. Nothing is left."""
    import dexroam_train.data_adapters.lerobot_builder as builder

    for i in range(2):
        write_h5(tmp_path / "in" / f"ep{i}.hdf5", raw_arrays(T=T, seed=i))
    calls = []

    def columns_then_disk_full(record):
        calls.append(record["episode_index"])
        if len(calls) == 2:
            raise OSError(28, "No space left on device")
        return original(record)

    original = builder.lerobot_columns
    monkeypatch.setattr(builder, "lerobot_columns", columns_then_disk_full)
    out = tmp_path / "out"
    with pytest.raises(ConversionError, match="No space left") as info:
        write_lerobot_dataset(
            DexRoamHDF5Reader(),
            out,
            inputs=[tmp_path / "in"],
            task=TASK,
            on_error="skip",
            show_progress=False,
        )
    assert "ep1.hdf5" in str(info.value)
    assert not out.exists() and leftovers(tmp_path) == []
