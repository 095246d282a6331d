"""Helpers for the pi0.5-style policy tests: a tiny policy, stats, and preprocessed batches."""

from __future__ import annotations

import pytest
import torch
from _policy_util import raw_batch, stats  # noqa: F401  (re-exported for the pi05 tests)

from dexroam_train.policies.pi05.backbone import AdaRMSNorm
from dexroam_train.policies.pi05.configuration_pi05 import DexroamPi05Config
from dexroam_train.policies.pi05.modeling_pi05 import DexroamPi05Policy
from dexroam_train.policies.pi05.processor_pi05 import make_dexroam_pi05_pre_post_processors


def tiny_config(**overrides) -> DexroamPi05Config:
    kw = dict(chunk_size=8, n_action_steps=8, device="cpu")
    kw.update(overrides)
    return DexroamPi05Config.tiny(**kw)


def tiny_policy(seed: int = 0, **overrides) -> tuple[DexroamPi05Policy, object, object]:
    torch.manual_seed(seed)
    cfg = tiny_config(**overrides)
    policy = DexroamPi05Policy(cfg)
    pre, post = make_dexroam_pi05_pre_post_processors(cfg, dataset_stats=stats())
    return policy, pre, post


def randomize_adarms(policy: DexroamPi05Policy, seed: int = 0) -> None:
    """Open the expert's zero-initialized gates so the prefix actually matters (what training
    does after a few steps); tests of caching/isolation would be trivial otherwise."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for module in policy.modules():
            if isinstance(module, AdaRMSNorm):
                module.dense.weight.copy_(
                    0.05 * torch.randn(module.dense.weight.shape, generator=g)
                )
                module.dense.bias.copy_(0.5 * torch.randn(module.dense.bias.shape, generator=g))


@pytest.fixture
def single_thread():
    """One intra-op thread: on the shared 2-core machine, OpenMP spinning across busy cores
    makes tiny models 10x slower than one thread."""
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)
