import numpy as np
import pytest

from dexroam_train.core import geometry as geo
from dexroam_train.core import layout
from dexroam_train.eval import offline as off


def identity_chunks(N: int, H_: int) -> np.ndarray:
    a = np.zeros((N, H_, layout.ACTION_DIM))
    for c in layout.POSE_COMPONENTS:
        a[..., layout.action_slice(c)] = geo.matrix_to_pose9(np.eye(4))
    return a


def test_per_step_errors_known_answers():
    N, Hh = 3, 6
    target = identity_chunks(N, Hh)
    pred = target.copy()
    pred[..., layout.action_slice("arm_left").start] += 0.001  # +1 mm x per relative step
    R = geo.rot_z(np.radians(2.0))  # torso: 2 deg extra yaw per step
    pred[..., layout.action_slice("torso")] = geo.matrix_to_pose9(geo.make_pose(R, np.zeros(3)))
    pred[..., layout.action_slice("hand_right")] += 0.1
    pred[..., layout.action_slice("base").start] += 0.01  # +10 mm forward per step
    per_step = off.chunk_errors(pred, target, compose=False)
    assert np.allclose(per_step["arm_left.pos_mm"], 1.0)
    assert np.allclose(per_step["torso.rot_deg"], 2.0)
    assert np.allclose(per_step["hand_right.joint_rad"], 0.1)
    assert np.allclose(per_step["base.pos_mm"], 10.0)
    assert np.allclose(per_step["arm_right.pos_mm"], 0.0)
    composed = off.chunk_errors(pred, target, compose=True)
    k = np.arange(1, Hh + 1)
    assert np.allclose(composed["arm_left.pos_mm"], k * 1.0)  # drift accumulates
    assert np.allclose(composed["torso.rot_deg"], k * 2.0)
    assert np.allclose(composed["base.pos_mm"], k * 10.0)
    assert np.allclose(composed["hand_right.joint_rad"], 0.1)  # absolute joints: unchanged
    # padded steps are excluded from the means
    pred2 = pred.copy()
    pred2[0, 3:, layout.action_slice("hand_right")] += 5.0
    pad = np.zeros((N, Hh), bool)
    pad[0, 3:] = True
    masked = off.chunk_errors(pred2, target, pad, compose=False)
    assert np.allclose(masked["hand_right.joint_rad"], 0.1)
    with pytest.raises(ValueError, match="must both be"):
        off.chunk_errors(pred[0], target[0])
    assert "| arm_left.pos_mm | mm |" in off.format_table(composed)


def test_trajectory_view_matches_decode(make_s1_episode):
    from dexroam_train.core.action_space import ActionSpace, encode_state

    ep = make_s1_episode(np.random.default_rng(0), 9, "robot", "pour_water")
    state, action = encode_state(ep), ActionSpace().encode(ep, dtype=np.float32)
    view = off.trajectory_view(action[None, :8])
    commands = ActionSpace().decode(action[:8], state[0])
    T0inv = geo.inverse(geo.pose9_to_matrix(state[0, layout.state_slice("arm_left")]))
    got = geo.pose9_to_matrix(view[0, :, layout.action_slice("arm_left")])
    assert np.allclose(got, T0inv @ commands.arm_left, atol=1e-5)
    assert np.allclose(view[0, :, layout.action_slice("base")], commands.base_path[1:], atol=1e-9)


@pytest.fixture(scope="module")
def held_out(tmp_path_factory, make_s1_episode, write_episodes):
    eps = [
        make_s1_episode(np.random.default_rng(i), 14, "robot", "pick_chips_can") for i in range(2)
    ]
    return eps, write_episodes(tmp_path_factory.mktemp("offline") / "held_out", eps)


def test_offline_evaluation_of_a_groot_checkpoint(held_out, deploy_kit):
    _, root = held_out
    ck = deploy_kit.checkpoint("dexroam_groot", "relative")
    model_dir = next(ck["run_dir"].rglob("pretrained_model"))
    res = off.evaluate_checkpoint(model_dir, root, episodes="all", stride=7)
    assert res["frames"] == 4 and res["pred"].shape == (4, deploy_kit.HORIZON, layout.ACTION_DIM)
    assert all(
        np.isfinite(v).all() and v.shape == (deploy_kit.HORIZON,) for v in res["per_step"].values()
    )


def test_offline_evaluation_of_a_saved_checkpoint(tmp_path, held_out, deploy_kit):
    eps, root = held_out
    ck = deploy_kit.checkpoint("dexroam_pi05", "relative")
    model_dir = next(ck["run_dir"].rglob("pretrained_model"))
    res = off.evaluate_checkpoint(
        model_dir, root, episodes="all", stride=5, plot_dir=tmp_path / "plots"
    )
    assert res["episodes_trained_on"] is None  # a checkpoint without a split record
    assert (
        res["horizon"] == deploy_kit.HORIZON and res["frames"] == 6
    )  # frames 0, 5, 10 of 2 episodes
    # recorded chunks are the dataset's next H actions, padded past the episode end
    from dexroam_train.core.action_space import ActionSpace

    rec = ActionSpace().encode(eps[0], dtype=np.float32)
    first = np.flatnonzero(res["episode_of_chunk"] == 0)
    assert np.allclose(res["target"][first[1]], rec[5 : 5 + deploy_kit.HORIZON], atol=1e-6)
    assert res["is_pad"][first[2]].tolist() == [False] * 4  # frames 10..13 exist
    expected = off.chunk_errors(res["pred"], res["target"], res["is_pad"])
    for k, v in res["per_step"].items():
        assert v.shape == (deploy_kit.HORIZON,) and np.allclose(v, expected[k])
    assert len(res["plots"]) == 2 and all((tmp_path / "plots").glob("*.png"))
    with pytest.raises(ValueError, match=r"horizon=9: expected 1\.\.\d+ .*chunk"):
        off.evaluate_checkpoint(model_dir, root, "all", horizon=9, stride=5)  # past the chunk
    # the default is the run's held-out episodes: without a split record, an explicit choice
    with pytest.raises(
        FileNotFoundError, match="dexroam_split.json: no split record.*episodes=all"
    ):
        off.evaluate_checkpoint(model_dir, root, stride=5)
    # the same through the CLI: table printed, json + plots written
    from dexroam_train import evaluate

    out = tmp_path / "cli"
    assert (
        evaluate.main(
            [
                "offline",
                f"checkpoint={model_dir}",
                f"dataset={root}",
                "stride=7",
                "episodes=[1]",
                f"out_dir={out}",
            ]
        )
        == 0
    )
    res_cli = __import__("json").loads((out / "offline.json").read_text())
    assert res_cli["episodes"] == [1] and res_cli["frames"] == 2
    assert (out / "offline.md").read_text().startswith("| metric | unit | step 1 |")
    assert (out / "offline_episode_1.png").exists()
    chunks = np.load(out / "offline_chunks.npz")
    assert (
        chunks["pred"].shape == (2, deploy_kit.HORIZON, layout.ACTION_DIM) and "pred" not in res_cli
    )

    # the default (episodes=val): the episodes the run held out, from the split record the
    # trainer saves with each checkpoint; the report says which episodes the weights saw
    import shutil

    from dexroam_train.core.split_record import SplitRecord, write_split

    copy = tmp_path / "ckpt"
    shutil.copytree(model_dir, copy)
    write_split(copy, SplitRecord((str(root.resolve()),), {"robot": ((0, 0),)}, ((0, 1),)))
    assert off.held_out_episodes(copy, root) == [1]
    res_val = off.evaluate_checkpoint(copy, root, stride=5)
    assert set(res_val["episode_of_chunk"].tolist()) == {1}
    assert res_val["episodes_chosen"] == "held out by the training run"
    assert res_val["episodes_trained_on"] == []
    res_all = off.evaluate_checkpoint(copy, root, episodes="all", stride=5)
    assert res_all["episodes"] == [0, 1] and res_all["episodes_trained_on"] == [0]
    with pytest.raises(ValueError, match="episodes=\\[7\\]: not in"):
        off.evaluate_checkpoint(copy, root, episodes=[7], stride=5)
    other = tmp_path / "other_dataset"
    with pytest.raises(ValueError, match="held out no episodes of"):
        off.held_out_episodes(copy, other)


def test_offline_evaluation_takes_the_policys_recorded_mode(held_out, deploy_kit):
    """The mode is the checkpoint's config.json `action_mode`; a dataset of the other mode, or an
    explicit mode contradicting the checkpoint's, is refused before any prediction."""
    from dexroam_train.policies.bundle import BundleError

    _, root = held_out  # relative actions
    model_dir = next(
        deploy_kit.checkpoint("dexroam_pi05", "absolute")["run_dir"].rglob("pretrained_model")
    )
    with pytest.raises(ValueError, match="dataset's actions are relative, the policy's absolute"):
        off.evaluate_checkpoint(model_dir, root, "all", stride=7)
    with pytest.raises(BundleError, match="records action_mode 'absolute', not 'relative'"):
        off.evaluate_checkpoint(model_dir, root, "all", stride=7, action_mode="relative")
