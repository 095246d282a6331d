"""The XHand model (assets/xhand.py) and the dex-retargeting configs next to it.

Checks the real model's frame convention (z along the fingers, flexion about +y toward +x,
thumb on -y left / +y right), names `{side}_hand_<joint>`, limits, the thumb_rota_joint1 rpy,
fingertip offsets, the left/right mirror, and the public retargeting settings.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
import yaml
from scipy.spatial.transform import Rotation

from dexroam_train.core import layout
from dexroam_train.data_adapters.alignment import hands as H
from dexroam_train.core import xhand

SIDES = ("left", "right")


def _model(side: str):
    model = pin.buildModelFromUrdf(str(xhand.urdf_path(side)))
    return model, model.createData()


def _q(**joints: float) -> np.ndarray:
    q = np.zeros(12)
    for name, value in joints.items():
        q[layout.XHAND_JOINTS.index(name)] = value
    return q


@pytest.mark.parametrize("side", SIDES)
def test_urdf_files_match_generator_names_and_limits(side):
    path = xhand.urdf_path(side)
    assert path.read_text() == xhand.urdf_text(side), f"regenerate {path.name}"
    model, _ = _model(side)
    assert model.nq == 12
    names = [n for i, n in enumerate(model.names) if model.nqs[i] > 0]
    assert sorted(names) == sorted(f"{side}_hand_{j}" for j in layout.XHAND_JOINTS)
    assert names != H.sdk_joint_names(side)  # pinocchio's order is not the SDK order
    for k, name in enumerate(H.sdk_joint_names(side)):
        i = model.joints[model.getJointId(name)].idx_q
        assert model.lowerPositionLimit[i] == pytest.approx(layout.XHAND_LIMITS[k, 0])
        assert model.upperPositionLimit[i] == pytest.approx(layout.XHAND_LIMITS[k, 1])
    for link in [f"{side}_hand_link"] + xhand.tip_links(side):
        assert model.existFrame(link), link


@pytest.mark.parametrize("side", SIDES)
def test_hand_link_frame_convention(side):
    thumb_y = -1.0 if side == "left" else 1.0
    tips = H.xhand_fk(side, np.zeros(12))  # thumb, index, middle, ring, pinky
    assert (tips[1:, 2] > 0.19).all()  # fingers along +z
    np.testing.assert_allclose(
        tips[2], [0.0065, 0.004 * thumb_y, 0.1082 + 0.0558 + 0.0422483], atol=1e-12
    )
    assert tips[0, 1] * thumb_y > 0.1  # thumb on -y (left) / +y (right)
    assert tips[1, 1] * thumb_y > 0 and tips[4, 1] * thumb_y < 0  # index by the thumb
    # every flexion joint curls its finger toward +x (the palm), on both hands
    for joint, tip in [
        ("index_joint1", 1),
        ("mid_joint2", 2),
        ("ring_joint1", 3),
        ("pinky_joint2", 4),
    ]:
        moved = H.xhand_fk(side, _q(**{joint: 0.6}))[tip]
        assert moved[0] > tips[tip, 0] + 0.01 and moved[2] < tips[tip, 2], joint
    # positive index abduction moves the index toward the thumb on both hands
    assert (H.xhand_fk(side, _q(index_bend_joint=0.17))[1, 1] - tips[1, 1]) * thumb_y > 0.005


@pytest.mark.parametrize("side", SIDES)
def test_thumb_chain_numbers(side):
    model, data = _model(side)
    m = 1.0 if side == "left" else -1.0  # right = left mirrored across y = 0
    rota1 = model.jointPlacements[model.getJointId(f"{side}_hand_thumb_rota_joint1")]
    expected = Rotation.from_euler("xyz", [0.0, 0.2618, m * 0.0407]).as_matrix()  # URDF rpy
    np.testing.assert_allclose(rota1.rotation, expected, atol=1e-12)
    np.testing.assert_allclose(rota1.translation, [0.0083177, m * -0.028599, -0.00178], atol=1e-12)
    bend = model.jointPlacements[model.getJointId(f"{side}_hand_thumb_bend_joint")]
    np.testing.assert_allclose(bend.translation, [0.0095, m * -0.0228, 0.0305], atol=1e-12)
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    link2 = data.oMf[model.getFrameId(f"{side}_hand_thumb_rota_link2")]
    tip = data.oMf[model.getFrameId(f"{side}_hand_thumb_rota_tip")]
    length = {"left": 0.0499881, "right": 0.0502276}[side]
    np.testing.assert_allclose(link2.actInv(tip).translation, [0.0, -m * length, 0.0], atol=1e-12)


def test_right_hand_mirrors_left():
    q = H.random_xhand_trajectory(15, seed=3)
    links = ("index_rota_tip", "mid_tip", "ring_tip", "pinky_tip", "thumb_rota_link2")
    left = H.xhand_link_positions("left", q, links)
    right = H.xhand_link_positions("right", q, links)
    np.testing.assert_allclose(right, left * np.array([1.0, -1.0, 1.0]), atol=1e-12)
    # the thumb tips differ only by the two hands' tip lengths (0.0499881 / 0.0502276)
    gap = np.linalg.norm(
        H.xhand_fk("right", q)[:, 0] * [1, -1, 1] - H.xhand_fk("left", q)[:, 0], axis=-1
    )
    np.testing.assert_allclose(gap, 0.0502276 - 0.0499881, atol=1e-9)


@pytest.mark.parametrize("side", SIDES)
def test_retargeting_yml_has_the_public_settings(side):
    cfg = yaml.safe_load(xhand.retargeting_config_path(side).read_text())["retargeting"]
    assert cfg["type"] == "vector" and cfg["target_joint_names"] is None
    assert cfg["target_origin_link_names"] == [f"{side}_hand_link"] * 5
    assert cfg["target_task_link_names"] == xhand.tip_links(side)
    assert cfg["target_link_human_indices"] == [[0] * 5, [4, 9, 14, 19, 24]]
    assert (cfg["scaling_factor"], cfg["huber_delta"], cfg["normal_delta"]) == (1.2, 0.02, 0.008)
    assert cfg["low_pass_alpha"] == 0.5 and cfg["add_dummy_free_joint"] is False
    assert (xhand.ASSET_DIR / cfg["urdf_path"]).resolve() == xhand.urdf_path(side)
