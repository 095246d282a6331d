"""Raw human capture reader: ground truth recovered, both pose and video layouts, tracking-loss
gaps (interpolate / reject / split), bad input errors naming file, field and frames."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from dexroam_train import layout
from dexroam_train.data_adapters.alignment.action_semantic import episode_to_arrays
from dexroam_train.data_adapters.episode import LEFT_VIEW, RIGHT_VIEW
from dexroam_train.data_adapters.human_capture import (
    HAND_JOINTS,
    HumanCaptureReader,
    StereoFrames,
    canonical_joint_name,
)
from dexroam_train.data_adapters.reader import EpisodeReadError
from dexroam_train.data_adapters.synthetic import (
    DemonstratorParams,
    TaskMotion,
    simulate_task_motion,
    write_human_capture,
)

SBS = (384, 108)  # a 10x smaller ZED Mini side-by-side frame
CLEAN = DemonstratorParams(position_noise=0.0, rotation_noise=0.0)


def reader(**kw) -> HumanCaptureReader:
    kw.setdefault("temporal", {"enabled": False})
    return HumanCaptureReader(stereo_size=SBS, image_size=(64, 48), **kw)


def capture(path: Path, task="pick_place", duration: float | None = 2.5, fps=12.0, params=CLEAN, seed=0,
            video="mp4") -> Path:
    motion = simulate_task_motion(task, duration, fps, params, rng=seed)
    return write_human_capture(path, motion, params, rng=seed + 1, image_size=SBS, video=video)


@pytest.fixture(scope="module")
def clean(tmp_path_factory) -> Path:
    return capture(tmp_path_factory.mktemp("hc") / "ep0")


def edit_npz(ep: Path, **changes) -> None:
    with np.load(ep / "capture.npz") as z:
        data = {k: z[k] for k in z.files}
    for k, fn in changes.items():
        data[k] = fn(data[k].copy())
    np.savez(ep / "capture.npz", **data)


def copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def test_reader_recovers_the_ground_truth(clean):
    r = reader()
    assert r.discover([clean.parent]) == [clean]
    (ep,) = r.read(clean)
    gt = TaskMotion.load(clean / "gt.npz")
    assert len(ep) == len(gt) and ep.source == "human"
    for name, field in (("wrist_left", "arm_left"), ("wrist_right", "arm_right"), ("chest", "torso")):
        assert np.abs(getattr(ep, field) - gt.in_root(name)).max() < 1e-5, field
    assert np.allclose(ep.base_pose, gt.base_pose, atol=1e-5)
    assert np.allclose(ep.head, gt.head_yaw_pitch, atol=1e-5)
    # hands: real dex-retargeting, inside the XHand limits, closing with the grasp
    for hand, grasp in ((ep.hand_left, gt.grasp_left), (ep.hand_right, gt.grasp_right)):
        assert ((hand >= layout.XHAND_LIMITS[:, 0]) & (hand <= layout.XHAND_LIMITS[:, 1])).all()
    fingers = ep.hand_right[:, [4, 6, 8]].mean(axis=1)  # index/mid/ring proximal flexion
    closed, opened = gt.grasp_right > 0.9, gt.grasp_right < 0.05
    assert fingers[closed].mean() > fingers[opened].mean() + 0.5
    md = ep.metadata
    assert md["task"] == ep.task and md["demonstrator_id"] == "demo_00"
    assert md["alignment"]["stage"] == "aligned" and md["alignment"]["embodiment"] == "s1"
    assert "HandRetargeter" in md["alignment"]["hand_retargeter"]
    left, right = ep.images[LEFT_VIEW], ep.images[RIGHT_VIEW]
    assert len(left) == len(ep) and left[3].shape == (48, 64, 3) and left[3].dtype == np.uint8
    assert not np.array_equal(left[3], right[3])  # disparity between views


def test_stereo_split_center_crop_and_resize():
    sbs = np.zeros((108, 384, 3), np.uint8)
    sbs[:, :192] = (255, 0, 0)  # left view: red border...
    sbs[18:90, 32:160] = (0, 255, 0)  # ...green 128x72 centre = the 1280x720 crop at 1/10 scale
    sbs[:, 192:] = (0, 0, 255)
    frames = StereoFrames(Path("x"), None, 1, "left", (384, 108), (1280, 720), (128, 72), "x")
    out = frames._process(sbs, 0)
    assert out.shape == (72, 128, 3) and (out == (0, 255, 0)).all()
    right = StereoFrames(Path("x"), None, 1, "right", (384, 108), (1280, 720), (64, 48), "x")
    assert (right._process(sbs, 0) == (0, 0, 255)).all()


def test_jpeg_frames_jsonl_poses_and_joint_name_spellings(clean, tmp_path):
    (ref,) = reader().read(clean)
    ep = capture(tmp_path / "jpeg", video="jpeg")
    # poses as a Vuer-style jsonl instead of the npz, hand joints in another order with the
    # other spelling of the middle metacarpal
    with np.load(ep / "capture.npz") as z:
        data = {k: z[k] for k in z.files}
    perm = np.random.default_rng(0).permutation(25)
    names = [HAND_JOINTS[i].replace("middle-finger-metacarpal", "middle-metacarpal") for i in perm]
    with open(ep / "poses.jsonl", "w") as f:
        for t in range(len(data["timestamps"])):
            f.write(json.dumps({
                "t": float(data["timestamps"][t]), "head": data["head"][t].tolist(),
                "body": data["body"][t].tolist(),
                "leftHand": data["left_hand"][t][perm].tolist(),
                "rightHand": data["right_hand"][t][perm].tolist(),
                "valid": {s: bool(data[f"{s}_valid"][t]) for s in ("head", "body", "left_hand", "right_hand")},
            }) + "\n")
    (ep / "capture.npz").unlink()
    meta = json.loads((ep / "meta.json").read_text())
    meta["hand_joint_names"] = names
    (ep / "meta.json").write_text(json.dumps(meta))
    (out,) = reader().read(ep)
    assert np.allclose(out.arm_right, ref.arm_right, atol=1e-6)
    assert np.allclose(out.hand_left, ref.hand_left, atol=1e-6)
    assert out.images[LEFT_VIEW][5].shape == (48, 64, 3)
    assert canonical_joint_name("left-hand-middle-metacarpal") == "left-hand-middle-finger-metacarpal"
    # WebXR Body Tracking spells the same hand joints differently (side prefix, `little`, no
    # `-finger`, `middle-phalanx-metacarpal`): a capture named that way reads the same
    body_style = {"middle-finger-metacarpal": "left-hand-middle-phalanx-metacarpal",
                  "pinky-finger-tip": "left-hand-little-tip", "index-finger-phalanx-distal":
                  "left-hand-index-phalanx-distal", "wrist": "left-hand-wrist"}
    meta["hand_joint_names"] = [body_style.get(HAND_JOINTS[i], HAND_JOINTS[i]) for i in perm]
    (ep / "meta.json").write_text(json.dumps(meta))
    (again,) = reader().read(ep)
    assert np.allclose(again.hand_left, out.hand_left, atol=1e-9)
    meta["hand_joint_names"] = meta["hand_joint_names"][:-1] + ["left-hand-palm"]
    (ep / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(EpisodeReadError, match=r"meta\.json.*hand_joint_names.*joint names lack"):
        reader().read(ep)


def test_short_gaps_are_interpolated(tmp_path):
    params = DemonstratorParams(position_noise=0.0, rotation_noise=0.0, dropout_rate=1.0,
                                dropout_max_frames=3)
    ep_dir = capture(tmp_path / "gaps", params=params, duration=None, fps=15.0)  # natural speed
    (ep,) = reader(max_gap_frames=3).read(ep_dir)
    gt = TaskMotion.load(ep_dir / "gt.npz")
    gaps = ep.metadata["alignment"]["gaps_filled"]
    assert sum(len(v) for v in gaps.values()) >= 5
    # smooth motion at natural speed: interpolated frames stay within 3 cm of the truth
    err = np.abs(ep.arm_right[:, :3, 3] - gt.in_root("wrist_right")[:, :3, 3]).max()
    assert err < 0.03
    assert np.abs(ep.base_pose[:, :2] - gt.base_pose[:, :2]).max() < 0.03


def test_nan_frames_are_tracking_loss_too(clean, tmp_path):
    ep_dir = copy(clean, tmp_path / "nan")

    def nan(a, frames):
        a[frames] = np.nan
        return a

    edit_npz(ep_dir, body=lambda a: nan(a, slice(5, 7)))  # flags say valid, data say NaN
    (ep,) = reader(max_gap_frames=3).read(ep_dir)
    assert ep.metadata["alignment"]["gaps_filled"]["body"] == [[5, 6]]
    edit_npz(ep_dir, right_hand=lambda a: nan(a, slice(10, 20)))
    with pytest.raises(EpisodeReadError, match=r"frames 10-19"):
        reader(max_gap_frames=3).read(ep_dir)


def test_long_gap_is_rejected_naming_file_and_frame_range(clean, tmp_path):
    ep_dir = copy(clean, tmp_path / "long")

    def lose(a):
        a[8:16] = False
        return a

    edit_npz(ep_dir, left_hand_valid=lose)
    with pytest.raises(EpisodeReadError) as err:
        reader(max_gap_frames=5).read(ep_dir)
    msg = str(err.value)
    assert str(ep_dir / "capture.npz") in msg and "left_hand" in msg and "frames 8-15" in msg
    assert err.value.frame == 8
    # a larger allowance interpolates it
    (ep,) = reader(max_gap_frames=8).read(ep_dir)
    assert ep.metadata["alignment"]["gaps_filled"]["left_hand"] == [[8, 15]]


def test_long_gap_splits_the_episode_when_configured(clean, tmp_path):
    ep_dir = copy(clean, tmp_path / "split")
    T = len(np.load(ep_dir / "capture.npz")["timestamps"])

    def lose(a):
        a[12:20] = False
        return a

    edit_npz(ep_dir, body_valid=lose)
    pieces = reader(on_long_gap="split", min_episode_frames=5).read(ep_dir)
    assert [len(p) for p in pieces] == [12, T - 20]
    assert [p.metadata["alignment"]["frames"] for p in pieces] == [[0, 12], [20, T]]
    assert pieces[1].name.endswith(f"[20:{T}]") and pieces[1].timestamps[0] == 0.0
    assert len(pieces[1].images[LEFT_VIEW]) == T - 20
    (whole,) = reader().read(clean)
    assert np.allclose(pieces[1].arm_left, whole.arm_left[20:], atol=1e-6)
    assert np.allclose(pieces[1].images[LEFT_VIEW][0], whole.images[LEFT_VIEW][20])
    with pytest.raises(EpisodeReadError, match="min_episode_frames"):
        reader(on_long_gap="split", min_episode_frames=T).read(ep_dir)
    # resampled to a task length N_r, each piece gets its share of N_r, not all of it
    n_r = 2 * T
    resampled = reader(on_long_gap="split", min_episode_frames=5,
                       temporal={"enabled": True, "target_length": n_r}).read(ep_dir)
    assert [len(p) for p in resampled] == [round(n_r * 12 / T), round(n_r * (T - 20) / T)]
    (one,) = reader(temporal={"enabled": True, "target_length": n_r}).read(clean)
    assert len(one) == n_r


def test_bad_inputs_raise_clear_errors(clean, tmp_path):
    # non-monotonic timestamps
    ep = copy(clean, tmp_path / "time")

    def swap(t):
        t[7] = t[5]
        return t

    edit_npz(ep, timestamps=swap)
    with pytest.raises(EpisodeReadError, match=r"timestamps.*frame 7.*not strictly increasing"):
        reader().read(ep)
    # pose/frame count mismatch (a JPEG frame missing)
    ep = capture(tmp_path / "count", video="jpeg", duration=1.5)
    sorted((ep / "frames").iterdir())[-1].unlink()
    with pytest.raises(EpisodeReadError, match="pose/frame count mismatch"):
        reader().read(ep)
    # wrong video size: the real reader default expects the ZED Mini's 3840x1080
    with pytest.raises(EpisodeReadError, match="wrong video size 384x108, expected 3840x1080"):
        HumanCaptureReader(temporal={"enabled": False}).read(clean)
    # degenerate hand keypoints (every joint at the wrist, flag still true) are tracking loss:
    # a short run is interpolated, a long one rejected naming the cause and the frames
    ep = copy(clean, tmp_path / "degenerate")

    def collapse(frames):
        def fn(a):
            a[frames] = a[frames, :1]
            return a
        return fn

    edit_npz(ep, left_hand=collapse(slice(3, 5)))
    (ok,) = reader().read(ep)
    assert ok.metadata["alignment"]["gaps_filled"]["left_hand"] == [[3, 4]]
    edit_npz(ep, left_hand=collapse(slice(3, 13)))
    with pytest.raises(EpisodeReadError, match=r"left_hand.*degenerate keypoints.*frames 3-12"):
        reader().read(ep)
    with pytest.raises(EpisodeReadError, match=r"degenerate hand keypoints.*frames 0-1"):
        from dexroam_train.data_adapters.human_capture import check_hand_keypoints

        check_hand_keypoints(np.zeros((2, 25, 4, 4)), "f", "left_hand")
    with pytest.raises(EpisodeReadError, match=r"frames 40-41") as err:  # a piece starting at file frame 40
        check_hand_keypoints(np.zeros((2, 25, 4, 4)), "f", "left_hand", offset=40)
    assert err.value.frame == 40
    # a missing stream, a wrong shape, broken meta
    ep = copy(clean, tmp_path / "shape")
    edit_npz(ep, head=lambda a: a[:, :12])
    with pytest.raises(EpisodeReadError, match=r"'head'.*shape"):
        reader().read(ep)
    ep = copy(clean, tmp_path / "meta")
    (ep / "meta.json").write_text("{not json")
    with pytest.raises(EpisodeReadError, match="invalid JSON"):
        reader().read(ep)
    with pytest.raises(EpisodeReadError, match="does not exist"):
        reader().discover([tmp_path / "nowhere"])
    with pytest.raises(ValueError, match="action_mode must be"):
        reader(action_mode="delta")
    # the converter's default action_mode=relative reaches the reader; the stage fixes absolute
    assert reader(stage="retargeted_absolute", action_mode="relative").action_mode == "absolute"


def test_temporal_resampling_and_the_retargeted_absolute_stage(clean):
    (ref,) = reader().read(clean)
    (ep,) = reader(temporal={"target_length": 50, "fps": 30}).read(clean)
    assert len(ep) == 50 and ep.metadata["resample_factor"] == pytest.approx(50 / len(ref))
    assert ep.metadata["original_length"] == len(ref)
    assert np.allclose(ep.arm_right[[0, -1]], ref.arm_right[[0, -1]], atol=1e-9)
    assert len(ep.images[LEFT_VIEW]) == 50
    assert np.array_equal(ep.images[LEFT_VIEW][49], ref.images[LEFT_VIEW][len(ref) - 1])
    r = reader(stage="retargeted_absolute", temporal={"target_length": 50})
    (raw,) = r.read(clean)
    assert r.action_mode == "absolute" and len(raw) == len(ref)
    assert raw.metadata["alignment"]["stage"] == "retargeted_absolute"
    assert raw.metadata["alignment"]["temporal"] == {"enabled": False}
    # the absolute-action ablation on the resampled trajectories (the converter writes the
    # reader's action_mode): arm/torso slots hold the next absolute root-frame pose
    r = reader(action_mode="absolute", temporal={"target_length": 50, "fps": 30})
    (ab,) = r.read(clean)
    assert r.action_mode == "absolute" and len(ab) == 50
    state, action = episode_to_arrays(ab, r.action_mode)
    for name in layout.POSE_COMPONENTS:
        assert np.allclose(action[:-1, layout.action_slice(name)],
                           state[1:, layout.state_slice(name)], atol=1e-6)
    _, relative = episode_to_arrays(ab, reader().action_mode)
    assert not np.allclose(relative[:, layout.action_slice("arm_right")],
                           action[:, layout.action_slice("arm_right")], atol=1e-3)


def test_real_zed_mini_size_with_default_settings(tmp_path):
    motion = simulate_task_motion("pick_place", 1.0, 3.0, CLEAN, rng=0)  # 4 frames
    real = write_human_capture(tmp_path / "zed_real", motion, CLEAN, rng=0, image_size=(3840, 1080))
    (ep,) = HumanCaptureReader(temporal={"enabled": False}).read(real)  # the defaults
    left, right = ep.images[LEFT_VIEW][2], ep.images[RIGHT_VIEW][2]
    assert left.shape == right.shape == (480, 640, 3)
    assert len(ep.images[LEFT_VIEW]) == len(ep) == 4


def test_target_length_from_a_robot_dataset_of_the_same_task(clean, tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    task = json.loads((clean / "meta.json").read_text())["task"]
    features = {"observation.state": {"dtype": "float32", "shape": (1,), "names": ["a"]}}
    ds = LeRobotDataset.create(repo_id="test/robot", fps=15, features=features,
                               root=tmp_path / "robot", use_videos=False)
    for n, t in ((40, task), (50, task), (7, "another task")):
        for _ in range(n):
            ds.add_frame({"observation.state": np.zeros(1, np.float32), "task": t})
        ds.save_episode()
    ds.finalize()
    (ep,) = reader(temporal={"robot_dataset": str(tmp_path / "robot")}).read(clean)
    assert len(ep) == 45 and ep.fps == pytest.approx(15.0)
    temporal = ep.metadata["alignment"]["temporal"]
    assert temporal["robot_dataset"] == str(tmp_path / "robot")
    # what was done is recorded, not the unset config values (target_length came from the data)
    assert temporal["target_length"] == 45 and temporal["fps"] == pytest.approx(15.0)
    assert temporal["original_length"] == ep.metadata["original_length"]
    with pytest.raises(ValueError, match="no episodes of task 'wipe'"):
        reader(temporal={"robot_dataset": str(tmp_path / "robot"), "robot_task": "wipe"}).read(clean)
