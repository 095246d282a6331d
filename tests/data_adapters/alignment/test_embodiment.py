"""Embodiment alignment: parity with the public alignment on every recorder fixture, the
root-frame fallbacks, the head switch, operator overrides, and synthetic ground truth."""

from __future__ import annotations

import numpy as np
import pytest

from dexroam_train.core import geometry as geo
from dexroam_train.data_adapters.alignment.embodiment import EmbodimentConfig, align_body
from dexroam_train.data_adapters.human_capture import HumanCaptureReader
from dexroam_train.data_adapters.synthetic.motion import simulate_task_motion
from dexroam_train.data_adapters.synthetic.performer import DemonstratorParams
from dexroam_train.data_adapters.synthetic.recorder import write_recorder_capture

BODY_ONLY = ["embodiment", "action_semantic"]  # the parity tests need no hands
EPISODES = ("episode0001", "episode0002", "episode0003")  # tests/fixtures/dexroam_capture


def _body_reader(**kw) -> HumanCaptureReader:
    return HumanCaptureReader(stages=BODY_ONLY, default_task="t", **kw)


@pytest.mark.parametrize("name", EPISODES)
def test_parity_with_the_public_alignment(name, capture, public_alignment, pose7_error):
    """Arm/torso pose7, chassis (x, y, yaw) and head [yaw, pitch] agree with the public output to
    1e-6. Head clipping is off (head_clip: false, the default), as in the public code."""
    reader = _body_reader()
    assert reader.embodiment.head_clip is False
    (ep,) = reader.read(capture(name))
    ref = public_alignment(name)
    for comp in ("arm_left", "arm_right", "torso"):
        dp, dq = pose7_error(getattr(ep, comp), ref[f"plain__{comp}_pose7"])
        assert dp < 1e-6 and dq < 1e-6, (comp, dp, dq)
    assert np.abs(ep.base_pose - ref["plain__chassis_xyyaw"]).max() < 1e-6
    assert np.abs(ep.head - ref["plain__head_cmd_yaw_pitch"]).max() < 1e-6
    assert len(ep) == len(ref["plain__frame_times_s"])
    # timestamps: sample_wall_ns rebased to 0 (the public /time is absolute seconds)
    t = ref["plain__frame_times_s"]
    assert ep.timestamps[0] == 0.0 and np.allclose(ep.timestamps, t - t[0], atol=1e-6)


def _pose(R: np.ndarray, p=(0.0, 0.0, 0.9)) -> np.ndarray:
    return geo.make_pose(R, np.asarray(p, float))


def test_forward_axis_fallbacks():
    """hips local z horizontal -> it gives the front; vertical -> chest; both vertical -> the
    previous frame's front (first frame: (1, 0, 0))."""
    cfg = EmbodimentConfig.load("s1")
    yaw = np.array([0.3, 0.5, 0.7, 0.9])
    turned = geo.rot_z(yaw) @ np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    vertical = np.broadcast_to(np.eye(3), (4, 3, 3))  # local z = world up: no horizontal part
    hips = _pose(turned.copy())
    chest = _pose(turned.copy(), (0.0, 0.0, 1.3))
    hips[1, :3, :3] = vertical[1]  # frame 1: chest gives the front
    hips[2, :3, :3] = chest[2, :3, :3] = vertical[2]  # frame 2: previous front
    joints = {
        "hips": hips,
        "chest": chest,
        "left-hand-wrist-twist": chest,
        "right-hand-wrist-twist": chest,
    }
    body = align_body(joints, chest, cfg)
    heading = np.arctan2(body.root.front[:, 1], body.root.front[:, 0])
    assert np.allclose(heading, [0.3, 0.5, 0.5, 0.9])
    assert body.root.fallbacks == {"chest": 1, "previous_front": 1}
    assert np.allclose(body.base_pose[:, 2], [0.0, 0.2, 0.2, 0.6])  # chassis yaw accumulates
    hips[0, :3, :3] = chest[0, :3, :3] = vertical[0]  # no front at all on frame 0: (1, 0, 0)
    body = align_body(joints, chest, cfg)
    assert np.allclose(body.root.front[0], [1.0, 0.0, 0.0])


def test_head_clip_switch_and_operator_overrides(capture):
    (free,) = _body_reader().read(capture("episode0001"))
    limits = [[-0.05, 0.05], [-0.05, 0.05]]
    (clipped,) = _body_reader(embodiment={"head_clip": True, "head_limits": limits}).read(
        capture("episode0001")
    )
    assert np.abs(free.head).max() > 0.05  # the fixture turns the head beyond the limits
    assert np.abs(clipped.head).max() <= 0.05 + 1e-12
    assert clipped.metadata["alignment"]["embodiment"]["head_clipped_frames"] > 0
    # an operator's position scale and offset change the arm only
    over = {"components": {**EmbodimentConfig.load("s1").to_dict()["components"]}}
    over["components"]["arm_left"] = {
        **over["components"]["arm_left"],
        "position_scale": 1.1,
        "offset": [0.0, 0.0, 0.05],
    }
    (scaled,) = _body_reader(embodiment=over).read(capture("episode0001"))
    assert np.allclose(scaled.arm_left[:, :3, 3], 1.1 * free.arm_left[:, :3, 3] + [0, 0, 0.05])
    assert np.allclose(scaled.arm_right, free.arm_right) and np.allclose(scaled.torso, free.torso)
    with pytest.raises(ValueError, match="unknown keys"):
        EmbodimentConfig.resolve({"pelvis_forward_axis": [0, 0, -1]})
    with pytest.raises(ValueError, match="not a proper rotation"):
        EmbodimentConfig.resolve({"base_from_root": [[1, 0, 0], [0, 1, 0], [0, 0, -1]]})


def test_synthetic_ground_truth_is_recovered(tmp_path):
    """The generator inverts the default constants: torso/arms equal the ground truth in the
    root frame, the chassis the base pose relative to the first frame, the head its yaw/pitch."""
    m = simulate_task_motion("carry_box", duration_s=3.0, fps=15.0, rng=3)
    path = write_recorder_capture(
        tmp_path / "episode0001.h5",
        m,
        DemonstratorParams(position_noise=0.0, rotation_noise=0.0),
        rng=0,
        image_size=(128, 36),
    )
    (ep,) = _body_reader(image_size=(32, 24)).read(path)
    for comp, name in (
        ("arm_left", "wrist_left"),
        ("arm_right", "wrist_right"),
        ("torso", "chest"),
    ):
        assert np.abs(getattr(ep, comp) - m.in_root(name)).max() < 1e-5  # float32 storage
    planar = geo.matrix_to_planar(geo.relative(m.root[0], m.root))
    planar[:, 2] = geo.unwrap_yaw(planar[:, 2])
    assert np.abs(ep.base_pose - planar).max() < 1e-5
    assert np.abs(ep.head - m.head_yaw_pitch).max() < 1e-5
