"""Shared policy pieces: normalization, tokenizer, vision inputs, flow matching, key-map loader."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from lerobot.configs.types import FeatureType, NormalizationMode, PolicyFeature
from lerobot.processor import PolicyProcessorPipeline
from lerobot.processor.converters import policy_action_to_transition, transition_to_policy_action
from torch import nn

from dexroam_train.core import layout
from dexroam_train.policies.common import flow_matching as fm
from dexroam_train.policies.common import normalization as nz
from dexroam_train.policies.common import pretrained, tokenizer, vision


def _stats(rng: np.random.Generator, dim: int, shift: float = 0.0, n: int = 500) -> dict:
    x = rng.normal(shift, 1.0 + shift, size=(n, dim)).astype(np.float32)
    return {
        "min": x.min(0),
        "max": x.max(0),
        "mean": x.mean(0),
        "std": x.std(0),
        "q01": np.quantile(x, 0.01, axis=0),
        "q99": np.quantile(x, 0.99, axis=0),
        "count": np.array([n]),
    }


def _lerobot_stats(seed: int = 0, shift: float = 0.0) -> dict:
    rng = np.random.default_rng(seed)
    return {
        layout.STATE_KEY: _stats(rng, layout.STATE_DIM, shift),
        layout.ACTION_KEY: _stats(rng, layout.ACTION_DIM, shift),
    }


@pytest.mark.parametrize("mode", ["MEAN_STD", "MIN_MAX", "QUANTILES"])
def test_normalize_round_trip_and_known_values(mode: str) -> None:
    stats = _lerobot_stats()
    norm = nz.Normalizer({layout.STATE_KEY: mode, layout.ACTION_KEY: mode}, stats)
    x = torch.randn(4, 32, layout.ACTION_DIM)
    y = norm.normalize(layout.ACTION_KEY, x)
    torch.testing.assert_close(norm.unnormalize(layout.ACTION_KEY, y), x, atol=1e-5, rtol=1e-5)
    st = {k: torch.as_tensor(v) for k, v in stats[layout.ACTION_KEY].items()}
    if mode == "MEAN_STD":
        expected = (x - st["mean"]) / (st["std"] + 1e-8)
    else:
        lo, hi = (st["min"], st["max"]) if mode == "MIN_MAX" else (st["q01"], st["q99"])
        expected = 2 * (x - lo) / (hi - lo) - 1
        # the bounds map to -1 and +1
        torch.testing.assert_close(
            norm.normalize(layout.ACTION_KEY, lo[None]), -torch.ones(1, layout.ACTION_DIM)
        )
        torch.testing.assert_close(
            norm.normalize(layout.ACTION_KEY, hi[None]), torch.ones(1, layout.ACTION_DIM)
        )
    torch.testing.assert_close(y, expected, atol=1e-4, rtol=1e-4)


@pytest.mark.parametrize(
    ("mode", "lo_name", "hi_name"),
    [("MIN_MAX", "min", "max"), ("QUANTILES", "q01", "q99"), ("MEAN_STD", "mean", "std")],
)
def test_constant_dimension_keeps_its_units(mode: str, lo_name: str, hi_name: str) -> None:
    """A dim that never moved in the data (min == max, q01 == q99, std == 0) maps its constant to
    0 and a value off it by its plain difference, not by 1e8 (base/head dims in some tasks)."""
    stats = _lerobot_stats()
    st = stats[layout.STATE_KEY]
    st[lo_name][3] = 0.5
    st[hi_name][3] = 0.0 if mode == "MEAN_STD" else 0.5
    norm = nz.Normalizer({layout.STATE_KEY: mode}, stats)
    x = torch.full((2, layout.STATE_DIM), 0.5)
    x[1, 3] = 0.51
    y = norm.normalize(layout.STATE_KEY, x)
    assert y[0, 3].abs() < 1e-6 and torch.isclose(y[1, 3], torch.tensor(0.01), atol=1e-6)
    torch.testing.assert_close(norm.unnormalize(layout.STATE_KEY, y), x)
    # the other dims are untouched by the fix
    ref = nz.Normalizer({layout.STATE_KEY: mode}, _lerobot_stats())
    torch.testing.assert_close(y[:, :3], ref.normalize(layout.STATE_KEY, x)[:, :3])


def test_per_source_selection_by_source_id() -> None:
    robot, human = _lerobot_stats(0), _lerobot_stats(1, shift=3.0)
    norm = nz.Normalizer(
        {layout.ACTION_KEY: "QUANTILES"}, {"robot": robot, "human": human}, per_source=True
    )
    only_robot = nz.Normalizer({layout.ACTION_KEY: "QUANTILES"}, robot)
    only_human = nz.Normalizer({layout.ACTION_KEY: "QUANTILES"}, human)
    x = torch.randn(3, 5, layout.ACTION_DIM)
    sid = torch.tensor([0, 1, 0])
    y = norm.normalize(layout.ACTION_KEY, x, sid)
    torch.testing.assert_close(y[0], only_robot.normalize(layout.ACTION_KEY, x[0]))
    torch.testing.assert_close(y[1], only_human.normalize(layout.ACTION_KEY, x[1]))
    torch.testing.assert_close(norm.unnormalize(layout.ACTION_KEY, y, sid), x, atol=1e-5, rtol=1e-5)
    # no source_id -> robot
    torch.testing.assert_close(
        norm.normalize(layout.ACTION_KEY, x), only_robot.normalize(layout.ACTION_KEY, x)
    )
    with pytest.raises(ValueError, match="out of range"):
        norm.normalize(layout.ACTION_KEY, x, torch.tensor([0, 2, 0]))


def test_pooled_from_per_source_stats_uses_counts() -> None:
    robot, human = _lerobot_stats(0), _lerobot_stats(1, shift=3.0)
    norm = nz.Normalizer(
        {layout.ACTION_KEY: "MEAN_STD"}, {"robot": robot, "human": human}, per_source=False
    )
    mean = (robot[layout.ACTION_KEY]["mean"] + human[layout.ACTION_KEY]["mean"]) / 2  # equal counts
    torch.testing.assert_close(
        norm.offset[layout.ACTION_KEY][0], torch.as_tensor(mean), atol=1e-5, rtol=1e-5
    )


def test_missing_stat_names_feature_and_stat() -> None:
    stats = _lerobot_stats()
    del stats[layout.STATE_KEY]["q99"]
    with pytest.raises(KeyError, match=r"q99.*observation.state"):
        nz.Normalizer({layout.STATE_KEY: "QUANTILES"}, stats)


def test_processor_steps_save_load_round_trip(tmp_path) -> None:
    features = {
        layout.STATE_KEY: PolicyFeature(FeatureType.STATE, (layout.STATE_DIM,)),
        layout.IMAGE_KEYS[0]: PolicyFeature(FeatureType.VISUAL, (3, 48, 64)),
        layout.ACTION_KEY: PolicyFeature(FeatureType.ACTION, (layout.ACTION_DIM,)),
    }
    norm_map = {
        "STATE": NormalizationMode.MIN_MAX,
        "ACTION": NormalizationMode.MIN_MAX,
        "VISUAL": "IDENTITY",
    }
    stats = {"robot": _lerobot_stats(0), "human": _lerobot_stats(1, 2.0)}
    pre, post = nz.make_normalizer_steps(features, norm_map, stats, per_source=True)
    assert layout.IMAGE_KEYS[0] not in pre.normalizer.modes
    pipe = PolicyProcessorPipeline(
        steps=[post],
        name="post",
        to_transition=policy_action_to_transition,
        to_output=transition_to_policy_action,
    )
    pipe.save_pretrained(tmp_path)
    loaded = PolicyProcessorPipeline.from_pretrained(
        tmp_path,
        config_filename="post.json",
        to_transition=policy_action_to_transition,
        to_output=transition_to_policy_action,
    )
    a = torch.rand(2, 4, layout.ACTION_DIM) * 2 - 1
    torch.testing.assert_close(loaded(a), pipe(a))
    # the postprocessor unnormalizes with the robot stats
    robot_only = nz.Normalizer({layout.ACTION_KEY: "MIN_MAX"}, stats["robot"])
    torch.testing.assert_close(loaded(a), robot_only.unnormalize(layout.ACTION_KEY, a))


def test_tiny_tokenizer_deterministic_and_save_load(tmp_path) -> None:
    a, b = tokenizer.build_tiny_tokenizer(), tokenizer.build_tiny_tokenizer()
    text = "Task: pick up the red cup, State: 12 200 7;\nAction: "
    assert a(text).input_ids == b(text).input_ids
    assert a.decode(a(text).input_ids) == text  # byte-level: lossless
    assert (
        a.pad_token_id is not None
        and a.convert_tokens_to_ids(tokenizer.IMAGE_PAD) != a.unk_token_id
    )
    a.save_pretrained(tmp_path / "tok")
    c = tokenizer.load_tokenizer(str(tmp_path / "tok"))
    assert c(text).input_ids == a(text).input_ids
    with pytest.raises(FileNotFoundError, match="local directory"):
        tokenizer.load_tokenizer("google/paligemma-3b-pt-224")


def test_letterbox_keeps_aspect_and_pads() -> None:
    img = torch.ones(2, 3, 48, 64)  # 4:3 like 640x480
    out = vision.letterbox(img, 64, 64)
    assert out.shape == (2, 3, 64, 64)
    # 64x48 content centred: rows 8..55 are image, the rest black padding
    assert (
        out[:, :, 8:56].min() > 0.99
        and out[:, :, :8].abs().max() == 0
        and out[:, :, 56:].abs().max() == 0
    )
    batch = {k: torch.rand(2, 3, 48, 64) for k in layout.IMAGE_KEYS}
    views = vision.prepare_views(batch, (32, 32), "minus_one_one")
    assert views.shape == (2, 2, 3, 32, 32) and views.min() >= -1 and views.max() <= 1
    inet = vision.normalize_image(torch.full((1, 3, 2, 2), 0.485), "imagenet")
    assert inet[0, 0].abs().max() < 1e-6


def test_patchify_matches_transformers_qwen2vl_processor() -> None:
    from transformers.models.qwen2_vl.image_processing_qwen2_vl_fast import (
        Qwen2VLImageProcessorFast,
    )

    proc = Qwen2VLImageProcessorFast(
        patch_size=8,
        temporal_patch_size=2,
        merge_size=2,
        image_mean=[0.5] * 3,
        image_std=[0.5] * 3,
        min_pixels=32 * 32,
        max_pixels=32 * 32 * 4,
    )
    img = torch.rand(1, 3, 32, 32)
    ref = proc(images=[img[0]], do_resize=False, do_rescale=False, return_tensors="pt")
    flat, grid = vision.patchify_qwen_vl(img * 2 - 1, 8, 2, 2)
    torch.testing.assert_close(grid, ref["image_grid_thw"])
    torch.testing.assert_close(flat, ref["pixel_values"], atol=1e-5, rtol=1e-5)


def test_flow_matching_time_and_path() -> None:
    g = torch.Generator().manual_seed(0)
    t = fm.sample_time_pi05(20000, generator=g)
    assert t.min() >= 0.001 and t.max() <= 1.0
    assert abs(t.mean().item() - (0.6 * 0.999 + 0.001)) < 0.01  # E[Beta(1.5, 1)] = 0.6
    # GR00T N1.7: tau = (1 - u) * s in [0, 0.999] (t = 1 - tau in [0.001, 1]); N1.5: tau = (s - u) / s
    t7 = fm.sample_time_groot(20000, generator=torch.Generator().manual_seed(0))
    assert t7.min() >= 0.001 - 1e-7 and t7.max() <= 1.0
    assert abs((1 - t7).mean().item() - 0.4 * 0.999) < 0.01
    t5 = fm.sample_time_groot(20000, generator=torch.Generator().manual_seed(0), formula="n1d5")
    assert t5.max() > 1.0 and t5.min() >= 0.0  # tau reaches (s - 1) / s < 0: the N1.5 range
    torch.testing.assert_close(
        1 - t5, (0.999 - (1 - (1 - t7) / 0.999)) / 0.999
    )  # same u, other map
    with pytest.raises(ValueError, match="n1d9"):
        fm.sample_time_groot(3, formula="n1d9")
    torch.testing.assert_close(
        fm.sample_time_pi05(5, generator=torch.Generator().manual_seed(3)),
        fm.sample_time_pi05(5, generator=torch.Generator().manual_seed(3)),
    )
    a, n = torch.randn(2, 4, 3), torch.randn(2, 4, 3)
    torch.testing.assert_close(fm.make_noisy_actions(a, n, torch.ones(2)), n)
    torch.testing.assert_close(fm.make_noisy_actions(a, n, torch.zeros(2)), a)
    # the exact velocity field of the straight path integrates noise back to the action
    x0 = fm.euler_integrate(lambda x, t: fm.velocity_target(a, n), n, num_steps=4)
    torch.testing.assert_close(x0, a)


def test_masked_mse_ignores_padded_steps() -> None:
    pred, target = torch.zeros(1, 4, 2), torch.zeros(1, 4, 2)
    target[0, 3] = 100.0
    pad = torch.tensor([[False, False, False, True]])
    loss, _ = fm.masked_mse(pred, target, pad)
    assert loss.item() == 0.0
    loss, _ = fm.masked_mse(pred, target, None)
    assert loss.item() == pytest.approx(100.0**2 * 2 / 8)


def test_key_map_report_buckets() -> None:
    model = nn.ModuleDict({"enc": nn.Linear(4, 8), "dec": nn.Linear(8, 56)})
    source = {
        "backbone.enc.weight": torch.randn(8, 4),
        "backbone.enc.bias": torch.randn(8),
        "head.dec.weight": torch.randn(32, 8),  # shape differs -> re-initialized
        "head.dec.bias": torch.randn(32),
        "extra.thing": torch.randn(3),  # no rule -> unused
        "dropme": torch.randn(1),
    }
    rules = [
        (r"backbone\.(\w+)\.(weight|bias)", r"\1.\2"),
        (r"head\.dec\.(.*)", r"dec.\1"),
        (r"dropme", None),
    ]
    before = model["dec"].weight.detach().clone()
    rep = pretrained.load_with_key_map(model, source, rules)
    assert rep.loaded == ["enc.bias", "enc.weight"]
    assert {k for k, _, _ in rep.reinitialized} == {"dec.weight", "dec.bias"}
    assert sorted(rep.unused) == ["dropme", "extra.thing"]
    assert rep.missing == []
    torch.testing.assert_close(model["enc"].weight, source["backbone.enc.weight"])
    torch.testing.assert_close(model["dec"].weight, before)
    assert "2 re-initialized" in rep.summary()


def test_factory_dispatches_on_type() -> None:
    from dexroam_train.policies import factory

    assert {"dexroam_groot", "dexroam_pi05"} <= set(factory.known_policy_types())
    assert factory.get_policy_class("dexroam_groot").__name__ == "DexroamGrootPolicy"
    assert (
        factory.get_processor_factory("dexroam_pi05").__name__
        == "make_dexroam_pi05_pre_post_processors"
    )
    with pytest.raises(ValueError, match="unknown policy type"):
        factory.get_policy_class("act")


@pytest.mark.parametrize("policy_type", ["dexroam_pi05", "dexroam_groot"])
def test_stock_lerobot_construction_takes_the_datasets_recorded_action_mode(
    tmp_path, policy_type, make_dataset, deploy_kit
):
    """lerobot's make_policy passes the dataset's LeRobotDatasetMetadata to the policy: the mode
    our converter recorded beside it lands in the typed config field (and so in config.json)."""
    import json

    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    from dexroam_train.policies.factory import get_policy_class

    root = make_dataset(tmp_path / "abs", ["robot"], length=6, action_mode="absolute")
    meta = LeRobotDatasetMetadata("test/abs", root=root)
    config = deploy_kit.tiny_config(policy_type)
    assert config.action_mode == "relative"  # the field's default
    policy = get_policy_class(policy_type)(config, dataset_meta=meta)
    assert policy.config.action_mode == "absolute"
    (tmp_path / "ckpt").mkdir()
    policy.config._save_pretrained(tmp_path / "ckpt")
    saved = json.loads((tmp_path / "ckpt" / "config.json").read_text())
    assert saved["action_mode"] == "absolute"
