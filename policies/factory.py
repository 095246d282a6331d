"""`make_policy_and_processors(config, dataset_stats)`: one call that builds a policy and its
pre/post-processor pipelines, dispatching on `config.type` (the registered LeRobot name).

Each policy registers a builder in `_BUILDERS` (lazy imports so importing the factory stays
cheap). Stock lerobot-train finds the same pieces through LeRobot's own naming convention
(configuration_/modeling_/processor_ modules), so both paths build the same objects.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any

# config.type -> (modeling module, policy class, processor module, processor factory)
_BUILDERS: dict[str, tuple[str, str, str, str]] = {
    "dexroam_groot": (
        "dexroam_train.policies.groot.modeling_groot",
        "DexroamGrootPolicy",
        "dexroam_train.policies.groot.processor_groot",
        "make_dexroam_groot_pre_post_processors",
    ),
    "dexroam_pi05": (
        "dexroam_train.policies.pi05.modeling_pi05",
        "DexroamPi05Policy",
        "dexroam_train.policies.pi05.processor_pi05",
        "make_dexroam_pi05_pre_post_processors",
    ),
}


def register_policy(
    policy_type: str, modeling: str, policy_cls: str, processor: str, factory: str
) -> None:
    """Register another policy type (modules given as import paths)."""
    _BUILDERS[policy_type] = (modeling, policy_cls, processor, factory)


def known_policy_types() -> list[str]:
    return sorted(_BUILDERS)


def get_policy_class(policy_type: str) -> type:
    modeling, cls_name, _, _ = _lookup(policy_type)
    return getattr(importlib.import_module(modeling), cls_name)


def get_processor_factory(policy_type: str) -> Callable[..., tuple[Any, Any]]:
    _, _, processor, fn = _lookup(policy_type)
    return getattr(importlib.import_module(processor), fn)


def _lookup(policy_type: str) -> tuple[str, str, str, str]:
    if policy_type not in _BUILDERS:
        raise ValueError(f"unknown policy type {policy_type!r}; known: {known_policy_types()}")
    return _BUILDERS[policy_type]


def make_policy_and_processors(
    config: Any, dataset_stats: Mapping[str, Any] | None = None
) -> tuple[Any, Any, Any]:
    """Build (policy, preprocessor, postprocessor) for `config` (a registered PreTrainedConfig).

    `dataset_stats`: LeRobot stats (`{feature: {stat: value}}`) or per-source stats
    (`{"robot": ..., "human": ...}`), see policies/common/normalization.py."""
    policy_cls = get_policy_class(config.type)
    policy = policy_cls(config)
    pre, post = get_processor_factory(config.type)(config, dataset_stats=dataset_stats)
    return policy, pre, post
