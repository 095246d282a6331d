"""The typed training config: the paper's training tables as configs, one owner per setting
(optimizer and scheduler `_target_` nodes, policy.chunk_size, policy.per_source_stats), and the
config saved with every checkpoint read back typed."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf

from dexroam_train.training.config import (
    AdamWConfig,
    TrainConfig,
    WarmupCosineConfig,
    from_hydra,
    load_train_config,
)
from dexroam_train.training.loop import StageSpec, build_optimizer
from dexroam_train.training.recipes import _stage_spec, policy_config_factory
from dexroam_train.training.schedules import warmup_steps_for


@pytest.fixture
def typed(compose_train, tmp_path):
    """overrides -> the typed TrainConfig (output paths under tmp_path)."""

    def make(overrides: list[str]) -> TrainConfig:
        paths = [f"output_dir={tmp_path / 'run'}", f"pretrain.cache_dir={tmp_path / 'cache'}"]
        return from_hydra(compose_train([*overrides, *paths]))

    return make


@pytest.mark.parametrize(
    "experiment, policy_type, steps, per_gpu, lr, wd, warmup, betas, min_ratio",
    [
        # appendix tab:pi05_training / tab:groot_training; betas from the upstream finetune defaults
        ("paper_pi05", "dexroam_pi05", 30_000, 2, 2.5e-5, 1e-10, 1_000, [0.9, 0.95], 0.1),
        ("paper_groot", "dexroam_groot", 40_000, 6, 1e-4, 1e-5, 2_000, [0.95, 0.999], 0.0),
    ],
)
def test_paper_tables(
    experiment, policy_type, steps, per_gpu, lr, wd, warmup, betas, min_ratio, typed
):
    cfg = typed([f"+experiment={experiment}", "data.robot.roots=[/d/robot]"])
    t = cfg.train
    assert (t.steps, t.batch_size, t.grad_accum_steps, cfg.pretrain.steps) == (
        steps,
        per_gpu,
        1,
        steps,
    )
    assert isinstance(cfg.optimizer, AdamWConfig) and isinstance(cfg.scheduler, WarmupCosineConfig)
    s = cfg.scheduler
    assert warmup_steps_for(t.steps, s.warmup_steps, s.warmup_ratio) == warmup
    assert abs(s.warmup_ratio * steps - warmup) <= 0.01 * steps  # the table's ratio agrees
    assert t.mixed_precision == "bf16" and s.min_lr_ratio == min_ratio
    assert (cfg.optimizer.lr, cfg.optimizer.weight_decay) == (lr, wd)
    assert cfg.optimizer.betas == betas and cfg.optimizer.eps == 1e-8 and t.grad_clip_norm == 1.0
    policy = policy_config_factory(cfg)()
    assert policy.type == policy_type and policy.chunk_size == policy.n_action_steps == 32
    assert not policy.per_source_stats  # pooled stats over both sources, as DexRoam trained


def test_the_optimizer_node_owns_the_optimizer(typed, tmp_path):
    """Its defaults are the policy's LeRobot preset; a value set on it is what trains, and is
    written back into the policy config (config.json); pretrain.lr changes stage 1 only."""
    cfg = typed(["policy=pi05_tiny"])
    preset = policy_config_factory(cfg)()
    assert cfg.optimizer.lr == 1e-3 == preset.optimizer_lr  # conf/policy/pi05_tiny.yaml
    assert cfg.optimizer.betas == [0.9, 0.95] and cfg.optimizer.weight_decay == 1e-10

    cfg = typed(
        [
            "policy=groot_tiny",
            "recipe=pretrain_ft",
            "optimizer.lr=5e-4",
            "optimizer.betas=[0.8,0.9]",
            "pretrain.lr=7e-4",
            "train.grad_clip_norm=0",
        ]
    )
    policy = policy_config_factory(cfg)()
    assert policy.optimizer_lr == 5e-4 and policy.optimizer_betas == (0.8, 0.9)
    assert policy.optimizer_grad_clip_norm == 0.0
    main = _stage_spec(cfg, "stage2", tmp_path, {"robot": 1.0}, None)
    stage1 = _stage_spec(cfg, "stage1", tmp_path, {"human": 1.0}, None)
    assert main.optimizer["lr"] == 5e-4 and stage1.optimizer["lr"] == 7e-4
    assert main.optimizer["betas"] == stage1.optimizer["betas"] == [0.8, 0.9]
    assert main.grad_clip_norm is None  # 0 disables clipping


def _spec(optimizer: dict, scheduler: dict, steps: int) -> StageSpec:
    return StageSpec("main", Path("."), {}, steps, 1, optimizer, scheduler)


class _Policy(torch.nn.Module):
    def __init__(self, config):
        super().__init__()
        self.config = config
        self.weight = torch.nn.Parameter(torch.ones(3))
        self.frozen = torch.nn.Parameter(torch.ones(2), requires_grad=False)


def _lrs(scheduler, optimizer, steps: int) -> list[float]:
    out = []
    for _ in range(steps):
        out.append(scheduler.get_last_lr()[0])
        optimizer.step()
        scheduler.step()
    return out


def test_optimizer_and_scheduler_are_built_from_their_target_nodes(typed, tmp_path):
    from lerobot.optim.schedulers import CosineDecayWithWarmupSchedulerConfig

    cfg = typed(["policy=pi05_tiny", "scheduler.warmup_steps=2", "scheduler.min_lr_ratio=0.5"])
    policy = _Policy(policy_config_factory(cfg)())
    spec = _stage_spec(cfg, "main", tmp_path, {"robot": 1.0}, None)
    spec.steps = 6
    optimizer, scheduler = build_optimizer(spec, policy)
    assert type(optimizer) is torch.optim.AdamW
    group = optimizer.param_groups[0]
    assert [p.shape for p in group["params"]] == [torch.Size([3])]  # trainable parameters only
    assert (group["initial_lr"], group["betas"], group["weight_decay"]) == (
        1e-3,
        (0.9, 0.95),
        1e-10,
    )
    lrs = _lrs(scheduler, optimizer, 6)
    assert lrs[:2] == pytest.approx([5e-4, 1e-3]) and lrs[-1] > 0.5e-3 and lrs[2] > lrs[3]

    # scheduler=policy_preset: the policy's LeRobot preset, built by LeRobot
    cfg = typed(["policy=pi05_tiny", "scheduler=policy_preset"])
    policy_config = policy_config_factory(cfg)()
    policy = _Policy(policy_config)
    spec = _stage_spec(cfg, "main", tmp_path, {"robot": 1.0}, None)
    spec.steps = 40
    optimizer, scheduler = build_optimizer(spec, policy)
    reference_opt = torch.optim.AdamW([torch.nn.Parameter(torch.ones(3))], lr=1e-3)
    reference = CosineDecayWithWarmupSchedulerConfig(
        num_warmup_steps=policy_config.scheduler_warmup_steps,
        num_decay_steps=policy_config.scheduler_decay_steps,
        peak_lr=policy_config.optimizer_lr,
        decay_lr=policy_config.scheduler_decay_lr,
    ).build(reference_opt, 40)
    assert _lrs(scheduler, optimizer, 40) == pytest.approx(_lrs(reference, reference_opt, 40))


def test_the_chunk_and_the_normalization_have_one_owner(typed):
    cfg = typed(["policy=groot_tiny", "policy.chunk_size=6"])
    policy = policy_config_factory(cfg)()
    assert policy.chunk_size == policy.n_action_steps == 6  # n_action_steps follows the chunk
    assert "horizon" not in OmegaConf.to_container(OmegaConf.structured(cfg).data)
    cfg = typed(["policy=pi05_tiny", "policy.per_source_stats=false"])
    from dexroam_train.training.loop import normalization_of

    assert normalization_of(policy_config_factory(cfg)()) == "pooled"
    assert normalization_of(policy_config_factory(typed(["policy=pi05_tiny"]))()) == ("per_source")


def test_the_saved_config_loads_back_typed(typed, tmp_path):
    cfg = typed(
        [
            "policy=pi05_tiny",
            "recipe=pretrain_cotrain_ft",
            "optimizer.lr=3e-4",
            "data.robot.roots=[/d/r]",
        ]
    )
    cfg.data.action_mode = "relative"  # as the trainer records it
    path = tmp_path / "train_config.yaml"
    path.write_text(cfg.to_yaml())
    loaded = load_train_config(path)
    assert isinstance(loaded, TrainConfig) and loaded == cfg
    assert isinstance(loaded.optimizer, AdamWConfig) and loaded.optimizer.lr == 3e-4
    assert loaded.recipe.stage1 == {"human": 1.0} and loaded.data.robot.roots == ["/d/r"]

    # a config of an earlier format (optimizer settings under `train`) is refused, naming what
    # changed, not migrated
    old = OmegaConf.to_container(OmegaConf.create(cfg.to_yaml()))
    del old["optimizer"], old["scheduler"]
    old["train"].update(lr=2e-4, warmup_steps=5)
    legacy = tmp_path / "legacy.yaml"
    legacy.write_text(OmegaConf.to_yaml(OmegaConf.create(old)))
    with pytest.raises(
        ValueError, match=r"legacy.yaml: a training config of an earlier .*optimizer"
    ):
        load_train_config(legacy)

    bad = tmp_path / "bad.yaml"
    broken = OmegaConf.create(cfg.to_yaml())
    broken.train.steps = "many"
    bad.write_text(OmegaConf.to_yaml(broken))
    with pytest.raises(ValueError, match=r"(?s)bad.yaml: .*full_key: train.steps"):
        load_train_config(bad)
