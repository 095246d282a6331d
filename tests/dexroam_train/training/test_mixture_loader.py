"""Mixture loader: budgets, validation split, weights, resumable stream, pad masks, stats."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from dexroam_train.core import layout
from dexroam_train.training import mixture

H = 6
LEN = 10


@pytest.fixture(scope="module")
def mixed_root(tmp_path_factory, make_dataset) -> Path:
    root = tmp_path_factory.mktemp("mix") / "ds"
    return make_dataset(root, ["robot"] * 6 + ["human"] * 4, length=LEN)


@pytest.fixture(scope="module")
def catalog(mixed_root):
    return mixture.build_catalog({}, mixed_roots=[mixed_root], horizon=H)


def test_catalog_splits_one_dataset_by_source_tag(catalog):
    assert [e.episode_index for e in catalog.of("robot")] == [0, 1, 2, 3, 4, 5]
    assert [e.episode_index for e in catalog.of("human")] == [6, 7, 8, 9]
    assert all(e.length == LEN for e in catalog.of("robot"))


def test_budgets_deterministic_nested_and_val_held_out(catalog):
    def train(n, seed):
        return [
            e.key for e in mixture.split_episodes(catalog, {"robot": n}, 2, 0, seed).train["robot"]
        ]

    val = [e.key for e in mixture.split_episodes(catalog, {"robot": 1}, 2, 0, 0).val]
    assert len(val) == 2
    for n in (0, 1, 2, 4):
        sp = mixture.split_episodes(catalog, {"robot": n}, 2, 0, 0)
        assert [e.key for e in sp.val] == val  # the validation set does not depend on the budget
        assert not set(val) & {e.key for e in sp.train["robot"]}
        assert len(sp.train["robot"]) == n
    assert train(2, 0) == train(2, 0)  # same seed, same episodes
    assert set(train(1, 0)) <= set(train(2, 0)) <= set(train(4, 0))  # nested budgets
    assert len({tuple(train(2, s)) for s in range(8)}) > 1  # the seed matters
    with pytest.raises(ValueError, match="data.robot.num_episodes=5"):
        mixture.split_episodes(catalog, {"robot": 5}, 2, 0, 0)


def test_budgets_per_task(tmp_path, make_dataset):
    """budget_per_task: every count applies to each task (the paper's 50 human demos per task)."""
    roots = {
        task: make_dataset(
            tmp_path / task.replace(" ", "_"),
            ["robot"] * 4 + ["human"] * 3,
            length=LEN,
            task=task,
            seed=i,
        )
        for i, task in enumerate(["pour water", "throw trash"])
    }
    cat = mixture.build_catalog({}, mixed_roots=list(roots.values()), horizon=H)

    def tasks(eps):
        return sorted(e.task for e in eps)

    sp = mixture.split_episodes(cat, {"robot": 2, "human": 1}, 1, 0, 0, per_task=True)
    assert tasks(sp.val) == ["pour water", "throw trash"]  # one held-out robot demo per task
    assert tasks(sp.train["robot"]) == ["pour water"] * 2 + ["throw trash"] * 2
    assert tasks(sp.train["human"]) == ["pour water", "throw trash"]
    assert not {e.key for e in sp.val} & {e.key for e in sp.train["robot"]}
    bigger = mixture.split_episodes(cat, {"robot": 3, "human": 2}, 1, 0, 0, per_task=True)
    assert {e.key for e in sp.train["robot"]} <= {
        e.key for e in bigger.train["robot"]
    }  # nested per task
    assert [e.key for e in bigger.val] == [e.key for e in sp.val]
    with pytest.raises(
        ValueError, match=r"data.human.num_episodes \(task 'pour water'\)=4 but only 3"
    ):
        mixture.split_episodes(cat, {"human": 4}, 1, 0, 0, per_task=True)
    # without it the count is over all tasks
    flat = mixture.split_episodes(cat, {"robot": 2}, 1, 0, 0)
    assert len(flat.train["robot"]) == 2 and len(flat.val) == 1


def test_sampler_weights_episodes_resume_and_ranks(catalog):
    ds = mixture.MixtureDataset(catalog)
    sp = mixture.split_episodes(catalog, {"robot": 3, "human": None}, 2, 0, 0)
    frames = {s: ds.global_indices(e) for s, e in sp.train.items()}
    sampler = mixture.MixtureSampler(frames, {"robot": 0.8, "human": 0.2}, seed=3)
    stream = list(itertools.islice(iter(sampler), 5000))
    human = set(frames["human"].tolist())
    robot = set(frames["robot"].tolist())
    assert set(stream) <= human | robot  # never a validation or out-of-budget frame
    assert abs(np.mean([i in robot for i in stream]) - 0.8) < 0.03
    assert len(robot & set(stream[:2000])) == len(robot)  # epochs cover every robot frame
    # resumable: starting at position k reproduces the tail (also across the 8192 block boundary)
    sampler.start = 1234
    assert list(itertools.islice(iter(sampler), 500)) == stream[1234:1734]
    sampler.start = 0
    full = list(itertools.islice(sampler.stream(8000), 400))
    assert full == list(
        itertools.islice(
            mixture.MixtureSampler(frames, {"robot": 0.8, "human": 0.2}, 3).stream(0), 8000, 8400
        )
    )
    # DDP ranks take interleaved positions of the one global stream
    r0 = mixture.MixtureSampler(frames, {"robot": 0.8, "human": 0.2}, 3, rank=0, world_size=2)
    r1 = mixture.MixtureSampler(frames, {"robot": 0.8, "human": 0.2}, 3, rank=1, world_size=2)
    assert list(itertools.islice(iter(r0), 100)) == stream[0:200:2]
    assert list(itertools.islice(iter(r1), 100)) == stream[1:200:2]
    state = sampler.state_dict(640)
    other = mixture.MixtureSampler(frames, {"robot": 0.8, "human": 0.2}, seed=3)
    other.load_state_dict(json.loads(json.dumps(state)))
    assert other.start == 640
    with pytest.raises(ValueError, match="seed"):
        mixture.MixtureSampler(frames, {"robot": 0.8, "human": 0.2}, seed=4).load_state_dict(state)
    with pytest.raises(ValueError, match="mixture weights"):  # changed weights: another data stream
        mixture.MixtureSampler(frames, {"robot": 0.5, "human": 0.5}, seed=3).load_state_dict(state)


def test_batch_contract_and_pad_masks(catalog):
    ds = mixture.MixtureDataset(catalog)
    robot_ep = catalog.of("robot")[1]
    human_ep = catalog.of("human")[0]
    # a window starting 2 frames before the episode end: 2 real steps, H-2 padded
    idx = [int(ds.offsets[0]) + robot_ep.stop - 2, int(ds.offsets[0]) + human_ep.start]
    loader = mixture.make_val_loader(ds, idx, batch_size=2)
    batch = next(iter(loader))
    for key in layout.IMAGE_KEYS:
        assert batch[key].shape == (2, 3, 48, 64) and batch[key].dtype == torch.float32
        assert 0.0 <= float(batch[key].min()) and float(batch[key].max()) <= 1.0
    assert batch[layout.STATE_KEY].shape == (2, layout.STATE_DIM)
    assert batch[layout.ACTION_KEY].shape == (2, H, layout.ACTION_DIM)
    assert batch["action_is_pad"].dtype == torch.bool
    assert batch["action_is_pad"][0].tolist() == [False, False] + [True] * (H - 2)
    assert not batch["action_is_pad"][1].any()
    assert batch[layout.SOURCE_ID_KEY].dtype == torch.int64
    assert batch[layout.SOURCE_ID_KEY].tolist() == [
        layout.source_id("robot"),
        layout.source_id("human"),
    ]
    assert batch["task"] == ["pick the can", "pick the can"]
    # padded steps repeat the episode's last action (LeRobot clamps the query index)
    assert torch.equal(batch[layout.ACTION_KEY][0, -1], batch[layout.ACTION_KEY][0, 1])


def test_stats_per_source_pooled_and_training_episodes_only(catalog, mixed_root):
    sp = mixture.split_episodes(catalog, {"robot": 2, "human": None}, 2, 0, 0)
    per = mixture.training_stats(catalog, sp, "per_source")
    assert set(per) == {"robot", "human"}
    import pandas as pd

    df = pd.concat(pd.read_parquet(p) for p in sorted((mixed_root / "data").rglob("*.parquet")))
    for source in ("robot", "human"):
        eps = {e.episode_index for e in sp.train[source]}
        actions = np.stack(df[df["episode_index"].isin(eps)]["action"].to_numpy())
        np.testing.assert_allclose(
            per[source]["action"]["mean"], actions.mean(0), rtol=1e-5, atol=1e-5
        )
        assert int(per[source]["action"]["count"][0]) == len(actions)
        # quantiles of the training frames themselves (openpi), not averages of per-episode ones
        for name, q in (("q01", 0.01), ("q50", 0.5), ("q99", 0.99)):
            np.testing.assert_allclose(
                per[source]["action"][name], np.quantile(actions, q, axis=0), rtol=1e-6, atol=1e-6
            )
        states = np.stack(df[df["episode_index"].isin(eps)]["observation.state"].to_numpy())
        np.testing.assert_allclose(
            per[source]["observation.state"]["q01"],
            np.quantile(states, 0.01, axis=0),
            rtol=1e-6,
            atol=1e-6,
        )
    pooled = mixture.training_stats(catalog, sp, "pooled")
    train_eps = {e.episode_index for es in sp.train.values() for e in es}
    all_train = np.stack(df[df["episode_index"].isin(train_eps)]["action"].to_numpy())
    np.testing.assert_allclose(
        pooled["action"]["q99"], np.quantile(all_train, 0.99, axis=0), rtol=1e-6, atol=1e-6
    )
    assert int(pooled["action"]["count"][0]) == sum(len(v) for v in sp.train.values()) * LEN
    # a source without training episodes borrows the other's stats (robot-only stage-1 style)
    human_only = mixture.Split(train={"human": sp.train["human"]}, val=sp.val)
    borrowed = mixture.training_stats(catalog, human_only, "per_source")
    np.testing.assert_allclose(
        borrowed["robot"]["action"]["mean"], borrowed["human"]["action"]["mean"]
    )


def test_separate_roots_and_errors(tmp_path, mixed_root, make_dataset):
    robot = make_dataset(tmp_path / "robot", ["robot"] * 2, length=8)
    cat = mixture.build_catalog({"robot": [robot], "human": [mixed_root]}, horizon=H)
    assert (
        len(cat.of("robot")) == 2 and len(cat.of("human")) == 4
    )  # mixed root: only its human episodes
    assert len(cat.datasets) == 2
    with pytest.raises(FileNotFoundError, match="meta/info.json"):
        mixture.build_catalog({"robot": [tmp_path / "nope"]}, horizon=H)
    with pytest.raises(ValueError, match="no training frames"):
        mixture.MixtureSampler({"robot": np.zeros(0, dtype=np.int64)}, {"robot": 1.0}, 0)


def test_item_cache_returns_the_read_items_and_respects_its_limit(catalog):
    """data.item_cache_mb: a kept item equals a fresh read key by key and bit for bit, a consumer
    adding a key does not change the kept item, and the cache stops adding at its limit."""
    plain = mixture.MixtureDataset(catalog)
    cached = mixture.MixtureDataset(catalog, item_cache_mb=64)
    indices = [0, 3, 3, 7, 0, 11]
    for i in indices:
        a, b = plain[i], cached[i]
        assert a.keys() == b.keys()
        for key, value in a.items():
            if torch.is_tensor(value):
                assert torch.equal(value, b[key]), key
            else:
                assert value == b[key], key
        b["added_by_consumer"] = 1
    assert (cached.cache.hits, cached.cache.misses) == (2, 4)
    assert "added_by_consumer" not in cached[3]

    first = mixture.ItemCache.item_bytes(plain[0])
    assert cached.cache.used_bytes == sum(
        mixture.ItemCache.item_bytes(plain[i]) for i in set(indices)
    )
    tiny = mixture.MixtureDataset(catalog, item_cache_mb=1)
    tiny.cache.limit_bytes = first + first // 2  # room for the first item only
    for i in indices:
        tiny[i]
    assert list(tiny.cache._items) == [0]  # the rest are read every time
    assert (tiny.cache.hits, tiny.cache.misses) == (1, 5)
    with pytest.raises(ValueError, match="data.item_cache_mb=-1"):
        mixture.MixtureDataset(catalog, item_cache_mb=-1)
