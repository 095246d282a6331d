"""The paper's training tables as configs, and which learning rate wins (train.* vs the policy's preset)."""

from __future__ import annotations

import pytest
from hydra.utils import instantiate

from dexroam_train.training.loop import warmup_steps_for
from dexroam_train.training.recipes import optimizer_settings


def _policy(cfg):
    return instantiate(cfg.policy, _convert_="all", device="cpu")


@pytest.mark.parametrize(
    "experiment, policy_type, steps, per_gpu, lr, wd, warmup, betas, min_ratio",
    [
        # appendix tab:pi05_training / tab:groot_training; betas from the upstream finetune defaults
        ("paper_pi05", "dexroam_pi05", 30_000, 2, 2.5e-5, 1e-10, 1_000, (0.9, 0.95), 0.1),
        ("paper_groot", "dexroam_groot", 40_000, 6, 1e-4, 1e-5, 2_000, (0.95, 0.999), 0.0),
    ],
)
def test_paper_tables(
    experiment, policy_type, steps, per_gpu, lr, wd, warmup, betas, min_ratio, compose_train
):
    cfg = compose_train(
        [f"+experiment={experiment}", "data.robot.roots=[/d/robot]", "data.human.roots=[/d/human]"]
    )
    t = cfg.train
    assert (t.steps, t.batch_size, t.grad_accum_steps, cfg.pretrain.steps) == (
        steps,
        per_gpu,
        1,
        steps,
    )
    assert warmup_steps_for(t.steps, t.warmup_steps, t.warmup_ratio) == warmup
    assert (
        abs(t.warmup_ratio * steps - warmup) <= 0.01 * steps
    )  # the table's ratio agrees with its steps
    assert t.mixed_precision == "bf16" and cfg.data.horizon == 32 and t.min_lr_ratio == min_ratio
    policy = _policy(cfg)
    assert policy.type == policy_type and policy.chunk_size == 32
    optim, origin = optimizer_settings(cfg, policy)
    assert optim["lr"] == lr and optim["weight_decay"] == wd and origin["lr"] == "train.lr"
    assert optim["betas"] == betas and origin["betas"] == "policy.optimizer_betas"
    assert optim["eps"] == 1e-8 and optim["grad_clip_norm"] == 1.0


def test_lr_precedence_policy_preset_then_train_then_pretrain(compose_train):
    cfg = compose_train(["policy=pi05_tiny"])
    policy = _policy(cfg)
    optim, origin = optimizer_settings(cfg, policy)
    assert optim["lr"] == policy.optimizer_lr == 1e-3 and origin["lr"] == "policy.optimizer_lr"
    assert optim["weight_decay"] == policy.optimizer_weight_decay

    cfg = compose_train(
        ["policy=groot_tiny", "train.lr=5e-4", "pretrain.lr=7e-4", "train.grad_clip_norm=0"]
    )
    optim, origin = optimizer_settings(cfg, _policy(cfg))
    assert optim["lr"] == 5e-4 and origin["lr"] == "train.lr"
    assert optim["grad_clip_norm"] is None  # 0 disables clipping
    stage1, origin1 = optimizer_settings(cfg, _policy(cfg), "stage1")
    assert stage1["lr"] == 7e-4 and origin1["lr"] == "pretrain.lr"
    assert (
        stage1["weight_decay"] == 1e-5
        and origin1["weight_decay"] == "policy.optimizer_weight_decay"
    )
