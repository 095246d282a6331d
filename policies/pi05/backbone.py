"""PaliGemma VLM + Gemma action expert with attention shared per layer (openpi pi0.5).

The two streams keep separate weights (norms, q/k/v/o projections, MLPs) but attend jointly:
in every layer the prefix (image + language tokens, VLM weights) and the suffix (action tokens,
expert weights) project their own queries/keys/values, the sequences are concatenated, one
attention runs under the block mask, and each stream takes its slice of the output back through
its own o_proj and MLP. The modules are stock `transformers` 5 classes built from config
(SiglipVisionModel, GemmaModel, GemmaDecoderLayer); only the layer loop is ours, because stock
GemmaModel cannot run two weight sets inside one attention.

The expert's RMSNorms are adaptive (adaRMSNorm): a dense layer maps the time conditioning to
(scale, shift, gate); it is zero-initialized, so at init the norm is a plain (unit-weight)
RMSNorm and every gate is 0 (adaLN-Zero: the expert's residual branches start closed).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch.utils.checkpoint import checkpoint
from transformers import GemmaConfig, SiglipVisionConfig, SiglipVisionModel
from transformers.models.gemma.modeling_gemma import GemmaDecoderLayer, GemmaModel, rotate_half

from dexroam_train.policies.pi05.configuration_pi05 import DexroamPi05Config


def vision_config(cfg: DexroamPi05Config) -> SiglipVisionConfig:
    """SigLIP config as in PaliGemma-3B-pt-224 (no MAP head, tanh-GELU)."""
    return SiglipVisionConfig(
        hidden_size=cfg.vision_width,
        intermediate_size=cfg.vision_mlp_dim,
        num_hidden_layers=cfg.vision_depth,
        num_attention_heads=cfg.vision_num_heads,
        image_size=cfg.image_size,
        patch_size=cfg.vision_patch_size,
        hidden_act="gelu_pytorch_tanh",
        layer_norm_eps=1e-6,
        vision_use_head=False,
    )


def gemma_config(cfg: DexroamPi05Config, *, width: int, mlp_dim: int) -> GemmaConfig:
    return GemmaConfig(
        vocab_size=cfg.vocab_size,
        hidden_size=width,
        intermediate_size=mlp_dim,
        num_hidden_layers=cfg.vlm_depth,
        num_attention_heads=cfg.num_heads,
        num_key_value_heads=cfg.num_kv_heads,
        head_dim=cfg.head_dim,
        hidden_activation="gelu_pytorch_tanh",
        hidden_act="gelu_pytorch_tanh",
        rms_norm_eps=cfg.rms_norm_eps,
        rope_theta=cfg.rope_theta,
        attention_bias=False,
    )


# Additive logit of a masked key in eager attention (openpi's / LeRobot's constant; a fully masked
# row then spreads uniformly instead of producing NaN)
MASKED_LOGIT = -2.3819763e38


class AdaRMSNorm(nn.Module):
    """RMSNorm whose scale/shift/gate come from a conditioning vector (openpi adaRMS)."""

    def __init__(self, dim: int, cond_dim: int, eps: float = 1e-6):
        super().__init__()
        self.eps = eps
        self.dense = nn.Linear(cond_dim, 3 * dim, bias=True)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        # Zero init (openpi JAX: Dense(kernel_init=zeros), bias zeros): identity modulation, gate 0.
        nn.init.zeros_(self.dense.weight)
        nn.init.zeros_(self.dense.bias)

    def forward(self, x: Tensor, cond: Tensor) -> tuple[Tensor, Tensor]:
        dtype = x.dtype
        xf = x.float()
        normed = xf * torch.rsqrt(xf.pow(2).mean(-1, keepdim=True) + self.eps)
        modulation = self.dense(cond.to(self.dense.weight.dtype))
        if x.dim() == 3:
            modulation = modulation[:, None, :]
        scale, shift, gate = modulation.chunk(3, dim=-1)
        out = normed * (1.0 + scale.float()) + shift.float()  # LeRobot's op order (no fused FMA)
        return out.to(dtype), gate.to(dtype)


def _plain_norm(norm: nn.Module, x: Tensor, cond: Tensor | None) -> tuple[Tensor, Tensor | None]:
    """Apply a stream's norm; adaRMS takes the condition and returns a gate, plain RMSNorm not."""
    if isinstance(norm, AdaRMSNorm):
        if cond is None:
            raise ValueError("adaRMSNorm of the action expert needs the time condition")
        return norm(x, cond)
    return norm(x), None


def _gated_residual(x: Tensor, y: Tensor, gate: Tensor | None) -> Tensor:
    return x + y if gate is None else x + y * gate


class ActionExpert(nn.Module):
    """Gemma decoder layers (no token embedding) whose norms are adaRMSNorm on the time cond."""

    def __init__(self, config: GemmaConfig, cond_dim: int):
        super().__init__()
        self.config = config
        self.layers = nn.ModuleList(
            GemmaDecoderLayer(config, i) for i in range(config.num_hidden_layers)
        )
        eps = config.rms_norm_eps
        for layer in self.layers:
            layer.input_layernorm = AdaRMSNorm(config.hidden_size, cond_dim, eps)
            layer.post_attention_layernorm = AdaRMSNorm(config.hidden_size, cond_dim, eps)
        self.norm = AdaRMSNorm(config.hidden_size, cond_dim, eps)


@dataclass
class Stream:
    """One token stream entering the shared layer loop."""

    hidden: Tensor  # (B, L, width)
    cond: Tensor | None  # adaRMS condition (B, cond_dim) for the expert, None for the VLM


class PaliGemmaWithExpert(nn.Module):
    """SigLIP + projector + Gemma (prefix) and the Gemma action expert (suffix)."""

    def __init__(self, cfg: DexroamPi05Config):
        super().__init__()
        if cfg.vocab_size is None:
            raise ValueError("DexroamPi05Config.vocab_size is unset (tokenizer not resolved)")
        self.vision_tower = SiglipVisionModel(vision_config(cfg))
        self.multi_modal_projector = nn.Linear(cfg.vision_width, cfg.vlm_width, bias=True)
        self.language_model = GemmaModel(
            gemma_config(cfg, width=cfg.vlm_width, mlp_dim=cfg.vlm_mlp_dim)
        )
        expert_cfg = gemma_config(cfg, width=cfg.expert_width, mlp_dim=cfg.expert_mlp_dim)
        self.expert = ActionExpert(expert_cfg, cond_dim=cfg.expert_width)
        self.num_layers = cfg.vlm_depth
        self.head_dim = cfg.head_dim
        self.gradient_checkpointing = cfg.gradient_checkpointing
        self.attention_implementation = cfg.attention_implementation

    def prefix_output_only_parameters(self) -> list[nn.Parameter]:
        """Parameters that only feed the prefix output, which the actions never read: the last
        VLM layer's query, output projection, post-attention norm and MLP, and the final norm
        (that layer's keys/values are all the suffix uses). They get no gradient by structure."""
        last = self.language_model.layers[self.num_layers - 1]
        modules = [
            last.self_attn.q_proj,
            last.self_attn.o_proj,
            last.post_attention_layernorm,
            last.mlp,
            self.language_model.norm,
        ]
        return [p for m in modules for p in m.parameters()]

    # ---- embeddings ----
    def embed_image(self, pixel_values: Tensor) -> Tensor:
        """(B, 3, S, S) in [-1, 1] -> (B, num_patches, vlm_width).

        Unlike transformers' PaliGemma `get_image_features`, no 1/sqrt(width) scaling: openpi's
        patched PaliGemma (and its JAX original) feed the projected SigLIP tokens unscaled.
        """
        dtype = self.multi_modal_projector.weight.dtype
        # float32 weights under bfloat16 too (LeRobot); serving on CUDA runs them under bf16
        # autocast as LeRobot's pi05 does (training keeps float32 math)
        autocast = (
            not self.training
            and pixel_values.device.type == "cuda"
            and self.backbone_dtype == torch.bfloat16
        )
        with torch.autocast("cuda", dtype=torch.bfloat16, enabled=autocast):
            feats = self.vision_tower(pixel_values=pixel_values.to(dtype)).last_hidden_state
            return self.multi_modal_projector(feats).to(dtype)

    @property
    def backbone_dtype(self) -> torch.dtype:
        """The dtype of the Gemma layers (the activations between layers)."""
        return self.language_model.layers[0].self_attn.q_proj.weight.dtype

    def embed_tokens(self, tokens: Tensor) -> Tensor:
        # transformers 5's Gemma embedding applies Gemma's sqrt(width) normalizer itself
        return self.language_model.embed_tokens(tokens)

    # ---- shared-attention layer loop ----
    def _layer_pairs(self, layer_idx: int) -> tuple[nn.Module, nn.Module]:
        return self.language_model.layers[layer_idx], self.expert.layers[layer_idx]

    def _attention(self, q: Tensor, k: Tensor, v: Tensor, mask: Tensor) -> Tensor:
        """q (B, H, Lq, D); k, v (B, KV, Lk, D); mask bool (B, Lq, Lk) -> (B, Lq, H*D)."""
        groups = q.shape[1] // k.shape[1]
        if groups > 1:  # GQA: share each KV head across its query group
            k = k.repeat_interleave(groups, dim=1)
            v = v.repeat_interleave(groups, dim=1)
        scale = self.head_dim**-0.5
        if self.attention_implementation == "sdpa":
            out = F.scaled_dot_product_attention(
                q, k, v, attn_mask=mask[:, None, :, :], scale=scale
            )
        else:  # LeRobot's / transformers' eager attention, op for op (float32 softmax)
            bias = torch.where(mask[:, None, :, :], 0.0, MASKED_LOGIT)
            weights = torch.matmul(q, k.transpose(2, 3)) * scale + bias
            weights = F.softmax(weights, dim=-1, dtype=torch.float32).to(q.dtype)
            out = torch.matmul(weights, v)
        b, h, lq, d = out.shape
        return out.transpose(1, 2).reshape(b, lq, h * d)

    def _layer(
        self,
        layer_idx: int,
        streams: list[Stream | None],
        mask: Tensor,
        cos: Tensor,
        sin: Tensor,
        past_kv: tuple[Tensor, Tensor] | None,
        drop_prefix_out: bool = False,
    ) -> tuple[list[Stream | None], tuple[Tensor, Tensor]]:
        """One shared-attention layer. With `drop_prefix_out` (last layer, prefix output unused)
        the prefix only contributes keys/values: no prefix queries, o_proj or MLP are run."""
        layers = self._layer_pairs(layer_idx)
        qs, ks, vs, gates = [], [], [], []
        for idx, (layer, stream) in enumerate(zip(layers, streams, strict=True)):
            if stream is None:
                gates.append(None)
                continue
            h, gate = _plain_norm(layer.input_layernorm, stream.hidden, stream.cond)
            gates.append(gate)
            attn = layer.self_attn
            shape = (*h.shape[:-1], -1, self.head_dim)
            if not (drop_prefix_out and idx == 0):
                qs.append(attn.q_proj(h).view(shape).transpose(1, 2))
            ks.append(attn.k_proj(h).view(shape).transpose(1, 2))
            vs.append(attn.v_proj(h).view(shape).transpose(1, 2))
        k = ks[0] if len(ks) == 1 else torch.cat(ks, dim=2)  # one stream: no copy
        v = vs[0] if len(vs) == 1 else torch.cat(vs, dim=2)
        k = _rope(k, cos, sin)
        new_kv = (k, v)
        if not qs:  # prefix-only pass, last layer: only its keys/values are needed
            return [None, None], new_kv
        # queries are the last tokens of the sequence (the prefix's are skipped when dropped)
        skip = streams[0].hidden.shape[1] if (drop_prefix_out and streams[0] is not None) else 0
        q = qs[0] if len(qs) == 1 else torch.cat(qs, dim=2)
        q = _rope(q, cos[:, skip:], sin[:, skip:])
        if past_kv is not None:  # cached prefix keys/values come first in the sequence
            k = torch.cat([past_kv[0], k], dim=2)
            v = torch.cat([past_kv[1], v], dim=2)
        att = self._attention(q, k, v, mask[:, skip:] if skip else mask)

        out: list[Stream | None] = []
        start = 0
        for idx, (layer, stream, gate) in enumerate(zip(layers, streams, gates, strict=True)):
            if stream is None or (drop_prefix_out and idx == 0):
                out.append(None)
                continue
            end = start + stream.hidden.shape[1]
            o = layer.self_attn.o_proj(att[:, start:end].to(layer.self_attn.o_proj.weight.dtype))
            start = end
            h = _gated_residual(stream.hidden, o, gate)
            normed, gate2 = _plain_norm(layer.post_attention_layernorm, h, stream.cond)
            h = _gated_residual(h, layer.mlp(normed), gate2)
            out.append(Stream(h, stream.cond))
        return out, new_kv

    def forward(
        self,
        prefix: Tensor | None,
        suffix: Tensor | None,
        attention_mask: Tensor,
        position_ids: Tensor,
        adarms_cond: Tensor | None = None,
        past_key_values: list[tuple[Tensor, Tensor]] | None = None,
        return_kv: bool = False,
        prefix_output: bool = True,
    ) -> tuple[Tensor | None, Tensor | None, list[tuple[Tensor, Tensor]] | None]:
        """Run both streams (or one) through all layers.

        attention_mask: bool (B, L_query, L_key) over [cached prefix?] + prefix + suffix keys.
        position_ids: (B, L_query) positions of the query tokens (prefix then suffix).
        past_key_values: per-layer (k, v) of an earlier prefix-only pass (post-RoPE).
        prefix_output: False skips what only the prefix output needs (the last layer's prefix
        queries, o_proj and MLP, and the final norm); the actions do not depend on it.
        Returns (prefix_out, suffix_out, kv) with the final norms applied; kv only if return_kv.
        """
        streams: list[Stream | None] = [
            Stream(prefix, None) if prefix is not None else None,
            Stream(suffix, adarms_cond) if suffix is not None else None,
        ]
        ref = prefix if prefix is not None else suffix
        cos, sin = self.language_model.rotary_emb(ref, position_ids)
        kv_out: list[tuple[Tensor, Tensor]] = []
        for i in range(self.num_layers):
            past = past_key_values[i] if past_key_values is not None else None
            drop = (not prefix_output) and prefix is not None and i == self.num_layers - 1
            if self.gradient_checkpointing and self.training:
                streams, kv = checkpoint(
                    self._layer,
                    i,
                    streams,
                    attention_mask,
                    cos,
                    sin,
                    past,
                    drop,
                    use_reentrant=False,
                )
            else:
                streams, kv = self._layer(i, streams, attention_mask, cos, sin, past, drop)
            if return_kv:
                kv_out.append(kv)
        prefix_out = suffix_out = None
        if streams[0] is not None:
            prefix_out = self.language_model.norm(streams[0].hidden)
        if streams[1] is not None:
            suffix_out, _ = self.expert.norm(streams[1].hidden, adarms_cond)
        return prefix_out, suffix_out, (kv_out if return_kv else None)


def _rope(x: Tensor, cos: Tensor, sin: Tensor) -> Tensor:
    """Rotary embedding of (B, heads, L, D) with transformers' Gemma convention (rotate_half)."""
    cos, sin = cos.unsqueeze(1), sin.unsqueeze(1)
    return (x * cos) + (rotate_half(x) * sin)


def make_att_2d_masks(pad_masks: Tensor, ar_masks: Tensor) -> Tensor:
    """big_vision/openpi block mask: token i sees valid token j iff cumsum(ar)[j] <= cumsum(ar)[i].

    ar = 0 continues the current block (bidirectional inside it); ar = 1 opens a new block that
    earlier tokens cannot see. Padded query rows see only themselves (their output is unused and
    this keeps softmax finite without leaking anything).
    """
    cumsum = torch.cumsum(ar_masks.long(), dim=1)
    att = cumsum[:, None, :] <= cumsum[:, :, None]
    pad2d = pad_masks[:, None, :] & pad_masks[:, :, None]
    eye = torch.eye(pad_masks.shape[1], dtype=torch.bool, device=pad_masks.device)[None]
    return (att & pad2d) | (eye & ~pad_masks[:, :, None])
