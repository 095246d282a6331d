"""Explicit key map: lerobot's pi05 checkpoint layout (openpi PyTorch port) -> this policy.

LeRobot's `PI05Policy` saves `model.safetensors` with keys such as (LeRobot 0.4.4 on
transformers 4; LeRobot 0.7 on transformers 5 writes SigLIP without the `vision_model.` level)

    paligemma_with_expert.paligemma.model.vision_tower.vision_model.encoder.layers.N...
    paligemma_with_expert.paligemma.model.multi_modal_projector.linear.{weight,bias}
    paligemma_with_expert.paligemma.model.language_model.{embed_tokens,layers.N...,norm}...
    paligemma_with_expert.paligemma.lm_head.weight
    paligemma_with_expert.gemma_expert.model.layers.N.{self_attn,mlp}...
    paligemma_with_expert.gemma_expert.model.layers.N.{input,post_attention}_layernorm.dense.*
    paligemma_with_expert.gemma_expert.model.norm.dense.*
    paligemma_with_expert.gemma_expert.lm_head.weight
    action_in_proj.*, action_out_proj.*, time_mlp_in.*, time_mlp_out.*

either bare (converted openpi checkpoints such as lerobot/pi05_base) or under a `model.` prefix
(checkpoints written by lerobot-train). Older transformers wrote the PaliGemma parts as
`paligemma.vision_tower...`, `paligemma.multi_modal_projector...`,
`paligemma.language_model.model...`; those are mapped too. Text heads (`lm_head`) are dropped on
purpose: pi0.5 here trains no text loss. The action projections are re-initialized as whole
modules when their action width differs (32-D openpi actions vs our 56-D), as the paper does, and
are the only re-initialization the strict load accepts by default (from a 56-D checkpoint, none).
"""

from __future__ import annotations

import logging
import re
from pathlib import Path

import torch
from torch import Tensor, nn

from dexroam_train.policies.common.pretrained import (
    KeyRule,
    LoadReport,
    WidthDependent,
    load_with_key_map,
    read_state_dict,
    width_reinit,
)

logger = logging.getLogger(__name__)

_SRC = r"(?:model\.)?paligemma_with_expert\."
_DST = "model.paligemma_with_expert."

LEROBOT_PI05_KEY_MAP: list[KeyRule] = [
    # VLM, transformers >= 4.52 layout
    # (transformers 4 wrapped SigLIP in `vision_model.`; transformers 5, as this model, does not)
    (_SRC + r"paligemma\.model\.vision_tower\.(?:vision_model\.)?(.+)", _DST + r"vision_tower.\1"),
    (
        _SRC + r"paligemma\.model\.multi_modal_projector\.linear\.(weight|bias)",
        _DST + r"multi_modal_projector.\1",
    ),
    (_SRC + r"paligemma\.model\.language_model\.(.+)", _DST + r"language_model.\1"),
    # VLM, older transformers layout
    (_SRC + r"paligemma\.vision_tower\.(?:vision_model\.)?(.+)", _DST + r"vision_tower.\1"),
    (
        _SRC + r"paligemma\.multi_modal_projector\.linear\.(weight|bias)",
        _DST + r"multi_modal_projector.\1",
    ),
    (_SRC + r"paligemma\.language_model\.model\.(.+)", _DST + r"language_model.\1"),
    # text heads: unused on purpose
    (_SRC + r"paligemma\.(?:language_model\.)?lm_head\.weight", None),
    (_SRC + r"gemma_expert\.lm_head\.weight", None),
    (_SRC + r"gemma_expert\.model\.embed_tokens\.weight", None),
    # action expert (adaRMS norms are `dense` layers; attention and MLP as stock Gemma)
    (
        _SRC
        + r"gemma_expert\.model\.layers\.(\d+)\.(input_layernorm|post_attention_layernorm)\.dense\.(weight|bias)",
        _DST + r"expert.layers.\1.\2.dense.\3",
    ),
    (
        _SRC + r"gemma_expert\.model\.layers\.(\d+)\.(self_attn|mlp)\.(.+)",
        _DST + r"expert.layers.\1.\2.\3",
    ),
    (_SRC + r"gemma_expert\.model\.norm\.dense\.(weight|bias)", _DST + r"expert.norm.dense.\1"),
    # flow-matching heads (pi0-era name `action_time_mlp_*` maps to pi0.5's `time_mlp_*`)
    (
        r"(?:model\.)?(action_in_proj|action_out_proj|time_mlp_in|time_mlp_out)\.(weight|bias)",
        r"model.\1.\2",
    ),
    (r"(?:model\.)?action_time_mlp_(in|out)\.(weight|bias)", r"model.time_mlp_\1.\2"),
]

# Re-initialized as a whole if any of their tensors has another shape in the checkpoint.

# Modules that hold the action width: LeRobot/openpi pad actions to 32-D, the project's are 56-D,
# so these are re-initialized (as whole modules, bias included) and declared as such for the
# strict load where the checkpoint's action width differs (`pretrained_reinit` overrides); from a
# 56-D checkpoint a wrong shape there fails. pi0.5 has no state projection (state is text).
ACTION_WIDTH_DEPENDENT = [
    WidthDependent(r"model\.action_in_proj\.(weight|bias)", "model.action_in_proj.weight", 1),
    WidthDependent(r"model\.action_out_proj\.(weight|bias)", "model.action_out_proj.weight", 0),
]

_EMBED_SRC = (
    _SRC + r"paligemma\.(?:model\.language_model|language_model\.model)\.embed_tokens\.weight"
)
_LM_HEAD_SRC = _SRC + r"paligemma\.(?:language_model\.)?lm_head\.weight"


def rules_for(state: dict[str, Tensor]) -> list[KeyRule]:
    """The key map for one checkpoint. Gemma's LM head is the tied token embedding; a checkpoint
    that saved the tie once under the `lm_head` name loads it as the embedding. When both names
    are present the embedding loads and the head is dropped on purpose: LeRobot 0.7 unties them
    and never trains the head, so its value may differ from the embedding."""
    if any(re.fullmatch(_EMBED_SRC, k) for k in state):
        return LEROBOT_PI05_KEY_MAP
    return [(_LM_HEAD_SRC, _DST + "language_model.embed_tokens.weight"), *LEROBOT_PI05_KEY_MAP]


def declared_reinit(config, report: LoadReport) -> list[str]:
    """What `report` may re-initialize: `pretrained_reinit` as written, or by default (`None`)
    the action projections where this checkpoint's action width differs."""
    reinit = getattr(config, "pretrained_reinit", None)
    if reinit is not None:
        return list(reinit)
    return width_reinit(report, ACTION_WIDTH_DEPENDENT)


def load_lerobot_pi05_state(
    policy: nn.Module, state: dict[str, Tensor], *, source_name: str = "checkpoint"
) -> LoadReport:
    """Apply the key map to an in-memory state dict. Strict (the config's `pretrained_strict`,
    default on): fails, listing the groups, if a checkpoint tensor is left unused (the text heads
    are dropped on purpose), a model tensor keeps its fresh init, or a tensor other than the
    declared `pretrained_reinit` is re-initialized; nothing is copied then."""
    cfg = policy.config
    report = load_with_key_map(
        policy,
        state,
        rules_for(state),
        strict=bool(getattr(cfg, "pretrained_strict", True)),
        expected_reinit=lambda report: declared_reinit(cfg, report),
        allow_unused=list(getattr(cfg, "pretrained_allow_unused", None) or []),
        allow_missing=list(getattr(cfg, "pretrained_allow_missing", None) or []),
        source_name=source_name,
    )
    logger.info(report.summary())
    return report


def load_lerobot_pi05(policy: nn.Module, path: str | Path) -> LoadReport:
    """Read a local checkpoint (directory with model.safetensors, or the file) and load it."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(
            f"pi05 pretrained weights: {path} does not exist (local paths only)"
        )
    with torch.no_grad():
        report = load_lerobot_pi05_state(policy, read_state_dict(path), source_name=str(path))
    print(report.summary())
    return report
