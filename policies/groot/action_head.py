"""GR00T-style action head pieces (our own implementation of the Isaac-GR00T N1.5-N1.7 design).

- `CategorySpecificLinear` / `CategorySpecificMLP`: one weight set per embodiment id.
- `MultiEmbodimentActionEncoder`: noisy action + sinusoidal timestep -> token (W1, W2, W3).
- `TransformerBlock`: (Ada)LayerNorm -> attention (self, or cross to VL tokens) -> LayerNorm -> GELU MLP.
- `SelfAttentionAdapter`: the small VL self-attention stack after the VL LayerNorm.
- `AlternatingDiT`: cross-attention (even blocks) alternating with self-attention (odd blocks),
  AdaLayerNorm on the timestep embedding; with `alternate_vl=True` cross-attention blocks
  alternate between text tokens and image tokens (N1.6/N1.7's AlternateVLDiT).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn


class CategorySpecificLinear(nn.Module):
    def __init__(self, num_categories: int, in_dim: int, out_dim: int) -> None:
        super().__init__()
        # std in_dim^-0.5 keeps activations O(1) at any width; GR00T's fixed 0.02 is the same
        # scale at its width 1536 (0.026) but makes signals vanish in narrow (tiny) configs.
        self.weight = nn.Parameter(torch.randn(num_categories, in_dim, out_dim) * in_dim**-0.5)
        self.bias = nn.Parameter(torch.zeros(num_categories, out_dim))

    def forward(self, x: Tensor, category: Tensor) -> Tensor:
        """x (B, T, in), category (B,) long -> (B, T, out)."""
        return torch.bmm(x, self.weight[category]) + self.bias[category].unsqueeze(1)


class CategorySpecificMLP(nn.Module):
    def __init__(self, num_categories: int, in_dim: int, hidden_dim: int, out_dim: int) -> None:
        super().__init__()
        self.layer1 = CategorySpecificLinear(num_categories, in_dim, hidden_dim)
        self.layer2 = CategorySpecificLinear(num_categories, hidden_dim, out_dim)

    def forward(self, x: Tensor, category: Tensor) -> Tensor:
        return self.layer2(F.relu(self.layer1(x, category)), category)


def sinusoid(values: Tensor, dim: int) -> Tensor:
    """(...,) -> (..., dim): [sin, cos] of values * 10000^(-k/half) (GR00T's action-encoder
    encoding; the float32 operation order of Isaac-GR00T N1.7, so buckets embed bit-identically)."""
    half = dim // 2
    step = torch.log(torch.tensor(10000.0)) / half
    exponent = -torch.arange(half, dtype=torch.float32, device=values.device) * step.to(
        values.device
    )
    arg = values.float().unsqueeze(-1) * exponent.exp()
    return torch.cat([torch.sin(arg), torch.cos(arg)], dim=-1)


class MultiEmbodimentActionEncoder(nn.Module):
    def __init__(self, action_dim: int, width: int, num_categories: int) -> None:
        super().__init__()
        self.width = width
        self.w1 = CategorySpecificLinear(num_categories, action_dim, width)
        self.w2 = CategorySpecificLinear(num_categories, 2 * width, width)
        self.w3 = CategorySpecificLinear(num_categories, width, width)

    def forward(self, actions: Tensor, timestep: Tensor, category: Tensor) -> Tensor:
        """actions (B, T, d), timestep (B,) discretized, category (B,) -> (B, T, width)."""
        a = self.w1(actions, category)
        tau = sinusoid(timestep[:, None].expand(-1, actions.shape[1]), self.width).to(a.dtype)
        x = F.silu(self.w2(torch.cat([a, tau], dim=-1), category))
        return self.w3(x, category)


class TimestepEmbedding(nn.Module):
    """Discretized timestep -> 256-channel sinusoid (cos first, frequency shift 1, as diffusers'
    `Timesteps(256, flip_sin_to_cos=True, downscale_freq_shift=1)`) -> MLP."""

    def __init__(self, dim: int, channels: int = 256) -> None:
        super().__init__()
        self.channels = channels
        self.fc1 = nn.Linear(channels, dim)
        self.fc2 = nn.Linear(dim, dim)

    def forward(self, timestep: Tensor) -> Tensor:
        half = self.channels // 2
        exponent = (
            -math.log(10000.0)
            * torch.arange(half, device=timestep.device, dtype=torch.float32)
            / (half - 1)
        )
        arg = timestep.float()[:, None] * torch.exp(exponent)[None]
        emb = torch.cat([torch.cos(arg), torch.sin(arg)], dim=-1).to(self.fc1.weight.dtype)
        return self.fc2(F.silu(self.fc1(emb)))


class AdaLayerNorm(nn.Module):
    """LayerNorm without affine, modulated by the timestep embedding: x * (1 + scale) + shift."""

    def __init__(self, dim: int, eps: float = 1e-5) -> None:
        super().__init__()
        self.linear = nn.Linear(dim, 2 * dim)
        self.norm = nn.LayerNorm(dim, eps=eps, elementwise_affine=False)

    def forward(self, x: Tensor, temb: Tensor) -> Tensor:
        scale, shift = self.linear(F.silu(temb)).chunk(2, dim=-1)
        return self.norm(x) * (1 + scale[:, None]) + shift[:, None]


class Attention(nn.Module):
    def __init__(
        self, dim: int, heads: int, head_dim: int, kv_dim: int | None = None, dropout: float = 0.0
    ) -> None:
        super().__init__()
        inner = heads * head_dim
        self.heads, self.head_dim, self.dropout = heads, head_dim, dropout
        self.q = nn.Linear(dim, inner)
        self.k = nn.Linear(kv_dim or dim, inner)
        self.v = nn.Linear(kv_dim or dim, inner)
        self.o = nn.Linear(inner, dim)

    def forward(
        self, x: Tensor, context: Tensor | None = None, key_mask: Tensor | None = None
    ) -> Tensor:
        """key_mask (B, S) bool, True = attend. Rows with no valid key attend to all (no NaN)."""
        ctx = x if context is None else context
        b, n, _ = x.shape
        q = self.q(x).view(b, n, self.heads, self.head_dim).transpose(1, 2)
        k = self.k(ctx).view(b, ctx.shape[1], self.heads, self.head_dim).transpose(1, 2)
        v = self.v(ctx).view(b, ctx.shape[1], self.heads, self.head_dim).transpose(1, 2)
        mask = None
        if key_mask is not None:
            key_mask = key_mask.bool() | ~key_mask.bool().any(dim=1, keepdim=True)
            mask = key_mask[:, None, None, :]
        out = F.scaled_dot_product_attention(
            q, k, v, attn_mask=mask, dropout_p=self.dropout if self.training else 0.0
        )
        return self.o(out.transpose(1, 2).reshape(b, n, -1))


class FeedForward(nn.Module):
    def __init__(self, dim: int, mult: int = 4, dropout: float = 0.0) -> None:
        super().__init__()
        self.fc1 = nn.Linear(dim, mult * dim)
        self.fc2 = nn.Linear(mult * dim, dim)
        self.drop = nn.Dropout(dropout)

    def forward(self, x: Tensor) -> Tensor:
        return self.fc2(self.drop(F.gelu(self.fc1(x), approximate="tanh")))


class TransformerBlock(nn.Module):
    """Pre-norm block: norm1 -> attention (+ residual) -> norm2 -> MLP (+ residual).
    `ada=True`: norm1 is AdaLayerNorm(temb), norm2 has no affine (GR00T DiT);
    `ada=False`: both LayerNorms affine (GR00T's vl_self_attention)."""

    def __init__(
        self,
        dim: int,
        heads: int,
        head_dim: int,
        *,
        kv_dim: int | None = None,
        ada: bool = True,
        dropout: float = 0.0,
    ) -> None:
        super().__init__()
        self.ada = ada
        self.norm1 = AdaLayerNorm(dim) if ada else nn.LayerNorm(dim)
        self.attn = Attention(dim, heads, head_dim, kv_dim=kv_dim)
        self.norm2 = nn.LayerNorm(dim, elementwise_affine=not ada)
        self.ff = FeedForward(dim, dropout=dropout)
        # as the release's diffusers blocks: the attention output is dropped out twice (the
        # attention's own output dropout, then the block's final dropout), the MLP after its
        # activation and after its output projection
        self.attn_drop = nn.Dropout(dropout)
        self.drop = nn.Dropout(dropout)

    def forward(
        self,
        x: Tensor,
        temb: Tensor | None = None,
        context: Tensor | None = None,
        key_mask: Tensor | None = None,
    ) -> Tensor:
        h = self.norm1(x, temb) if self.ada else self.norm1(x)
        x = x + self.drop(self.attn_drop(self.attn(h, context, key_mask)))
        return x + self.drop(self.ff(self.norm2(x)))


class SelfAttentionAdapter(nn.Module):
    """GR00T's vl_self_attention (N1.7: 4 layers x 32 heads x 64). As in the release it attends
    over every VL token, padding included (no mask). Its residual branches start closed
    (attention-output and MLP-output projections zero-initialized), so a fresh adapter is the
    identity until trained; a pretrained checkpoint overwrites it with its weights."""

    def __init__(
        self, dim: int, layers: int, heads: int, head_dim: int, dropout: float = 0.0
    ) -> None:
        super().__init__()
        self.blocks = nn.ModuleList(
            TransformerBlock(dim, heads, head_dim, ada=False, dropout=dropout)
            for _ in range(layers)
        )
        for block in self.blocks:
            for out in (block.attn.o, block.ff.fc2):
                nn.init.zeros_(out.weight)
                nn.init.zeros_(out.bias)

    def forward(self, x: Tensor, key_mask: Tensor | None = None) -> Tensor:
        """key_mask None (the release's behaviour) attends to all tokens."""
        for block in self.blocks:
            x = block(x, key_mask=key_mask)
        return x


class AlternatingDiT(nn.Module):
    def __init__(
        self,
        *,
        layers: int,
        heads: int,
        head_dim: int,
        context_dim: int,
        output_dim: int,
        dropout: float = 0.0,
        alternate_vl: bool = True,
        attend_text_every_n_blocks: int = 2,
    ) -> None:
        super().__init__()
        dim = heads * head_dim
        self.alternate_vl = alternate_vl
        self.attend_text_every_n_blocks = attend_text_every_n_blocks
        self.time_embed = TimestepEmbedding(dim)
        self.blocks = nn.ModuleList(
            TransformerBlock(
                dim, heads, head_dim, kv_dim=context_dim if i % 2 == 0 else None, dropout=dropout
            )
            for i in range(layers)
        )
        self.norm_out = nn.LayerNorm(dim, eps=1e-6, elementwise_affine=False)
        self.out_modulation = nn.Linear(dim, 2 * dim)
        self.out_proj = nn.Linear(dim, output_dim)

    def forward(
        self,
        x: Tensor,
        context: Tensor,
        timestep: Tensor,
        context_mask: Tensor,
        image_mask: Tensor,
        token_mask: Tensor | None = None,
    ) -> Tensor:
        """token_mask (B, T) bool: which of x's tokens self-attention may attend to (padded
        action steps excluded), None = all."""
        temb = self.time_embed(timestep)
        text_keys, image_keys = context_mask & ~image_mask, context_mask & image_mask
        for i, block in enumerate(self.blocks):
            if i % 2 == 1:
                x = block(
                    x, temb, key_mask=token_mask
                )  # self-attention over [state, (future), action]
                continue
            if not self.alternate_vl:
                keys = context_mask
            elif i % (2 * self.attend_text_every_n_blocks) == 0:
                keys = text_keys
            else:
                keys = image_keys
            x = block(x, temb, context=context, key_mask=keys)
        shift, scale = self.out_modulation(F.silu(temb)).chunk(2, dim=-1)
        x = self.norm_out(x) * (1 + scale[:, None]) + shift[:, None]
        return self.out_proj(x)
