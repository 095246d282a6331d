"""End-to-end recipes with the real tiny policies: a Hydra multirun sweep (one- and two-stage
recipes, stage-1 reuse, not-applicable cell, report), and an in-process one-stage run with
gradient accumulation, bf16 autocast and offline wandb."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
from safetensors.torch import load_file

from dexroam_train.eval.action_errors import METRICS

TINY = [
    "policy.chunk_size=4",
    "train.batch_size=2",
    "validation.max_batches=1",
    "validation.batch_size=2",
    "train.progress=false",
    "data.robot.num_val_episodes=1",
]


@pytest.fixture(scope="module")
def roots(tmp_path_factory, make_dataset) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("recipes")
    return {
        "robot": make_dataset(base / "robot", ["robot"] * 3, length=8, seed=1),
        "human": make_dataset(base / "human", ["human"] * 2, length=8, seed=2),
    }


def test_sweep_two_stage_reuse_not_applicable_and_report(roots, tmp_path):
    sweep = tmp_path / "sweep"
    cache = tmp_path / "stage1_cache"
    cmd = [
        sys.executable,
        "-m",
        "dexroam_train",
        "-m",
        "policy=pi05_tiny",
        "recipe=robot_only,pretrain_cotrain_ft",
        "data.robot.num_episodes=0,2",
        f"data.robot.roots=[{roots['robot']}]",
        f"data.human.roots=[{roots['human']}]",
        "train.steps=2",
        "pretrain.steps=2",
        "validation.every=0",
        "wandb.mode=disabled",
        f"hydra.sweep.dir={sweep}",
        f"pretrain.cache_dir={cache}",
        *TINY,
    ]
    proc = subprocess.run(
        cmd,
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, "HF_HUB_OFFLINE": "1"},
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    results = {p.parent.name: json.loads(p.read_text()) for p in sweep.glob("*/results.json")}
    assert set(results) == {
        "0_robot_only_r0",
        "1_robot_only_r2",
        "2_pretrain_cotrain_ft_r0",
        "3_pretrain_cotrain_ft_r2",
    }
    na = results["0_robot_only_r0"]
    assert na["status"] == "not_applicable" and "0 robot episodes" in na["reason"]
    for name in ("1_robot_only_r2", "2_pretrain_cotrain_ft_r0", "3_pretrain_cotrain_ft_r2"):
        r = results[name]
        assert r["status"] == "ok"
        assert set(r["val"]) == set(METRICS) and all(math.isfinite(v) for v in r["val"].values())
    # one stage-1 checkpoint, trained by the first two-stage run and reused by the second
    s0, s2 = (
        results["2_pretrain_cotrain_ft_r0"]["stage1"],
        results["3_pretrain_cotrain_ft_r2"]["stage1"],
    )
    assert s0["key"] == s2["key"] and s0["reused"] is False and s2["reused"] is True
    assert len([p for p in cache.iterdir() if p.is_dir()]) == 1
    assert results["3_pretrain_cotrain_ft_r2"]["episodes"] == {"robot": 2, "human": 2, "val": 1}
    assert results["3_pretrain_cotrain_ft_r2"]["steps"] == 2  # same stage-2 budget as one-stage

    # LeRobot checkpoint layout with the `last` pointer
    run = sweep / "3_pretrain_cotrain_ft_r2"
    last = run / "checkpoints" / "last"
    assert last.is_symlink() and last.resolve().name == "000002"
    model = last / "pretrained_model"
    for f in (
        "config.json",
        "model.safetensors",
        "policy_preprocessor.json",
        "policy_postprocessor.json",
        "train_config.yaml",
    ):
        assert (model / f).is_file(), f
    assert json.loads((model / "config.json").read_text())["type"] == "dexroam_pi05"
    for f in (
        "optimizer_state.pt",
        "scheduler_state.json",
        "rng_state.pt",
        "sampler_state.json",
        "training_step.json",
    ):
        assert (last / "training_state" / f).is_file(), f
    assert json.loads((last / "training_state" / "sampler_state.json").read_text())["consumed"] == 4
    # stage 2 started from the stage-1 weights: they differ from a fresh init's only by training
    stage1 = load_file(str(Path(s2["checkpoint"]) / "pretrained_model" / "model.safetensors"))
    assert set(stage1) == set(load_file(str(model / "model.safetensors")))
    lines = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert any("loss" in x and math.isfinite(x["loss"]) for x in lines)
    assert any(x.get("final") for x in lines)

    # the CLI's checkpoint is a deployable one: export -> bundle -> inference with absolute commands
    from dexroam_train.deploy.export import export_bundle
    from dexroam_train.policies.runtime import load_bundle

    bundle = export_bundle(last, tmp_path / "bundle").bundle
    policy = load_bundle(bundle, device="cpu")
    out = policy.infer(policy.dummy_observation(), seed=0)
    assert out["actions"].shape == (4, 56) and out["commands"]["arm_left"].shape == (4, 4, 4)

    # report: CSV + markdown + PNG, not-applicable cell for robot-only @ 0
    from dexroam_train.report import main as report_main

    assert report_main([f"sweep_dir={sweep}"]) == 0
    csv_text = (sweep / "report.csv").read_text()
    md = (sweep / "report.md").read_text()
    assert "not applicable" in csv_text and "not applicable" in md
    assert len(csv_text.strip().splitlines()) == 1 + 4
    assert "| dexroam_pi05 | Human Pretrain + Cotrain FT | 2 |" in md
    png = (sweep / "report.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


def test_cotrain_grad_accum_bf16_wandb_offline(roots, tmp_path, compose_train):
    from dexroam_train.training.recipes import run

    out = tmp_path / "run"
    cfg = compose_train(
        [
            "policy=pi05_tiny",
            "recipe=cotrain",
            f"data.robot.roots=[{roots['robot']}]",
            f"data.human.roots=[{roots['human']}]",
            "train.steps=3",
            "train.grad_accum_steps=2",
            "train.mixed_precision=bf16",
            "train.log_every=1",
            "validation.every=2",
            "wandb.mode=offline",
            "recipe.stage2.robot=0.75",
            "recipe.stage2.human=0.25",
            "policy.per_source_stats=false",
            f"output_dir={out}",
            f"pretrain.cache_dir={tmp_path / 'cache'}",
            *TINY,
        ]
    )
    result = run(cfg)
    assert result["status"] == "ok" and result["weights"] == {"robot": 0.75, "human": 0.25}
    # the datasets' action semantics travel with every checkpoint, recorded once: config.json
    # (export reads them from there; train_config.yaml keeps the setting, null = the datasets')
    model_dir = out / "checkpoints" / "last" / "pretrained_model"
    saved = (model_dir / "train_config.yaml").read_text()
    assert result["action_mode"] == "relative" and "action_mode: null" in saved
    assert json.loads((model_dir / "config.json").read_text())["action_mode"] == "relative"
    lines = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    train_lines = [x for x in lines if "loss" in x]
    assert [x["step"] for x in train_lines] == [1, 2, 3]
    assert train_lines[0]["samples_per_s"] > 0
    # the logged lr is the one each update used: warmup (ceil(0.05 * 3) = 0 steps here), then cosine
    from dexroam_train.training.schedules import lr_lambda

    base = result["optimizer"]["lr"]
    expected = [base * lr_lambda(0, 3, 0.0)(k) for k in range(3)]
    assert [x["lr"] for x in train_lines] == pytest.approx(expected) and expected[0] == base
    assert any("val/arm_left.pos_mm" in x and x["step"] == 2 for x in lines)  # periodic validation
    assert (out / "wandb").is_dir() and list((out / "wandb").glob("offline-run-*"))
    assert not (tmp_path / "cache").exists()  # one-stage recipes never touch the stage-1 cache
    split = json.loads((out / "split.json").read_text())
    assert len(split["val"]) == 1 and split["val"][0] not in split["train"]["robot"]


def test_stage2_starts_from_the_stage1_weights(roots, tmp_path, compose_train):
    """Stage 1 moves the weights far (lr 1e-2), stage 2 barely at all (lr 1e-9): the final
    weights must equal stage 1's, which a stage 2 that ignored its init would not (the expert's
    zero-initialized adaRMS layers would be back at ~0)."""
    import torch
    from safetensors.torch import load_file

    from dexroam_train.training.recipes import run

    out = tmp_path / "run"
    cfg = compose_train(
        [
            "policy=pi05_tiny",
            "recipe=pretrain_ft",
            f"data.robot.roots=[{roots['robot']}]",
            f"data.human.roots=[{roots['human']}]",
            "pretrain.steps=3",
            "pretrain.lr=1e-2",
            "pretrain.warmup_steps=0",
            "train.steps=1",
            "optimizer.lr=1e-9",
            "scheduler.warmup_steps=0",
            "validation.every=0",
            "wandb.mode=disabled",
            f"output_dir={out}",
            f"pretrain.cache_dir={tmp_path / 'cache'}",
            *TINY,
        ]
    )
    result = run(cfg)
    s1 = load_file(
        str(Path(result["stage1"]["checkpoint"]) / "pretrained_model" / "model.safetensors")
    )
    s2 = load_file(str(out / "checkpoints" / "last" / "pretrained_model" / "model.safetensors"))
    ada = [k for k in s1 if "layernorm.dense.weight" in k and ".expert." in k]
    assert (
        ada and max(float(s1[k].abs().max()) for k in ada) > 1e-3
    )  # stage 1 opened the adaRMS layers
    assert set(s1) == set(s2)
    for k in s1:
        torch.testing.assert_close(s2[k], s1[k], rtol=0, atol=1e-6, msg=k)


def test_stage1_cache_key_changes_with_what_changes_stage1(
    roots, tmp_path, make_dataset, compose_train
):
    from dexroam_train.training import mixture
    from dexroam_train.training.config import from_hydra
    from dexroam_train.training.recipes import _stage_spec, stage1_key

    def key(overrides: list[str], num_processes: int = 1, human_root: Path = roots["human"]) -> str:
        cfg = compose_train(
            [
                "policy=pi05_tiny",
                "recipe=pretrain_ft",
                f"data.robot.roots=[{roots['robot']}]",
                f"data.human.roots=[{human_root}]",
                "pretrain.steps=3",
                f"output_dir={tmp_path}",
                f"pretrain.cache_dir={tmp_path / 'cache'}",
                *TINY,
                *overrides,
            ]
        )
        catalog = mixture.build_catalog(
            {"robot": list(cfg.data.robot.roots), "human": list(cfg.data.human.roots)},
            mixed_roots=[],
            horizon=4,
            video_backend=cfg.data.video_backend,
        )
        budgets = {"robot": cfg.data.robot.num_episodes, "human": cfg.data.human.num_episodes}
        split = mixture.split_episodes(
            catalog, budgets, 1, int(cfg.data.robot.val_seed), int(cfg.seed)
        )
        config = from_hydra(cfg)
        spec = _stage_spec(config, "stage1", tmp_path, {"human": 1.0}, None)
        return stage1_key(config, spec, catalog, split, num_processes)

    base = key([])
    assert key(["data.robot.num_episodes=1"]) == base  # stage 2's robot budget: same stage 1
    assert key(["train.steps=7"]) == base and key(["validation.every=9"]) == base
    for changed in (
        ["data.human.num_episodes=1"],
        ["pretrain.lr=5e-3"],
        ["pretrain.steps=4"],
        ["seed=3"],
    ):
        assert key(changed) != base, changed
    assert key([], num_processes=2) != base  # another global batch and per-rank stream
    # a regenerated human dataset with the same counts but other content
    other = make_dataset(tmp_path / "human_again", ["human"] * 2, length=8, seed=5)
    assert key([], human_root=other) != key([], human_root=roots["human"])


def test_datasets_must_agree_on_action_mode(tmp_path, meta_only_dataset):
    from dexroam_train.training.recipes import datasets_action_mode

    rel, ab, plain = (
        meta_only_dataset(tmp_path / n, m)
        for n, m in (("rel", "relative"), ("abs", "absolute"), ("plain", None))
    )
    assert datasets_action_mode([ab, ab]) == "absolute"
    assert datasets_action_mode([rel, plain]) == "relative"  # unrecorded = the converters' default
    with pytest.raises(ValueError, match="disagree on action_mode"):
        datasets_action_mode([rel, ab])


@pytest.mark.parametrize("policy", ["pi05_tiny", "groot_tiny"])
def test_the_datasets_mode_is_a_typed_policy_config_field_saved_in_config_json(
    policy, tmp_path, compose_train
):
    from lerobot.configs.policies import PreTrainedConfig

    from dexroam_train.training.config import from_hydra
    from dexroam_train.training.recipes import policy_config_factory

    cfg = from_hydra(
        compose_train(
            [f"policy={policy}", "device=cpu", f"output_dir={tmp_path}", "pretrain.cache_dir=c"]
        )
    )
    config = policy_config_factory(cfg, "absolute")()
    assert (
        config.action_mode == "absolute" and config.action_space.absolute_components[-1] == "head"
    )
    config._save_pretrained(tmp_path)
    assert json.loads((tmp_path / "config.json").read_text())["action_mode"] == "absolute"
    assert PreTrainedConfig.from_pretrained(tmp_path).action_mode == "absolute"
    assert policy_config_factory(cfg)().action_mode == "relative"  # the field's default
    with pytest.raises(ValueError, match="training datasets: action_mode must be one of"):
        policy_config_factory(cfg, "delta")()
