"""Fully sharded data parallel training (torch FSDP2, `fully_shard`) for policies past one GPU's
memory: full fine-tuning of the real-size pi0.5 (3.35B parameters) holds float32 master weights,
gradients and AdamW moments, about 54 GiB a GPU under DDP; sharded over N GPUs each holds 1/N.

Turned on by `train.fsdp=true` (or an accelerate config with `distributed_type: FSDP`), launched
as every multi-process run, e.g.
`accelerate launch --config_file <multi-GPU config> -m dexroam_train train.fsdp=true ...`.
The trainer shards the policy itself (rather than through `Accelerator.prepare`) so that one code
path serves GPUs (NCCL) and CPU processes (gloo), where accelerate's FSDP does not run.

- Sharding units: the block classes the policy declares in LeRobot's `_fsdp_wrap_modules`
  (`train.fsdp_wrap_modules` overrides), then the whole policy for what is left.
- Checkpoints stay in the LeRobot layout: the full state dict is gathered to rank 0 and written
  as the single-process `model.safetensors` (tied duplicates saved once, as LeRobot does); the
  optimizer state is gathered to its unsharded form, so a sharded run resumes exactly, and its
  checkpoints load in a single process.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import logging

import torch
from torch import nn

logger = logging.getLogger(__name__)

INFERENCE_METHODS = ("predict_action_chunk", "select_action")


def wrap_units(model: nn.Module, class_names: list[str] | None = None) -> list[nn.Module]:
    """The sharding units below the root: modules of the classes the policy declares in LeRobot's
    `_fsdp_wrap_modules` (or `class_names`), innermost first (fully_shard must see nested units
    before the units that contain them). Only modules whose forward() runs may be units: FSDP2
    gathers a unit's parameters in its forward hook."""
    names = set(class_names or getattr(type(model), "_fsdp_wrap_modules", None) or ())
    if not names:
        logger.warning(
            "fsdp: %s declares no _fsdp_wrap_modules; sharding the root only "
            "(gradients and optimizer state sharded, parameters gathered per step)",
            type(model).__name__,
        )
    units = [m for m in model.modules() if m is not model and type(m).__name__ in names]
    depth = {id(m): 0 for m in units}
    for m in units:
        for inner in m.modules():
            if inner is not m and id(inner) in depth:
                depth[id(inner)] = max(depth[id(inner)], depth[id(m)] + 1)
    return sorted(units, key=lambda m: -depth[id(m)])


def tied_duplicates(model: nn.Module) -> list[str]:
    """State-dict keys that share storage with an earlier key (tied embeddings): LeRobot's
    safetensors keep one of them; record them before sharding replaces the storage."""
    seen: dict[tuple[int, int], str] = {}
    duplicates = []
    for key, tensor in model.state_dict(keep_vars=True).items():
        ident = (tensor.untyped_storage().data_ptr(), tensor.storage_offset())
        if ident in seen and tensor.numel() > 0:
            duplicates.append(key)
        else:
            seen[ident] = key
    return duplicates


def shard(
    model: nn.Module,
    device: torch.device,
    mixed_precision: str = "no",
    class_names: list[str] | None = None,
) -> nn.Module:
    """Shard `model` in place over all ranks of the default process group (1-D mesh)."""
    import torch.distributed as dist
    from torch.distributed.device_mesh import init_device_mesh
    from torch.distributed.fsdp import (
        MixedPrecisionPolicy,
        fully_shard,
        register_fsdp_forward_method,
    )

    if not dist.is_initialized():
        raise RuntimeError("train.fsdp needs a multi-process launch (accelerate launch / torchrun)")
    mesh = init_device_mesh(device.type, (dist.get_world_size(),))
    policy = MixedPrecisionPolicy()
    if mixed_precision == "bf16":  # bf16 compute, float32 master weights and gradient reduction
        policy = MixedPrecisionPolicy(param_dtype=torch.bfloat16, reduce_dtype=torch.float32)
    total = sum(p.numel() for p in model.parameters())
    dtypes = {p.dtype for p in model.parameters()}
    if len(dtypes) > 1:  # FSDP2 all-gathers one flat buffer per unit: one dtype
        raise ValueError(
            f"train.fsdp: the policy holds parameters of several dtypes ({sorted(map(str, dtypes))}; "
            "policy.dtype=bfloat16 keeps norms and heads float32). Shard float32 weights and "
            "compute in bfloat16 instead: policy.dtype=float32 train.mixed_precision=bf16"
        )
    units = wrap_units(model, class_names)
    for unit in units:
        fully_shard(unit, mesh=mesh, mp_policy=policy)
    fully_shard(model, mesh=mesh, mp_policy=policy)
    # inference entry points (validation samples chunks) gather the root's parameters as forward does
    for method in INFERENCE_METHODS:
        if callable(getattr(model, method, None)):
            register_fsdp_forward_method(model, method)
    local = sum(
        p.to_local().numel() if hasattr(p, "to_local") else p.numel() for p in model.parameters()
    )
    logger.info(
        "fsdp: rank %d holds %d of %d parameters (%d units + root)",
        dist.get_rank(),
        local,
        total,
        len(units),
    )
    return model


def _options(**kw: Any):
    from torch.distributed.checkpoint.state_dict import StateDictOptions

    return StateDictOptions(full_state_dict=True, cpu_offload=True, **kw)


def full_model_state(model: nn.Module, drop: list[str] = ()) -> dict[str, torch.Tensor]:
    """The unsharded state dict on rank 0 (empty elsewhere). A collective: all ranks call it."""
    from torch.distributed.checkpoint.state_dict import get_model_state_dict

    state = get_model_state_dict(model, options=_options())
    return {k: v.contiguous() for k, v in state.items() if k not in set(drop)}


def full_optimizer_state(model: nn.Module, optimizer: torch.optim.Optimizer) -> dict[str, Any]:
    """The unsharded optimizer state (keyed by parameter name) on rank 0. A collective."""
    from torch.distributed.checkpoint.state_dict import get_optimizer_state_dict

    return get_optimizer_state_dict(model, optimizer, options=_options())


def load_full_optimizer_state(
    model: nn.Module, optimizer: torch.optim.Optimizer, state: Mapping[str, Any]
) -> None:
    """Load an unsharded optimizer state into the sharded optimizer (every rank passes it)."""
    from torch.distributed.checkpoint.state_dict import StateDictOptions, set_optimizer_state_dict

    set_optimizer_state_dict(
        model,
        optimizer,
        optim_state_dict=dict(state),
        options=StateDictOptions(full_state_dict=True),
    )


def clip_grad_norm(model: nn.Module, max_norm: float) -> float:
    """Clip over all shards; the returned norm is the global one."""
    norm = torch.nn.utils.clip_grad_norm_(
        [p for p in model.parameters() if p.grad is not None], max_norm
    )
    return float(norm.full_tensor() if hasattr(norm, "full_tensor") else norm)
