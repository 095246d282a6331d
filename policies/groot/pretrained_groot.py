"""Pretrained initialization of the GR00T-style model from local checkpoints, by explicit key maps.

Layouts (source key -> our `DexroamGrootModel` key), recognized from the tensor names:
- Isaac-GR00T N1.7 (`Gr00tN1d7`: `backbone.model` = Qwen3VLForConditionalGeneration of
  Cosmos-Reason2-2B cut at select_layer, `action_head` = Gr00tN1d7ActionHead with
  AlternateVLDiT, diffusers-style attention names `attn1.to_q`, `ff.net.0.proj`, ...). LeRobot
  0.7's `groot` policy saves the same names under `_groot_model.` (and may keep the tied
  embedding / LM head pair once, under either name); a `model.` prefix is stripped too.
- Isaac-GR00T N1.5 (`backbone.eagle_model` = Eagle 2.5: SigLIP + Qwen3-1.7B + mlp1): refused.
  This policy's backbone is Qwen3-VL; an N1.5 action head was trained on Eagle features, so it
  is never loaded onto another backbone.
- A Qwen3-VL / Cosmos-Reason2 HF checkpoint (`model.visual.*`, `model.language_model.*`; LLM
  layers from select_layer up are dropped on purpose: GR00T cuts the LLM there).
- The project's own `dexroam_groot` checkpoint (`model.vlm.*`, `model.dit.*`, ...).

With the release's slot widths (`max_state_dim = max_action_dim = 132`, 32 embodiment slots) every
tensor of an N1.7 checkpoint loads one to one (the LM head is the tied copy of the embeddings).
With native 53/56-D slots the three width-dependent projections (state encoder layer1, action
encoder w1, action decoder layer2; weight and bias) are re-initialized. The default of
`pretrained_reinit` declares each of them only where the checkpoint's slot width differs from the
model's (`width_reinit`): at equal widths (the release's 132-D slots on a 132-D model) a
wrong-shaped tensor fails the strict load like any other. Loading is strict by default
(policies/common/pretrained.py).
"""

from __future__ import annotations

import logging
import re
from collections.abc import Mapping
from pathlib import Path

import torch
from torch import Tensor

from dexroam_train.policies.common.pretrained import (
    KeyRule,
    LoadReport,
    PretrainedLoadError,
    WidthDependent,
    check_report,
    key_groups,
    load_with_key_map,
    read_state_dict,
    width_reinit,
)

logger = logging.getLogger(__name__)

# The width-dependent projections (model keys): re-initialized as whole modules (weight and bias)
# when the checkpoint's state or action slot width differs, e.g. at native 53/56-D slots from the
# release's 132-D ones (CategorySpecificLinear weights are (slots, in, out)).
WIDTH_DEPENDENT = [
    WidthDependent(r"state_encoder\.layer1\.(weight|bias)", "state_encoder.layer1.weight", 1),
    WidthDependent(r"action_encoder\.w1\.(weight|bias)", "action_encoder.w1.weight", 1),
    WidthDependent(r"action_decoder\.layer2\.(weight|bias)", "action_decoder.layer2.weight", 2),
]
# an LM head is the tied copy of the token embeddings (Qwen3-VL-2B ties them)
TIED_LM_HEAD = [r"(.*\.)?lm_head\.weight"]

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
        rules.append(
            (
                rf"{src_prefix}\.(\d+)\.{pattern}",
                rf"{dst_prefix}.\1." + target.replace(r"\1", r"\2"),
            )
        )
    return rules


def action_head_rules(prefix: str = "action_head") -> list[KeyRule]:
    p = prefix.replace(".", r"\.")
    t = rf"{p}\.model\.timestep_encoder\.timestep_embedder"
    rules: list[KeyRule] = [
        (rf"{p}\.vlln\.(weight|bias)", r"vl_norm.\1"),
        (rf"{t}\.linear_1\.(weight|bias)", r"dit.time_embed.fc1.\1"),
        (rf"{t}\.linear_2\.(weight|bias)", r"dit.time_embed.fc2.\1"),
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


def qwen3vl_rules(prefix: str, select_layer: int | None = None) -> list[KeyRule]:
    """A Qwen3VLForConditionalGeneration state dict under `prefix` (may be empty). LLM layers
    from `select_layer` up are dropped on purpose; the LM head is the tied embedding."""
    p = (prefix.replace(".", r"\.") + r"\.") if prefix else ""
    rules: list[KeyRule] = []
    if select_layer is not None:
        # layer indices >= select_layer: any number with more digits, or the same digits and larger
        rules.append((rf"{p}model\.language_model\.layers\.({_at_least(select_layer)})\..*", None))
    rules += [
        (rf"{p}lm_head\.weight", r"vlm.language_model.embed_tokens.weight"),
        (rf"{p}model\.(visual\..*)", r"vlm.\1"),
        (rf"{p}model\.(language_model\..*)", r"vlm.\1"),
    ]
    return rules


def _at_least(n: int) -> str:
    """A regex alternation of the decimal integers >= n (n small)."""
    return "|".join([str(i) for i in range(n, 10 ** len(str(n)))] + [rf"\d{{{len(str(n)) + 1},}}"])


def own_rules() -> list[KeyRule]:
    return [(r"(.*)", r"\1")]


def key_map(layout_name: str, select_layer: int | None = None) -> list[KeyRule]:
    if layout_name == "n1d7":
        return qwen3vl_rules("backbone.model", select_layer) + action_head_rules()
    if layout_name == "qwen3vl":
        return qwen3vl_rules("", select_layer)
    if layout_name == "dexroam":
        return own_rules()
    if layout_name == "n1d5":
        raise PretrainedLoadError(N1D5_REFUSAL)
    raise ValueError(
        f"unknown checkpoint layout {layout_name!r}; expected n1d7, qwen3vl or dexroam"
    )


N1D5_REFUSAL = (
    "GR00T N1.5 checkpoint: its backbone is Eagle 2.5 (SigLIP + Qwen3-1.7B + mlp1), which this "
    "policy does not build (its backbone is Qwen3-VL, as GR00T N1.7), and its action head was "
    "trained on Eagle features, so it is not loaded onto another backbone. Use a GR00T N1.7 "
    "checkpoint (nvidia/GR00T-N1.7-3B or a LeRobot 0.7 `groot` checkpoint)."
)

_PREFIXES = ("_groot_model.", "model.")


def strip_prefix(state: Mapping[str, Tensor]) -> tuple[dict[str, Tensor], str]:
    """Drop a wrapper prefix every key shares (`_groot_model.`: LeRobot's GrootPolicy,
    `model.`: a policy around the network) -> (state, the prefix removed or "")."""
    for prefix in _PREFIXES:
        if state and all(k.startswith(prefix) for k in state):
            return {k[len(prefix) :]: v for k, v in state.items()}, prefix
    return dict(state), ""


def detect_layout(state: Mapping[str, Tensor]) -> str:
    """n1d5 / n1d7 / qwen3vl / dexroam from the (prefix-free) tensor names."""
    keys = list(state)
    if any(k.startswith("backbone.eagle_model.") for k in keys):
        return "n1d5"
    if any(k.startswith(("action_head.", "backbone.model.")) for k in keys):
        return "n1d7"
    if any(k.startswith(("vlm.", "dit.", "action_decoder.")) for k in keys):
        return "dexroam"
    if any(k.startswith(("model.visual.", "model.language_model.")) for k in keys):
        return "qwen3vl"
    raise PretrainedLoadError(f"unrecognized checkpoint layout; first keys: {keys[:5]}")


def _n1d5_refusal(state: Mapping[str, Tensor]) -> PretrainedLoadError:
    eagle = [k for k in state if k.startswith("backbone.eagle_model.")]
    head = [k for k in state if k.startswith("action_head.")]
    groups = key_groups(
        [re.sub(r"^(backbone\.eagle_model\.[a-z_0-9]+)\..*", r"\1", k) for k in eagle]
    )
    return PretrainedLoadError(
        f"{N1D5_REFUSAL}\n  Eagle 2.5 backbone tensors: {len(eagle)} ({', '.join(groups)}); "
        f"action head tensors: {len(head)} (not loaded)"
    )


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


def load_groot_state(
    model: torch.nn.Module, state: Mapping[str, Tensor], config, *, layout_name: str = "auto"
) -> LoadReport:
    """Map one checkpoint's tensors into `model` (not strict; `load_pretrained` checks)."""
    state, _ = strip_prefix(state)
    detected = detect_layout(state)
    if detected == "n1d5" or layout_name == "n1d5":  # whatever layout the config names
        raise _n1d5_refusal(state)
    name = detected if layout_name == "auto" else layout_name
    if name in ("n1d7", "dexroam"):
        state = select_embodiment_slots(state, getattr(config, "pretrained_embodiment_slots", None))
    return load_with_key_map(model, state, key_map(name, config.select_layer), tied=TIED_LM_HEAD)


def declared_reinit(config, report: LoadReport) -> list[str]:
    """What `report` may re-initialize: `pretrained_reinit` as written, or by default
    (`None`) the width-dependent projections where this checkpoint's widths differ."""
    if config.pretrained_reinit is not None:
        return list(config.pretrained_reinit)
    return width_reinit(report, WIDTH_DEPENDENT)


def load_pretrained(model: torch.nn.Module, config) -> dict[str, LoadReport]:
    """Load `config.pretrained_vlm_path` then `config.pretrained_groot_path` (either optional),
    then (with `config.pretrained_strict`) check them together: a model tensor is missing only
    if neither load filled it."""
    reports: dict[str, LoadReport] = {}
    if config.pretrained_vlm_path:
        state = read_state_dict(Path(config.pretrained_vlm_path))
        reports["vlm"] = load_groot_state(model, state, config, layout_name="qwen3vl")
    if config.pretrained_groot_path:
        state = read_state_dict(Path(config.pretrained_groot_path))
        reports["groot"] = load_groot_state(
            model, state, config, layout_name=config.pretrained_groot_layout
        )
    for name, rep in reports.items():
        logger.warning("dexroam_groot pretrained (%s):\n%s", name, rep.summary())
    if config.pretrained_strict and reports:
        check_combined(reports, config)
    return reports


def check_combined(reports: dict[str, LoadReport], config) -> None:
    """Strict check of one or two loads into the same model."""
    filled = set().union(*(r.loaded for r in reports.values()))
    for name, rep in reports.items():
        other = LoadReport(
            loaded=rep.loaded,
            reinitialized=rep.reinitialized,
            unused=rep.unused,
            dropped=rep.dropped,
            missing=[
                k
                for k in rep.missing
                if k not in filled and all(k in r.missing for r in reports.values())
            ],
        )
        path = config.pretrained_vlm_path if name == "vlm" else config.pretrained_groot_path
        check_report(
            other,
            expected_reinit=declared_reinit(config, rep),
            allow_unused=config.pretrained_allow_unused,
            allow_missing=config.pretrained_allow_missing,
            source=str(path),
        )
