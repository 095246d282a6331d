"""Per-component validation errors (known answers) and the LR schedule."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dexroam_train.core import geometry, layout
from dexroam_train.training.schedules import lr_lambda, warmup_steps_for
from dexroam_train.eval.action_errors import METRICS, ErrorAccumulator, component_errors


def _identity_action(n: int) -> np.ndarray:
    a = np.zeros((n, layout.ACTION_DIM))
    for name in layout.POSE_COMPONENTS:
        s = layout.action_slice(name)
        a[:, s.start + 3 : s.stop] = geometry.matrix_to_rot6d(np.eye(3))
    return a


def test_zero_error_for_identical_actions():
    a = _identity_action(4)
    errs = component_errors(a, a)
    assert set(errs) == set(METRICS)
    assert all(abs(v) < 1e-6 for v in errs.values())


def test_known_translation_rotation_joint_and_base_errors():
    target = _identity_action(3)
    pred = target.copy()
    arm = layout.action_slice("arm_left")
    pred[:, arm.start : arm.start + 3] += [0.003, 0.004, 0.0]  # 5 mm
    R = Rotation.from_euler("z", 10, degrees=True).as_matrix()
    torso = layout.action_slice("torso")
    pred[:, torso.start + 3 : torso.stop] = geometry.matrix_to_rot6d(R)
    pred[:, layout.action_slice("hand_right")] += 0.1
    head = layout.action_slice("head")
    pred[:, head.start] += 0.2  # yaw only: mean over (yaw, pitch) = 0.1
    base = layout.action_slice("base")
    target[:, base.start + 2] = math.pi - 0.01
    pred[:, base.start + 2] = -math.pi + 0.01  # across +-pi: 0.02 rad
    pred[:, base.start : base.start + 2] += [0.0, -0.002]
    errs = component_errors(pred, target)
    assert errs["arm_left.pos_mm"] == pytest.approx(5.0, abs=1e-6)
    assert errs["arm_left.rot_deg"] == pytest.approx(0.0, abs=1e-5)
    assert errs["torso.rot_deg"] == pytest.approx(10.0, abs=1e-5)
    assert errs["torso.pos_mm"] == pytest.approx(0.0, abs=1e-9)
    assert errs["hand_right.joint_rad"] == pytest.approx(0.1)
    assert errs["hand_left.joint_rad"] == pytest.approx(0.0)
    assert errs["head.joint_rad"] == pytest.approx(0.1)
    assert errs["base.rot_deg"] == pytest.approx(math.degrees(0.02), abs=1e-6)
    assert errs["base.pos_mm"] == pytest.approx(2.0)


def test_padded_steps_are_excluded_and_per_step_view():
    target = np.repeat(_identity_action(2)[:, None], 4, axis=1)  # (B=2, H=4, 56)
    pred = target.copy()
    hand = layout.action_slice("hand_left")
    pred[:, 2:, hand] += 1.0  # wrong only on steps 2, 3 ...
    is_pad = np.zeros((2, 4), dtype=bool)
    is_pad[:, 2:] = True  # ... which are padding
    assert component_errors(pred, target, is_pad)["hand_left.joint_rad"] == pytest.approx(0.0)
    assert component_errors(pred, target)["hand_left.joint_rad"] == pytest.approx(0.5)
    per_step = component_errors(pred, target, per_horizon_step=True)
    assert per_step["hand_left.joint_rad"].tolist() == pytest.approx([0, 0, 1, 1])
    acc = ErrorAccumulator()
    acc.update(pred[:1], target[:1], is_pad[:1])
    acc.update(pred[1:], target[1:])
    assert acc.result()["hand_left.joint_rad"] == pytest.approx(2 / 6)
    with pytest.raises(ValueError, match="56"):
        component_errors(np.zeros((2, 55)), np.zeros((2, 55)))


def test_warmup_then_cosine():
    f = lr_lambda(warmup=4, total=14, min_ratio=0.1)
    assert [round(f(s), 4) for s in range(4)] == [0.25, 0.5, 0.75, 1.0]
    assert f(4) == pytest.approx(1.0)
    assert f(9) == pytest.approx(0.1 + 0.9 * 0.5)
    assert f(14) == pytest.approx(0.1)
    assert warmup_steps_for(40000, None, 0.05) == 2000  # the GR00T table
    assert warmup_steps_for(30000, 1000, 0.033) == 1000  # explicit steps win (pi0.5 table)
