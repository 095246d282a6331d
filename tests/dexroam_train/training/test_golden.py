"""Golden outputs of a tiny two-stage training run (Human Pretrain + Cotrain FT, both policies).

tests/fixtures/golden/train_pretrain_cotrain_ft.json was written by the trainer before the
training config became typed (optimizer / scheduler `_target_` nodes, policy.chunk_size and
policy.per_source_stats as the owners of the chunk and the normalization); the same run, given
with today's keys, must reproduce its losses, learning rates, validation metrics and final
weights. A change meant to alter training results regenerates the file (and says so).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from safetensors.torch import load_file

from dexroam_train.training.recipes import run

GOLDEN = "golden/train_pretrain_cotrain_ft.json"
SETTINGS = [
    "recipe=pretrain_cotrain_ft",
    "policy.chunk_size=4",
    "train.batch_size=2",
    "validation.max_batches=1",
    "validation.batch_size=2",
    "train.progress=false",
    "data.robot.num_val_episodes=1",
    "wandb.mode=disabled",
    "train.steps=4",
    "pretrain.steps=3",
    "pretrain.lr=5e-4",
    "scheduler.warmup_steps=1",
    "train.log_every=1",
    "validation.every=0",
    "train.save_every=100",
    "seed=7",
]


@pytest.fixture(scope="module")
def datasets(tmp_path_factory, make_dataset) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("golden")
    return {
        "robot": make_dataset(base / "robot", ["robot"] * 3, length=10, seed=1),
        "human": make_dataset(base / "human", ["human"] * 2, length=10, seed=2),
    }


def _losses_and_lrs(metrics: Path) -> tuple[list[float], list[float]]:
    records = [json.loads(line) for line in metrics.read_text().splitlines()]
    return [r["loss"] for r in records if "loss" in r], [r["lr"] for r in records if "lr" in r]


@pytest.mark.parametrize("policy", ["pi05_tiny", "groot_tiny"])
def test_two_stage_run_reproduces_golden_outputs(
    policy, datasets, tmp_path, compose_train, fixtures_dir
):
    golden = json.loads((fixtures_dir / GOLDEN).read_text())[policy]
    cfg = compose_train(
        [
            f"policy={policy}",
            f"data.robot.roots=[{datasets['robot']}]",
            f"data.human.roots=[{datasets['human']}]",
            f"output_dir={tmp_path / 'run'}",
            f"pretrain.cache_dir={tmp_path / 'cache'}",
            *SETTINGS,
        ]
    )
    result = run(cfg)
    stage1_loss, stage1_lr = _losses_and_lrs(Path(result["stage1"]["cache"]) / "metrics.jsonl")
    stage2_loss, stage2_lr = _losses_and_lrs(tmp_path / "run" / "metrics.jsonl")
    assert stage1_lr == pytest.approx(golden["stage1_lr"], rel=1e-12)
    assert stage2_lr == pytest.approx(golden["stage2_lr"], rel=1e-12)
    assert stage1_loss == pytest.approx(golden["stage1_loss"], rel=1e-5)
    assert stage2_loss == pytest.approx(golden["stage2_loss"], rel=1e-5)
    assert result["val"] == pytest.approx(golden["val"], rel=1e-4)
    assert result["episodes"] == golden["episodes"]
    optimizer = result["optimizer"]
    assert optimizer["_target_"] == "torch.optim.AdamW"
    for key in ("lr", "weight_decay", "betas", "eps"):
        assert optimizer[key] == pytest.approx(golden["optimizer"][key])
    assert result["grad_clip_norm"] == golden["optimizer"]["grad_clip_norm"]
    weights = load_file(str(Path(result["checkpoint"]) / "pretrained_model" / "model.safetensors"))
    assert len(weights) == golden["num_tensors"]
    total = float(sum(t.double().abs().sum() for t in weights.values()))
    assert total == pytest.approx(golden["weights_abs_sum"], rel=1e-6)
