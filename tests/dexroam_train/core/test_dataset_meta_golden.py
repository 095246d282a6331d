"""Golden input and output of the one reader of converted datasets: a mixed robot + human
dataset written by the converter before `dexroam_train.core.dataset_meta` existed (and before the
writer added the per-frame `dexroam.source_id` feature), with the episodes that version's
trainer catalog read from it (tests/fixtures/golden/mixed_dataset_v0*). Today's reader, catalog
and preflight must read the same episodes from it, so datasets converted then still train."""

from __future__ import annotations

import json
import shutil

import pytest

from dexroam_train.core.dataset_meta import DexroamDatasetMetadata
from dexroam_train.training import mixture
from dexroam_train.training.preflight import check_datasets


@pytest.fixture(scope="module")
def old_dataset(fixtures_dir, tmp_path_factory):
    root = tmp_path_factory.mktemp("golden") / "mixed_dataset_v0"
    shutil.copytree(fixtures_dir / "golden" / "mixed_dataset_v0", root)
    recorded = json.loads((fixtures_dir / "golden" / "mixed_dataset_v0_catalog.json").read_text())
    return root, recorded


def _rows(episodes) -> list[tuple[int, str, str, int]]:
    return [(e["episode_index"], e["source"], e["task"], e["length"]) for e in episodes]


def test_the_reader_finds_the_recorded_episodes(old_dataset):
    root, recorded = old_dataset
    meta = DexroamDatasetMetadata(root)
    assert "dexroam.source_id" not in meta.features  # written before the per-frame feature
    found = {s: [] for s in recorded}
    for e in meta.episodes:
        found[e.source].append((e.index, e.source, e.task, e.stop - e.start))
        assert e.source_origin == "episodes column"  # LeRobot's own meta/episodes column
    assert found == {s: _rows(eps) for s, eps in recorded.items()}
    assert meta.action_space.mode == "relative" and meta.fps == 30
    assert sorted(meta.tasks) == ["open the drawer", "pick the can"]


def test_the_catalog_and_preflight_read_it_as_before(old_dataset):
    root, recorded = old_dataset
    catalog = mixture.build_catalog({}, mixed_roots=[root], horizon=4)
    for source, episodes in recorded.items():
        got = [(e.episode_index, e.source, e.task, e.stop - e.start) for e in catalog.of(source)]
        assert got == _rows(episodes)
    assert (
        check_datasets(
            {},
            mixed_roots=[root],
            num_val_episodes=1,
            weights={"stage2": {"robot": 1.0, "human": 1.0}},
        )
        == []
    )
