"""The layout is one table of components: an extra component defined in a test-only layout goes
through encode, decode, the description and the modality config with no other module changed;
the README's table, the client's GR00T keys and the Episode's fields are the table's."""

import dataclasses
import re
from types import SimpleNamespace

import numpy as np
import pytest

from dexroam_train.core import geometry as geo
from dexroam_train.core import layout
from dexroam_train.core.action_space import ActionSpace
from dexroam_train.core.layout import Layout, Row

GRIPPER_LIMITS = np.array([[0.0, 0.08]])


def _layout_with_gripper() -> Layout:
    """A one-arm robot with a parallel gripper: a component no module has heard of."""
    pose9 = ("x", "y", "z") + layout.ROT6D_NAMES
    arm_state = Row("arm", "pose9", "absolute", "m, rot6d", pose9, "arm")
    arm_action = Row("arm", "pose9", "relative", "m, rot6d", pose9, "arm")
    gripper = Row("gripper", "joints", "absolute", "m", ("width",), "gripper", GRIPPER_LIMITS)
    base = Row("base", "planar", "relative", "m, m, rad", ("dx", "dy", "dtheta"), "mobile")
    return Layout.from_rows(state=[arm_state, gripper], action=[gripper, arm_action, base])


def _demonstration(T: int, rng: np.random.Generator) -> SimpleNamespace:
    poses = np.stack(
        [geo.make_pose(geo.rot_z(0.1 * t), np.array([0.3 + 0.01 * t, 0.0, 0.8])) for t in range(T)]
    )
    width = np.linspace(0.0, 0.07, T)[:, None]
    base_pose = np.cumsum(rng.normal(0, 0.01, (T, 3)), axis=0)
    return SimpleNamespace(arm=poses, gripper=width, base_pose=base_pose, base_delta=None)


@pytest.mark.parametrize("mode", ["relative", "absolute"])
def test_an_extra_component_round_trips_through_encode_decode_and_the_modality_config(mode):
    table = _layout_with_gripper()
    assert (table.state_dim, table.action_dim) == (10, 13)
    space = ActionSpace(mode, table)
    demo = _demonstration(12, np.random.default_rng(0))
    state = space.encode_state(demo, dtype=np.float64)
    actions = space.encode(demo)
    assert state.shape == (12, 10) and actions.shape == (12, 13)
    t, H = 3, 5
    commands = space.decode(actions[t : t + H], state[t])
    np.testing.assert_allclose(commands.gripper, demo.gripper[t + 1 : t + H + 1], atol=1e-12)
    np.testing.assert_allclose(commands.arm, demo.arm[t + 1 : t + H + 1], atol=1e-9)
    steps = geo.planar_delta_xyyaw(demo.base_pose[t : t + H], demo.base_pose[t + 1 : t + H + 1])
    np.testing.assert_allclose(commands.base_delta, steps, atol=1e-12)
    assert commands.to_dict()["gripper"].shape == (H, 1) and commands.clipped == {"gripper": 0}
    # limits come from the table too
    wide = actions[t : t + H].copy()
    wide[:, 0] = 0.5
    assert space.decode(wide, state[t]).clipped == {"gripper": H}
    # the description and the dataset's modality config name it with its slice
    assert space.describe()["action"]["components"]["gripper"]["start"] == 0
    modality = space.modality_json()
    assert modality["state"]["gripper"] == {
        "start": 9,
        "end": 10,
        "original_key": layout.STATE_KEY,
        "absolute": True,
        "rotation_type": None,
        "dtype": "float32",
    }
    assert modality["action"]["arm_rot6d"]["absolute"] is (mode == "absolute")
    assert (modality["action"]["arm_pos"]["start"], modality["action"]["arm_rot6d"]["end"]) == (
        1,
        10,
    )


def test_the_readme_table_is_the_layout_table(repo_root):
    readme = (repo_root / "README.md").read_text()
    assert layout.markdown_table() in readme, (
        "README.md's table differs from layout.markdown_table(); paste the generated one"
    )


def test_the_clients_gr00t_keys_are_the_layout_table():
    """The light client (its own distribution, no dexroam_train import) spells the keys; they
    must be the table's."""
    from dexroam_train.client import keys

    assert keys.GR00T_STATE_KEYS == tuple(c.gr00t_key for c in layout.DEXROAM.state)
    assert keys.GR00T_STATE_DIMS == tuple(c.dim for c in layout.DEXROAM.state)
    assert keys.GR00T_ACTION_KEYS == tuple(c.gr00t_key for c in layout.DEXROAM.action)
    assert keys.GR00T_ACTION_DIMS == tuple(c.dim for c in layout.DEXROAM.action)


def test_the_episode_has_one_field_per_component():
    from dexroam_train.data_adapters.episode import Episode

    names = {f.name for f in dataclasses.fields(Episode)}
    assert set(layout.DEXROAM.pose_components + layout.DEXROAM.joint_components) <= names
    for planar in layout.DEXROAM.planar_components:
        assert {f"{planar}_pose", f"{planar}_delta"} <= names
    # and the joint limits the episode checks against are the table's
    for c in layout.DEXROAM.state:
        if c.kind == "joints":
            assert c.limit_array is not None and c.limit_array.shape == (c.dim, 2)
    assert re.fullmatch(r"\d+", str(layout.STATE_DIM)) and layout.STATE_DIM == 53
