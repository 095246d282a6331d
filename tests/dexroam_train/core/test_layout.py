import numpy as np
import pytest

from dexroam_train.core.action_space import ActionSpace
from dexroam_train.core import layout


def test_dimensions_and_contiguity():
    assert layout.STATE_DIM == 53 and layout.ACTION_DIM == 56
    for comps in (layout.STATE_COMPONENTS, layout.ACTION_COMPONENTS):
        stop = 0
        for c in comps:
            assert c.start == stop and c.dim == len(c.dim_names)
            stop = c.stop
    assert len(layout.state_names()) == 53 and len(set(layout.state_names())) == 53
    assert len(layout.action_names()) == 56 and len(set(layout.action_names())) == 56


def test_slices_match_design_table():
    s, a = layout.STATE, layout.ACTION
    assert (s["arm_left"].slice, s["arm_right"].slice, s["torso"].slice) == (
        slice(0, 9),
        slice(9, 18),
        slice(18, 27),
    )
    assert (s["hand_left"].slice, s["hand_right"].slice, s["head"].slice) == (
        slice(27, 39),
        slice(39, 51),
        slice(51, 53),
    )
    assert (a["hand_left"].slice, a["hand_right"].slice) == (slice(0, 12), slice(12, 24))
    assert (a["arm_left"].slice, a["arm_right"].slice, a["torso"].slice) == (
        slice(24, 33),
        slice(33, 42),
        slice(42, 51),
    )
    assert (a["head"].slice, a["base"].slice) == (slice(51, 53), slice(53, 56))
    assert a["arm_left"].semantics == "relative" and a["hand_left"].semantics == "absolute"
    assert a["base"].semantics == "relative" and s["torso"].semantics == "absolute"


def test_split_join_round_trip():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(4, 7, 56))
    parts = layout.split_action(x)
    assert parts["base"].shape == (4, 7, 3)
    np.testing.assert_array_equal(layout.join_action(parts), x)
    st = rng.normal(size=(53,))
    np.testing.assert_array_equal(layout.join_state(layout.split_state(st)), st)
    with pytest.raises(ValueError, match="expected last dimension 53"):
        layout.split_state(x)
    bad = dict(parts)
    bad["head"] = bad["head"][..., :1]
    with pytest.raises(ValueError, match="head"):
        layout.join_action(bad)


def test_describe_is_consistent():
    d = ActionSpace().describe()
    assert d["action"]["components"]["base"] == {
        "start": 53,
        "end": 56,
        "kind": "planar",
        "semantics": "relative",
        "units": "m, m, rad",
        "names": ["dx", "dy", "dtheta"],
    }
    assert d["action"]["components"]["arm_left"]["semantics"] == "relative"
    assert "action_mode" not in d  # recorded once beside the description, not in it
    ab = ActionSpace.parse(
        "absolute"
    ).describe()  # the ablation: arm/torso slots hold the next absolute pose
    assert {n: c["semantics"] for n, c in ab["action"]["components"].items()} == {
        "hand_left": "absolute",
        "hand_right": "absolute",
        "arm_left": "absolute",
        "arm_right": "absolute",
        "torso": "absolute",
        "head": "absolute",
        "base": "relative",
    }
    assert ab["state"] == d["state"]
    with pytest.raises(ValueError, match="action_mode"):
        ActionSpace.parse("delta").describe()
    assert layout.XHAND_LIMITS.shape == (12, 2)
    assert (layout.XHAND_LIMITS[:, 0] < layout.XHAND_LIMITS[:, 1]).all()


def test_action_dimension_units():
    assert layout.action_dim_unit("arm_left.x") == "m"
    assert layout.action_dim_unit("arm_left." + layout.ROT6D_NAMES[0]) == ""
    assert layout.action_dim_unit("hand_right.index_joint1") == "rad"
    assert layout.action_dim_unit("head.yaw") == "rad"
    assert [layout.action_dim_unit(f"base.{d}") for d in ("dx", "dy", "dtheta")] == [
        "m",
        "m",
        "rad",
    ]
