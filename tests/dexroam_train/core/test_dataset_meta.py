"""The read side of converted datasets (`dexroam_train.core.dataset_meta`): every episode's source comes
from LeRobot's own columns, so it survives LeRobot's dataset tools (merge, delete, split), and
training on the edited datasets uses the right episodes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dexroam_train.core.dataset_meta import DatasetMetadataError, DexroamDatasetMetadata
from dexroam_train.training import mixture


@pytest.fixture(scope="module")
def merged(tmp_path_factory, make_dataset):
    from lerobot.datasets.dataset_tools import merge_datasets
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    base = tmp_path_factory.mktemp("tools")
    robot = make_dataset(base / "robot", ["robot"] * 2, length=8, seed=1)
    human = make_dataset(base / "human", ["human"] * 2, length=8, seed=2)
    parts = [
        LeRobotDataset(f"local/{p.name}", root=p, video_backend="pyav") for p in (robot, human)
    ]
    merge_datasets(parts, output_repo_id="local/merged", output_dir=base / "merged")
    # LeRobot's tools do not copy this project's files; nothing below may need them
    assert not (base / "merged" / "meta" / "dexroam_episodes.jsonl").exists()
    return base / "merged"


def test_sources_after_lerobot_merge(merged):
    meta = DexroamDatasetMetadata(merged)
    assert meta.episodes_by_source() == {"robot": [0, 1], "human": [2, 3]}
    assert {e.source_origin for e in meta.episodes} == {"episodes column"}
    assert meta.fps == 30 and meta.tasks == ["pick the can"]
    # listed as robot data only: the human episodes are not trained as robot ones
    catalog = mixture.build_catalog({"robot": [merged]}, horizon=4)
    assert [e.episode_index for e in catalog.of("robot")] == [0, 1] and not catalog.of("human")
    both = mixture.build_catalog({}, mixed_roots=[merged], horizon=4)
    assert [e.episode_index for e in both.of("human")] == [2, 3]


def test_sources_after_lerobot_delete_and_split(merged, tmp_path):
    from lerobot.datasets.dataset_tools import delete_episodes, split_dataset
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    src = LeRobotDataset("local/merged", root=merged, video_backend="pyav")
    deleted = tmp_path / "deleted"
    delete_episodes(src, [0], output_dir=deleted, repo_id="local/deleted")
    meta = DexroamDatasetMetadata(deleted)
    # delete rebuilds meta/episodes without extra columns; the frames still say their source
    assert meta.episodes_by_source() == {"robot": [0], "human": [1, 2]}
    assert {e.source_origin for e in meta.episodes} == {"frame feature"}

    parts = split_dataset(src, splits={"a": [0, 2], "b": [1, 3]}, output_dir=tmp_path / "split")
    for name, expected in (
        ("a", {"robot": [0], "human": [1]}),
        ("b", {"robot": [0], "human": [1]}),
    ):
        assert DexroamDatasetMetadata(parts[name].root).episodes_by_source() == expected


def test_untagged_dataset_needs_to_be_listed_under_a_source(tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = tmp_path / "plain"
    ds = LeRobotDataset.create(
        "local/plain",
        fps=30,
        root=root,
        use_videos=False,
        features={
            "observation.state": {"dtype": "float32", "shape": (53,), "names": None},
            "action": {"dtype": "float32", "shape": (56,), "names": None},
        },
    )
    for _ in range(3):
        ds.add_frame(
            {
                "observation.state": np.zeros(53, np.float32),
                "action": np.zeros(56, np.float32),
                "task": "t",
            }
        )
    ds.save_episode()
    ds.finalize()
    with pytest.raises(DatasetMetadataError, match=r"episode 0 has no source.*data.robot.roots"):
        DexroamDatasetMetadata(root).episodes
    listed = DexroamDatasetMetadata(root, default_source="robot")
    assert listed.episodes_by_source() == {"robot": [0], "human": []}
    assert listed.episodes[0].source_origin == "listed" and listed.action_mode is None


def test_robot_only_training_on_a_merged_dataset_uses_its_robot_episodes(
    merged, tmp_path, compose_train
):
    """Training, then evaluation, on what LeRobot's merge wrote."""
    from dexroam_train.eval import offline
    from dexroam_train.eval.dataset_io import load_episodes
    from dexroam_train.training.recipes import run

    out = tmp_path / "run"
    run(
        compose_train(
            [
                "policy=pi05_tiny",
                "recipe=robot_only",
                f"data.robot.roots=[{merged}]",
                "train.steps=1",
                "data.robot.num_val_episodes=1",
                "policy.chunk_size=4",
                "train.batch_size=2",
                "validation.max_batches=1",
                "validation.batch_size=2",
                "wandb.mode=disabled",
                "train.progress=false",
                f"output_dir={out}",
                f"pretrain.cache_dir={tmp_path / 'cache'}",
            ]
        )
    )
    split = json.loads((out / "split.json").read_text())
    used = {int(k.split(":")[1]) for k in split["train"]["robot"] + split["val"]}
    assert used == {0, 1}  # the merged dataset's robot episodes only
    # offline evaluation on the run's own held-out episode of the merged dataset
    held_out = [int(k.split(":")[1]) for k in split["val"]]
    result = offline.evaluate_checkpoint(out / "checkpoints" / "last", merged, episodes="val")
    assert sorted(set(result["episode_of_chunk"].tolist())) == held_out
    # the distribution / smoothness evaluations read its sources from the same columns
    human, _ = load_episodes(merged, sources=("human",))
    robot, _ = load_episodes(merged, sources=("robot",))
    assert [(e.index, e.source) for e in human] == [(2, "human"), (3, "human")]
    assert [(e.index, e.source) for e in robot] == [(0, "robot"), (1, "robot")]
