"""Pretrained initialization of the GR00T-style model from local checkpoints, by explicit key maps.

Layouts (source key -> our `DexroamGrootModel` key):
- Isaac-GR00T N1.7 (`Gr00tN1d7`: `backbone.model` = Qwen3VLForConditionalGeneration of
  Cosmos-Reason2-2B truncated at select_layer, `action_head` = Gr00tN1d7ActionHead with
  AlternateVLDiT, diffusers-style attention names `attn1.to_q`, `ff.net.0.proj`, ...).
- Isaac-GR00T N1.5 (`backbone.eagle_model` = Eagle 2.5 VL, `action_head` = FlowmatchingActionHead
  with vl_self_attention and future_tokens). Eagle is not Qwen3-VL, so N1.5 backbone tensors are
  reported unused; the action head maps one to one.
- A Qwen3-VL / Cosmos-Reason2 HF checkpoint (`model.visual.*`, `model.language_model.*`).

The 53/56-D projections (state encoder layer1, action encoder w1, action decoder layer2) differ
in shape from GR00T's padded 64/32 (N1.5) or 132 (N1.7) dims and are re-initialized; the
report lists them. `pretrained_embodiment_slots` picks which of GR00T's 32 embodiment slots
feed ours (e.g. [31, 31]: "new_embodiment" for both sources).
"""

from __future__ import annotations

import logging
from pathlib import Path

import torch
from torch import Tensor

from dexroam_train.policies.common.pretrained import (
    KeyRule,
    LoadReport,
    load_with_key_map,
    read_state_dict,
)

logger = logging.getLogger(__name__)

_ATTN = [
    (r"attn1\.to_q\.(weight|bias)", r"attn.q.\1"),
    (r"attn1\.to_k\.(weight|bias)", r"attn.k.\1"),
    (r"attn1\.to_v\.(weight|bias)", r"attn.v.\1"),
    (r"attn1\.to_out\.0\.(weight|bias)", r"attn.o.\1"),
    (r"ff\.net\.0\.proj\.(weight|bias)", r"ff.fc1.\1"),
    (r"ff\.net\.2\.(weight|bias)", r"ff.fc2.\1"),
    (r"norm1\.linear\.(weight|bias)", r"norm1.linear.\1"),  # AdaLayerNorm (DiT)
    (r"norm1\.(weight|bias)", r"norm1.\1"),  # affine LayerNorm (VL adapter)
    (r"norm3\.(weight|bias)", r"norm2.\1"),
]


def _block_rules(src_prefix: str, dst_prefix: str) -> list[KeyRule]:
    """Per-block rules; group 1 is the block index, group 2 the weight/bias suffix."""
    rules: list[KeyRule] = [(rf"{src_prefix}\.(\d+)\.pos_embed\.pe", None)]  # fixed sinusoid buffer
    for pattern, target in _ATTN:
        rules.append((rf"{src_prefix}\.(\d+)\.{pattern}", rf"{dst_prefix}.\1." + target.replace(r"\1", r"\2")))
    return rules


def action_head_rules(prefix: str = "action_head") -> list[KeyRule]:
    p = prefix.replace(".", r"\.")
    rules: list[KeyRule] = [
        (rf"{p}\.vlln\.(weight|bias)", r"vl_norm.\1"),
        (rf"{p}\.model\.timestep_encoder\.timestep_embedder\.linear_1\.(weight|bias)", r"dit.time_embed.fc1.\1"),
        (rf"{p}\.model\.timestep_encoder\.timestep_embedder\.linear_2\.(weight|bias)", r"dit.time_embed.fc2.\1"),
        (rf"{p}\.model\.proj_out_1\.(weight|bias)", r"dit.out_modulation.\1"),
        (rf"{p}\.model\.proj_out_2\.(weight|bias)", r"dit.out_proj.\1"),
        (rf"{p}\.state_encoder\.layer([12])\.W", r"state_encoder.layer\1.weight"),
        (rf"{p}\.state_encoder\.layer([12])\.b", r"state_encoder.layer\1.bias"),
        (rf"{p}\.action_encoder\.W([123])\.W", r"action_encoder.w\1.weight"),
        (rf"{p}\.action_encoder\.W([123])\.b", r"action_encoder.w\1.bias"),
        (rf"{p}\.action_decoder\.layer([12])\.W", r"action_decoder.layer\1.weight"),
        (rf"{p}\.action_decoder\.layer([12])\.b", r"action_decoder.layer\1.bias"),
        (rf"{p}\.position_embedding\.weight", r"position_embedding.weight"),
        (rf"{p}\.future_tokens\.weight", r"future_tokens.weight"),
    ]
    rules += _block_rules(rf"{p}\.model\.transformer_blocks", "dit.blocks")
    rules += _block_rules(rf"{p}\.vl_self_attention\.transformer_blocks", "vl_adapter.blocks")
    return rules


def qwen3vl_rules(prefix: str) -> list[KeyRule]:
    """A Qwen3VLForConditionalGeneration state dict under `prefix` (may be empty)."""
    p = (prefix.replace(".", r"\.") + r"\.") if prefix else ""
    return [
        (rf"{p}model\.language_model\.norm\.weight", None),  # GR00T reads pre-final-norm features
        (rf"{p}lm_head\.weight", None),  # no LM head: features only
        (rf"{p}model\.(visual\..*)", r"vlm.\1"),
        (rf"{p}model\.(language_model\..*)", r"vlm.\1"),
    ]


def key_map(layout_name: str) -> list[KeyRule]:
    if layout_name == "n1d7":
        return qwen3vl_rules("backbone.model") + action_head_rules()
    if layout_name == "n1d5":
        # Eagle 2.5 (SigLIP + Qwen3) has no counterpart in a Qwen3-VL backbone: reported unused.
        return [(r"backbone\..*", None)] + action_head_rules()
    if layout_name == "qwen3vl":
        return qwen3vl_rules("")
    raise ValueError(f"unknown checkpoint layout {layout_name!r}; expected n1d5, n1d7 or qwen3vl")


_EMBODIMENT_KEYS = ("state_encoder.", "action_encoder.", "action_decoder.")


def select_embodiment_slots(state: dict[str, Tensor], slots: list[int] | None) -> dict[str, Tensor]:
    """Keep only the chosen embodiment slots of GR00T's category-specific tensors."""
    if not slots:
        return state
    out = {}
    idx = torch.tensor(slots, dtype=torch.long)
    for k, v in state.items():
        out[k] = v.index_select(0, idx) if any(f".{e}" in k for e in _EMBODIMENT_KEYS) else v
    return out


def load_pretrained(model: torch.nn.Module, config) -> dict[str, LoadReport]:
    """Load `config.pretrained_vlm_path` then `config.pretrained_groot_path` (either optional)."""
    reports: dict[str, LoadReport] = {}
    if config.pretrained_vlm_path:
        state = read_state_dict(Path(config.pretrained_vlm_path))
        reports["vlm"] = load_with_key_map(model, state, key_map("qwen3vl"))
    if config.pretrained_groot_path:
        state = read_state_dict(Path(config.pretrained_groot_path))
        state = select_embodiment_slots(state, getattr(config, "pretrained_embodiment_slots", None))
        reports["groot"] = load_with_key_map(model, state, key_map(config.pretrained_groot_layout))
    for name, rep in reports.items():
        logger.warning("dexroam_groot pretrained (%s):\n%s", name, rep.summary())
    return reports
