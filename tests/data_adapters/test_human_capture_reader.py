"""Recorder captures read as they are: image modes, the colour quirk, crop/resize, joints by name,
timestamps, pending/aborted files, task mapping, and every kind of bad input named precisely."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from dexroam_train.data_adapters.frames import ViewGeometry, crop_size
from dexroam_train.data_adapters.human_capture import HumanCaptureReader
from dexroam_train.data_adapters.reader import EpisodeReadError
from dexroam_train.data_adapters.synthetic.motion import simulate_task_motion
from dexroam_train.data_adapters.synthetic.performer import DemonstratorParams
from dexroam_train.data_adapters.synthetic.recorder import write_recorder_capture
from dexroam_train.core.layout import IMAGE_KEYS

LEFT, RIGHT = IMAGE_KEYS
BODY_ONLY = ["embodiment", "action_semantic"]


def body_reader(**kw) -> HumanCaptureReader:
    kw.setdefault("default_task", "t")
    return HumanCaptureReader(stages=BODY_ONLY, **kw)


def test_frames_are_true_rgb_split_cropped_and_resized(capture, public_alignment):
    """The recorder's JPEG holds RGB in BGR slots: decoded frames are the scene in RGB, i.e. the
    public alignment's BGR-ordered frame reversed; views are the halves, cropped and resized."""
    (ep,) = body_reader(crop_size=None, image_size=None).read(capture("episode0001"))
    frame0 = ep.images[LEFT][0]
    assert frame0.shape == (72, 128, 3)
    assert np.array_equal(
        frame0, public_alignment("episode0001")["plain__stereo_left_rgb_frame0"][..., ::-1]
    )
    assert ep.images[RIGHT][0].shape == (72, 128, 3)
    (small,) = body_reader(image_size=(64, 48)).read(capture("episode0001"))
    assert small.images[LEFT][0].shape == (48, 64, 3)
    # the crop is 1280x720 of a 1920x1080 view, scaled for other ZED resolutions
    assert crop_size((1920, 1080)) == (1280, 720)
    assert crop_size((1280, 720)) == (853, 480)
    assert crop_size((672, 376)) == (448, 251)
    view = np.arange(72 * 128 * 3, dtype=np.uint8).reshape(72, 128, 3)
    assert ViewGeometry(crop=(1280, 720)).apply(view).shape == (48, 85, 3)
    assert ViewGeometry(crop=(1280, 720), size=(640, 480)).apply(view).shape == (480, 640, 3)


def test_raw_mode_synthetic_rgb_and_missing_frames(tmp_path):
    m = simulate_task_motion("pick_place", duration_s=1.5, fps=10.0, rng=0)
    params = DemonstratorParams(position_noise=0.0, rotation_noise=0.0)
    raw = write_recorder_capture(
        tmp_path / "raw" / "episode0001.h5", m, params, rng=0, image_size=(96, 36), mode="raw"
    )
    jpeg = write_recorder_capture(
        tmp_path / "jpeg" / "episode0001.h5",
        m,
        params,
        rng=0,
        image_size=(96, 36),
        mode="jpeg",
        missing_frames=2,
    )
    (a,) = body_reader(crop_size=None, image_size=None).read(raw)
    (b,) = body_reader(crop_size=None, image_size=None).read(jpeg)
    with h5py.File(raw) as f:
        assert f["meta"].attrs["schema"] == "wholebody-async-raw-v1"
    img = a.images[LEFT][0]
    assert img.shape == (36, 48, 3)
    assert img[10, -1, 0] > 200 and img[10, 0, 0] < 60  # red grows to the right: true RGB
    assert np.abs(b.images[LEFT][0].astype(int) - img).mean() < 6  # JPEG of the same frame
    # two failed grabs: every pose sample keeps a frame, paired by capture time
    assert len(b.images[LEFT]) == len(b) == len(a)
    assert b.metadata["alignment"]["frame_pairing"]["zed_frames"] == len(b) - 2
    assert np.allclose(a.arm_left, b.arm_left) and np.allclose(a.timestamps, b.timestamps)


def test_joints_are_found_by_name_and_timestamps_rebased(
    tmp_path, capture, copy_capture, edit_capture, replace_dataset
):
    path = copy_capture("episode0002", tmp_path)
    (ref,) = body_reader().read(capture("episode0002"))

    def permute(f):
        names = [n.decode() for n in f["body/joint_names"][()]]
        order = np.random.default_rng(0).permutation(len(names))
        replace_dataset(f, "body/joint_names", [names[i] for i in order], dtype=h5py.string_dtype())
        replace_dataset(f, "body/matrices_f32", f["body/matrices_f32"][()][:, order])

    (ep,) = body_reader().read(edit_capture(path, permute))
    assert np.allclose(ep.arm_right, ref.arm_right) and np.allclose(ep.torso, ref.torso)
    with h5py.File(path) as f:
        ns = f["body/sample_wall_ns"][()]
    assert ep.timestamps[0] == 0 and np.allclose(ep.timestamps, (ns - ns[0]) * 1e-9)


def test_without_an_n_r_option_episodes_are_not_resampled(capture, public_alignment):
    """As the public alignment run without a resampling option (its `plain` run)."""
    reader = HumanCaptureReader(
        default_task="t", stages=["embodiment", "temporal", "action_semantic"]
    )
    (ep,) = reader.read(capture("episode0003"))
    assert len(ep) == len(public_alignment("episode0003")["plain__frame_times_s"])
    assert ep.metadata["alignment"]["temporal"]["enabled"] is False
    assert "temporal" not in ep.metadata["alignment"]["stages"]


def test_pending_and_error_files_are_skipped_with_the_reason(tmp_path, copy_capture):
    copy_capture("episode0001", tmp_path)
    copy_capture("episode0002", tmp_path / "episode0005.pending.h5")
    copy_capture("episode0004.error", tmp_path)
    reader = body_reader()
    found = reader.discover([tmp_path])
    assert [p.name for p in found] == ["episode0001.h5"]
    reasons = {p.rsplit("/", 1)[-1]: r for p, r in reader.skipped}
    assert "aborted" in reasons["episode0004.error.h5"]
    assert "still being recorded" in reasons["episode0005.pending.h5"]
    # named explicitly, the aborted file is an error naming the file and meta/capture_status
    path = tmp_path / "episode0004.error.h5"
    assert reader.discover([path]) == [path]
    with pytest.raises(
        EpisodeReadError, match=r"episode0004\.error\.h5.*meta/capture_status.*overflow_error"
    ):
        reader.read(path)


@pytest.fixture
def _bad(copy_capture, edit_capture):
    """Factory `_bad(tmp_path, name, fn)`: a copy of episode0001 named `name`, edited by `fn`."""

    def bad(tmp_path, name: str, fn):
        return edit_capture(copy_capture("episode0001", tmp_path / name), fn)

    return bad


def test_bad_input_names_file_dataset_and_frame(tmp_path, _bad, replace_dataset):
    reader = body_reader()

    def schema(f):
        f["meta"].attrs["schema"] = "wholebody-async-jpeg-v9"

    def joint(f):
        names = [n.decode() for n in f["body/joint_names"][()]]
        names[names.index("left-hand-wrist-twist")] = "left-wrist"
        replace_dataset(f, "body/joint_names", names, dtype=h5py.string_dtype())

    def long_gap(f):
        m = f["body/matrices_f32"][()]
        m[5:12, 0] = np.nan  # hips lost for 7 frames > max_gap_frames=5
        replace_dataset(f, "body/matrices_f32", m)

    def short_gap(f):
        m = f["body/left_hand_matrices_f32"][()]
        m[9:12] = np.nan
        replace_dataset(f, "body/left_hand_matrices_f32", m)

    def truncated(f):
        f["zed/frame_jpeg_bytes"][7] = f["zed/frame_jpeg_bytes"][7][:300]

    def undecodable(f):
        data = f["zed/frame_jpeg_bytes"][3]
        junk = np.concatenate([data[:2], np.full(400, 7, np.uint8), data[-2:]])
        f["zed/frame_jpeg_bytes"][3] = junk

    def mismatch(f):
        data = [f["zed/frame_jpeg_bytes"][i] for i in range(34)]
        del f["zed/frame_jpeg_bytes"]
        ds = f["zed"].create_dataset("frame_jpeg_bytes", (34,), dtype=h5py.vlen_dtype(np.uint8))
        for i, d in enumerate(data):
            ds[i] = d
        replace_dataset(f, "zed/capture_wall_ns", f["zed/capture_wall_ns"][:34])

    def head_short(f):
        replace_dataset(f, "head/matrix_f32", f["head/matrix_f32"][:38])

    cases = {
        "head": (
            head_short,
            r"head/matrix_f32.*frame 38.*shape \(38, 4, 4\), expected \(40, 4, 4\)",
        ),
        "schema": (schema, r"meta/schema.*wholebody-async-jpeg-v9"),
        "joint": (joint, r"body/joint_names.*left-hand-wrist-twist"),
        "gap": (long_gap, r"body/matrices_f32.*frame 5.*'hips'.*7 frames"),
        "mismatch": (mismatch, r"zed/frame_jpeg_bytes.*frame 34.*40 pose samples but 34"),
    }
    for name, (fn, pattern) in cases.items():
        path = _bad(tmp_path, f"{name}.h5", fn)
        with pytest.raises(EpisodeReadError, match=rf"{name}\.h5.*{pattern}"):
            reader.read(path)
    (ep,) = reader.read(_bad(tmp_path, "short.h5", short_gap))  # 3 frames: interpolated
    assert ep.metadata["alignment"]["gaps_filled"] == {"body/left_hand_matrices_f32": [[9, 11]]}
    for name, fn, frame, what in (
        ("trunc", truncated, 7, "truncated JPEG"),
        ("junk", undecodable, 3, "cannot decode JPEG"),
    ):
        (ep,) = reader.read(_bad(tmp_path, f"{name}.h5", fn))  # frames are decoded lazily
        ep.images[LEFT][frame - 1]
        with pytest.raises(
            EpisodeReadError, match=rf"{name}\.h5.*zed/frame_jpeg_bytes.*frame {frame}.*{what}"
        ):
            ep.images[LEFT][frame]


def test_task_and_demonstrator_from_the_command_line_or_a_mapping_file(tmp_path, copy_capture):
    for name in ("episode0001", "episode0002"):
        copy_capture(name, tmp_path / "sessionA")
    copy_capture("episode0003", tmp_path / "sessionB")
    mapping = tmp_path / "tasks.yaml"
    mapping.write_text(
        "sessionA/: {task: pick up the cup, demonstrator: alice}\n"
        "sessionA/episode0002.h5: {task: pour water, demonstrator: bob}\n"
    )
    reader = body_reader(task_map=str(mapping), default_task="walk around")
    got = {}
    for path in reader.discover([tmp_path]):
        (ep,) = reader.read(path)
        got[path.name] = (ep.task, ep.metadata["demonstrator_id"], ep.metadata["task_origin"])
    assert got["episode0001.h5"][:2] == ("pick up the cup", "alice")
    assert got["episode0002.h5"][:2] == ("pour water", "bob")  # the file beats its folder
    assert got["episode0003.h5"] == ("walk around", "", "command line")
    assert "mapping file" in got["episode0001.h5"][2]
    (ep,) = body_reader(task="override", demonstrator_id="carol", task_map=str(mapping)).read(
        tmp_path / "sessionA" / "episode0002.h5"
    )
    assert (ep.task, ep.metadata["demonstrator_id"]) == ("override", "carol")
    mapping.write_text("sessionA/: {demonstrator: alice}\n")
    with pytest.raises(ValueError, match="expected a task text"):
        body_reader(task_map=str(mapping))
