"""Explicit key map: lerobot's pi05 checkpoint layout (openpi PyTorch port) -> this policy.

lerobot 0.4.4 `PI05Policy` saves `model.safetensors` with keys such as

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
`paligemma.language_model.model...`; those are mapped too. Text heads (`lm_head`) are unused on
purpose: pi0.5 here trains no text loss. The action projections are re-initialized as whole
modules when their shapes differ (32-D openpi actions vs our 56-D), as the paper does.
"""

from __future__ import annotations

import logging
from pathlib import Path

import torch
from torch import Tensor, nn

from dexroam_train.policies.common.pretrained import (
    KeyRule,
    LoadReport,
    load_with_key_map,
    read_state_dict,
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

_EMBED = "paligemma.model.language_model.embed_tokens.weight"


def _untie_embedding(state: dict[str, Tensor]) -> dict[str, Tensor]:
    """Gemma ties lm_head to embed_tokens; a checkpoint deduplicated to the lm_head name only
    still carries the embedding, so use it as the embedding (the lm_head key stays unused)."""
    keys = list(state)
    has_embed = any(k.endswith("embed_tokens.weight") and ".paligemma." in k for k in keys)
    if has_embed:
        return state
    for k in keys:
        if k.endswith(("paligemma.lm_head.weight", "paligemma.language_model.lm_head.weight")):
            prefix = "model." if k.startswith("model.") else ""
            state = dict(state)
            state[prefix + "paligemma_with_expert." + _EMBED] = state[k]
            logger.info("checkpoint has no embed_tokens; using tied %s as the token embedding", k)
            break
    return state


def load_lerobot_pi05_state(policy: nn.Module, state: dict[str, Tensor]) -> LoadReport:
    """Apply LEROBOT_PI05_KEY_MAP to an in-memory state dict (tests use tiny synthetic ones)."""
    # the 32-D openpi action projections vs our 56-D: re-initialized as whole modules (weight + bias)
    report = load_with_key_map(policy, _untie_embedding(state), LEROBOT_PI05_KEY_MAP)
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
        report = load_lerobot_pi05_state(policy, read_state_dict(path))
    print(report.summary())
    return report
