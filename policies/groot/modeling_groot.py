"""GR00T-style VLA policy: frozen Qwen3-VL features from LLM layer k -> LayerNorm -> self-attention
adapter -> DiT (cross-attention to VL tokens alternating with self-attention, AdaLayerNorm on the
timestep) over [state token, (future tokens), action tokens], embodiment-specific encoders and
decoder, flow matching with 4 Euler steps (Isaac-GR00T N1.7 design, our implementation; numerically
the network LeRobot 0.7's `groot` builds, tests/policies/groot/test_lerobot_parity.py).

Batch contract (after the preprocessor): both stereo views (B, 3, H, W) in [0, 1], normalized
`observation.state` (B, 53), the prompt tokens `observation.language.tokens` / `.attention_mask`
(built by processor_groot: N1.7's chat-formatted prompt), normalized `action` (B, H, 56) +
`action_is_pad` (B, H) for training, optional `source_id` (B,) -> embodiment id via
`config.embodiment_of_source`. State and action are zero-padded to the slot widths
`max_state_dim` / `max_action_dim` (132 for the N1.7 release) inside the model; outputs are 56-D.
"""

from __future__ import annotations

from collections import deque
from contextlib import nullcontext
from contextvars import ContextVar
from typing import Any

import torch
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import OBS_LANGUAGE_ATTENTION_MASK, OBS_LANGUAGE_TOKENS
from torch import Tensor, nn
from transformers import Qwen3VLConfig, Qwen3VLModel

from dexroam_train.core import layout
from dexroam_train.policies.common import flow_matching as fm
from dexroam_train.policies.common import vision
from dexroam_train.policies.common.compile import SamplingStep
from dexroam_train.policies.groot import processor_groot as _processor  # noqa: F401  (registers steps)
from dexroam_train.policies.groot.action_head import (
    AlternatingDiT,
    CategorySpecificMLP,
    MultiEmbodimentActionEncoder,
    SelfAttentionAdapter,
)
from dexroam_train.policies.groot.configuration_groot import DexroamGrootConfig


def build_vlm_config(config: DexroamGrootConfig) -> Qwen3VLConfig:
    """The Qwen3-VL config of the backbone, truncated to `select_layer` LLM layers (layers above
    the feature layer never run, as Isaac-GR00T's Qwen3Backbone pops them)."""
    text = dict(config.vlm_text_config)
    text["num_hidden_layers"] = config.select_layer
    return Qwen3VLConfig(
        text_config=text,
        vision_config=dict(config.vlm_vision_config),
        image_token_id=config.image_token_id,
        vision_start_token_id=config.vision_start_token_id,
        vision_end_token_id=config.vision_end_token_id,
        tie_word_embeddings=text.get("tie_word_embeddings", True),
    )


class DexroamGrootModel(nn.Module):
    """The network; `DexroamGrootPolicy` adds the LeRobot interface around it."""

    def __init__(self, config: DexroamGrootConfig) -> None:
        super().__init__()
        self.config = config
        c = config
        self.vlm = Qwen3VLModel(build_vlm_config(c))
        # GR00T reads the *pre*-final-norm output of layer k (captured from the last kept layer);
        # the final norm stays as a module so that the release's tensors map one to one.
        d_vl = c.backbone_embedding_dim
        self.vl_norm = nn.LayerNorm(d_vl) if c.use_vlln else nn.Identity()
        self.vl_adapter = SelfAttentionAdapter(
            d_vl,
            c.vl_self_attention_layers,
            c.vl_self_attention_heads,
            c.vl_self_attention_head_dim,
            c.dropout,
        )
        e, width = c.num_embodiments, c.input_embedding_dim
        self.state_encoder = CategorySpecificMLP(e, c.max_state_dim, c.hidden_size, width)
        self.action_encoder = MultiEmbodimentActionEncoder(c.max_action_dim, width, e)
        self.action_decoder = CategorySpecificMLP(e, c.hidden_size, c.hidden_size, c.max_action_dim)
        self.position_embedding = nn.Embedding(c.max_seq_len, width) if c.add_pos_embed else None
        self.future_tokens = (
            nn.Embedding(c.num_future_tokens, width) if c.num_future_tokens else None
        )
        for emb in (self.position_embedding, self.future_tokens):
            if emb is not None:
                nn.init.normal_(emb.weight, std=0.02)
        self.dit = AlternatingDiT(
            layers=c.dit_layers,
            heads=c.dit_heads,
            head_dim=c.dit_head_dim,
            context_dim=d_vl,
            output_dim=c.hidden_size,
            dropout=c.dropout,
            alternate_vl=c.use_alternate_vl_dit,
            attend_text_every_n_blocks=c.attend_text_every_n_blocks,
        )
        self.sampling_velocity = SamplingStep(self.velocity, config)  # eager or compiled
        self.register_buffer(
            "embodiment_of_source",
            torch.tensor(c.embodiment_of_source, dtype=torch.long),
            persistent=False,
        )
        self.set_trainable_parameters()

    # ----- trainability ---------------------------------------------------------------
    def blocks(self) -> dict[str, list[nn.Module]]:
        """Parameter groups as the tune_* flags name them."""
        projector = [self.state_encoder, self.action_encoder, self.action_decoder]
        projector += [m for m in (self.position_embedding, self.future_tokens) if m is not None]
        return {
            "llm": [self.vlm.language_model],
            "visual": [self.vlm.visual],
            "vlln": [self.vl_norm, self.vl_adapter],
            "projector": projector,
            "diffusion_model": [self.dit],
        }

    def set_trainable_parameters(self) -> None:
        flags = {
            "llm": self.config.tune_llm,
            "visual": self.config.tune_visual,
            "vlln": self.config.tune_vlln,
            "projector": self.config.tune_projector,
            "diffusion_model": self.config.tune_diffusion_model,
        }
        for name, modules in self.blocks().items():
            for m in modules:
                m.requires_grad_(flags[name])

    def train(self, mode: bool = True) -> DexroamGrootModel:
        super().train(mode)
        # frozen parts stay in eval mode (no dropout), as Isaac-GR00T's set_frozen_modules_to_eval_mode
        for modules in self.blocks().values():
            for m in modules:
                if not any(p.requires_grad for p in m.parameters()):
                    m.eval()
        return self

    @property
    def vlm_frozen(self) -> bool:
        return not (self.config.tune_llm or self.config.tune_visual)

    # ----- features -------------------------------------------------------------------
    def embodiment_ids(
        self, batch: dict[str, Any], batch_size: int, device: torch.device
    ) -> Tensor:
        sid = batch.get(layout.SOURCE_ID_KEY)
        if sid is None:
            sid = torch.full((batch_size,), layout.source_id("robot"), dtype=torch.long)
        sid = torch.as_tensor(sid, device=device).long().reshape(-1)
        return self.embodiment_of_source.to(device)[sid]

    def encode_vl(self, batch: dict[str, Any]) -> tuple[Tensor, Tensor, Tensor]:
        """-> (VL tokens (B, L, D) after LayerNorm + adapter, attention mask (B, L), image mask (B, L))."""
        c = self.config
        pixel_values, grid = self.pixel_inputs(batch)
        if OBS_LANGUAGE_TOKENS not in batch:
            raise KeyError(
                f"batch lacks {OBS_LANGUAGE_TOKENS!r}: run it through make_dexroam_groot_pre_post_processors' "
                "preprocessor (prompt tokens with the image placeholders)"
            )
        input_ids = batch[OBS_LANGUAGE_TOKENS].long()
        attn = batch[OBS_LANGUAGE_ATTENTION_MASK].bool()
        vlm_dtype = next(self.vlm.parameters()).dtype
        ctx = torch.no_grad() if self.vlm_frozen else nullcontext()
        with ctx:
            feats = self.backbone_features(input_ids, attn, pixel_values.to(vlm_dtype), grid)
        dtype = self.vl_norm.weight.dtype if isinstance(self.vl_norm, nn.LayerNorm) else feats.dtype
        # the release's VL self-attention attends over all tokens (no padding mask)
        feats = self.vl_adapter(self.vl_norm(feats.to(dtype)))
        image_mask = input_ids == c.image_token_id
        return feats, attn, image_mask

    def pixel_inputs(self, batch: dict[str, Any]) -> tuple[Tensor, Tensor]:
        """Both views -> Qwen3-VL's (patches, image_grid_thw), per sample view after view."""
        c = self.config
        vcfg = c.vlm_vision_config
        views = vision.prepare_views(
            batch,
            tuple(c.image_size),
            c.image_norm,
            c.image_keys,
            transform=c.image_transform,
            crop=c.image_crop_size,
        )  # (B, V, 3, H, W)
        return vision.patchify_qwen_vl(
            views.flatten(0, 1),
            vcfg["patch_size"],
            vcfg["temporal_patch_size"],
            vcfg["spatial_merge_size"],
        )

    def backbone_features(
        self, input_ids: Tensor, attn: Tensor, pixel_values: Tensor, grid: Tensor
    ) -> Tensor:
        """Output of the last kept LLM layer, before the final norm (GR00T's select_layer
        features), with N1.7's position ids: Qwen3-VL's multimodal RoPE rows plus the text row
        that transformers 4 forwarded (so features equal the release's on transformers 5)."""
        mm_token_type_ids = (input_ids == self.config.image_token_id).to(torch.int32)
        position_ids = self.vlm.compute_3d_position_ids(
            input_ids=input_ids,
            inputs_embeds=None,
            image_grid_thw=grid,
            video_grid_thw=None,
            attention_mask=attn.long(),
            past_key_values=None,
            mm_token_type_ids=mm_token_type_ids,
        )
        if position_ids.ndim == 3 and position_ids.shape[0] == 3:
            position_ids = torch.cat([position_ids[:1], position_ids], dim=0)
        captured: list[Tensor] = []

        def keep(_module: nn.Module, _inputs: Any, output: Any) -> None:
            captured.append(output[0] if isinstance(output, (tuple, list)) else output)

        hook = self.vlm.language_model.layers[-1].register_forward_hook(keep)
        try:
            self.vlm(
                input_ids=input_ids,
                attention_mask=attn.long(),
                position_ids=position_ids,
                pixel_values=pixel_values,
                image_grid_thw=grid,
                mm_token_type_ids=mm_token_type_ids,
                use_cache=False,
            )
        finally:
            hook.remove()
        return captured[-1]

    def velocity(
        self,
        x_t: Tensor,
        t: Tensor,
        state_tokens: Tensor,
        vl: Tensor,
        vl_mask: Tensor,
        image_mask: Tensor,
        emb: Tensor,
        action_is_pad: Tensor | None = None,
        tau_bucket: Tensor | None = None,
    ) -> Tensor:
        """Network output in GR00T's convention: d x / d tau = action - noise, tau = 1 - t.
        x_t (B, S, max_action_dim) -> (B, S, max_action_dim). `tau_bucket` (B,) overrides the
        discretized time computed from t (sampling passes N1.7's exact step buckets)."""
        c = self.config
        if tau_bucket is None:
            tau_bucket = ((1.0 - t) * c.num_timestep_buckets).long()
        tau_bucket = tau_bucket.clamp(0, c.num_timestep_buckets - 1)
        act = self.action_encoder(x_t.to(self.action_encoder.w1.weight.dtype), tau_bucket, emb)
        if self.position_embedding is not None:
            act = act + self.position_embedding.weight[: act.shape[1]].unsqueeze(0)
        tokens = [state_tokens]
        if self.future_tokens is not None:
            tokens.append(self.future_tokens.weight.unsqueeze(0).expand(x_t.shape[0], -1, -1))
        tokens.append(act)
        seq = torch.cat(tokens, dim=1)
        token_mask = None
        if action_is_pad is not None and c.strict_action_padding_mask:
            keep = torch.ones(seq.shape[:2], dtype=torch.bool, device=seq.device)
            keep[:, -x_t.shape[1] :] = ~action_is_pad.bool()
            token_mask = keep
        h = self.dit(seq, vl, tau_bucket, vl_mask, image_mask, token_mask)
        return self.action_decoder(h, emb)[:, -x_t.shape[1] :]

    def encode_state(self, batch: dict[str, Any], emb: Tensor) -> Tensor:
        state = batch[layout.STATE_KEY]
        if state.ndim == 3:  # (B, n_obs_steps, D)
            state = state[:, -1]
        state = pad_last(state.float(), self.config.max_state_dim, "observation.state")
        tokens = self.state_encoder(
            state.unsqueeze(1).to(self.state_encoder.layer1.weight.dtype), emb
        )
        p = self.config.state_dropout_prob
        if self.training and p > 0:
            drop = (torch.rand(tokens.shape[0], device=tokens.device) < p).to(tokens.dtype)
            tokens = tokens * (1 - drop[:, None, None])
        return tokens

    # ----- training / sampling ----------------------------------------------------------
    def padded_chunk(self, actions: Tensor, pad: Tensor | None) -> tuple[Tensor, Tensor]:
        """(B, H, 56) actions -> (B, S, max_action_dim) zero-padded to the model's slots and
        steps, with the padded steps marked in the (B, S) pad mask."""
        b, h = actions.shape[:2]
        steps = self.config.action_steps
        if h > steps:
            raise ValueError(f"action chunk of {h} steps exceeds the model's {steps} action steps")
        pad = (
            torch.zeros(b, h, dtype=torch.bool, device=actions.device)
            if pad is None
            else pad.bool()
        )
        actions = pad_last(actions, self.config.max_action_dim, layout.ACTION_KEY)
        if h < steps:
            actions = torch.cat(
                [actions, actions.new_zeros(b, steps - h, actions.shape[-1])], dim=1
            )
            pad = torch.cat([pad, pad.new_ones(b, steps - h)], dim=1)
        # padded steps carry zeros, as the release's data pipeline writes them
        return actions * (~pad).unsqueeze(-1).to(actions.dtype), pad

    def loss(
        self, batch: dict[str, Any], noise: Tensor | None = None, t: Tensor | None = None
    ) -> tuple[Tensor, dict[str, float]]:
        """Flow-matching loss over the valid steps and the 56 real action dims. `noise` is
        (B, H or S, 56 or max_action_dim) (narrower ones are zero-padded); `t` in our convention."""
        c = self.config
        pad = batch.get("action_is_pad")
        actions, pad = self.padded_chunk(batch[layout.ACTION_KEY].float(), pad)
        b = actions.shape[0]
        emb = self.embodiment_ids(batch, b, actions.device)
        vl, vl_mask, image_mask = self.encode_vl(batch)
        state_tokens = self.encode_state(batch, emb)
        # drawn as the release draws them (noise, then u ~ Beta on the CPU generator), so one seed
        # gives LeRobot's `groot` and this model the same noise and time
        if noise is None:
            noise = torch.normal(
                0.0, 1.0, size=actions.shape, dtype=actions.dtype, device=actions.device
            )
        else:
            noise = self.padded_noise(noise.float())
        if t is None:
            tau = fm.sample_tau_groot(
                b,
                actions.device,
                alpha=c.noise_beta_alpha,
                beta=c.noise_beta_beta,
                s=c.noise_s,
                formula=c.time_formula,
            )
        else:
            tau = 1.0 - t.float()
        # GR00T's path: x = (1 - tau) * noise + tau * action, tau = 1 - t
        tau3 = tau.to(actions.dtype).view(-1, 1, 1)
        x_t = (1 - tau3) * noise + tau3 * actions
        bucket = (tau * c.num_timestep_buckets).long()
        pred = self.velocity(
            x_t, 1.0 - tau, state_tokens, vl, vl_mask, image_mask, emb, pad, bucket
        )
        target = actions - noise  # GR00T's velocity target (= -velocity_target in our t)
        dims = torch.zeros(actions.shape[-1], dtype=torch.bool, device=actions.device)
        dims[: layout.ACTION_DIM] = True
        loss, _ = fm.masked_mse(pred, target, pad, dims)
        return loss, {"loss": loss.item()}

    def padded_noise(self, noise: Tensor) -> Tensor:
        """Noise for the model's (S, max_action_dim) chunk: wider/longer noise is used as is,
        56-D noise is zero-padded in the extra dims, shorter noise in the extra steps."""
        noise = pad_last(noise, self.config.max_action_dim, "noise")
        steps = self.config.action_steps
        if noise.shape[1] < steps:
            noise = torch.cat(
                [noise, noise.new_zeros(noise.shape[0], steps - noise.shape[1], noise.shape[2])], 1
            )
        return noise

    @torch.no_grad()
    def sample(
        self, batch: dict[str, Any], noise: Tensor | None = None, *, full: bool = False
    ) -> Tensor:
        """(B, chunk_size, 56) normalized actions; `full=True`: the model's whole
        (B, action_steps, max_action_dim) output (what LeRobot's `groot` returns)."""
        c = self.config
        state = batch[layout.STATE_KEY]
        b = state.shape[0]
        emb = self.embodiment_ids(batch, b, state.device)
        vl, vl_mask, image_mask = self.encode_vl(batch)
        state_tokens = self.encode_state(batch, emb)
        if noise is None:  # drawn (as the release) and integrated in float32: one seed, one chunk
            size = (b, c.action_steps, c.max_action_dim)
            noise = torch.normal(0.0, 1.0, size=size, dtype=torch.float32, device=state.device)
        x = self.padded_noise(noise.float())
        n = c.num_inference_steps
        for step in range(n):
            # N1.7: the bucket comes from the step counter, tau = step / n (x integrates tau 0 -> 1)
            bucket = torch.full(
                (b,),
                int(step / float(n) * c.num_timestep_buckets),
                dtype=torch.long,
                device=x.device,
            )
            t = torch.full((b,), 1.0 - step / n, dtype=torch.float32, device=x.device)
            v = self.sampling_velocity(
                x, t, state_tokens, vl, vl_mask, image_mask, emb, None, bucket
            )
            x = x + (1.0 / n) * v.to(x.dtype)
        return x if full else x[:, : c.chunk_size, : layout.ACTION_DIM]


def pad_last(x: Tensor, width: int, name: str) -> Tensor:
    """Zero-pad the last dim of `x` to `width` (the release's slot padding)."""
    d = x.shape[-1]
    if d > width:
        raise ValueError(f"{name} has {d} dims, more than the model's slot width {width}")
    if d == width:
        return x
    return torch.cat([x, x.new_zeros(*x.shape[:-1], width - d)], dim=-1)


# Set while from_pretrained builds the policy: its own checkpoint replaces every weight, so the
# GR00T/VLM init (whose local paths the saved config still names) is skipped.
_LOADING_CHECKPOINT: ContextVar[bool] = ContextVar(
    "dexroam_groot_loading_checkpoint", default=False
)


class DexroamGrootPolicy(PreTrainedPolicy):
    config_class = DexroamGrootConfig
    name = "dexroam_groot"
    # FSDP units (LeRobot's declaration): the DiT / VL self-attention blocks and the VLM's layers
    _fsdp_wrap_modules = ["TransformerBlock", "Qwen3VLTextDecoderLayer", "Qwen3VLVisionBlock"]

    @classmethod
    def from_pretrained(
        cls, pretrained_name_or_path, *args: Any, **kwargs: Any
    ) -> DexroamGrootPolicy:
        token = _LOADING_CHECKPOINT.set(True)
        try:
            return super().from_pretrained(pretrained_name_or_path, *args, **kwargs)
        finally:
            _LOADING_CHECKPOINT.reset(token)

    def __init__(self, config: DexroamGrootConfig, **kwargs: Any) -> None:
        super().__init__(config)
        config.validate_features()
        config.adopt_recorded_action_mode(kwargs.get("dataset_meta"))
        self.config = config
        self.model = DexroamGrootModel(config)
        if config.vlm_dtype != "float32":
            self.model.vlm.to(getattr(torch, config.vlm_dtype))
        self.load_report = None
        if (
            config.pretrained_vlm_path or config.pretrained_groot_path
        ) and not _LOADING_CHECKPOINT.get():
            from dexroam_train.policies.groot.pretrained_groot import load_pretrained

            self.load_report = load_pretrained(self.model, config)
        self.reset()

    def reset(self) -> None:
        self._action_queue: deque[Tensor] = deque(maxlen=self.config.n_action_steps)

    def to_inference_dtype(self, dtype: torch.dtype) -> DexroamGrootPolicy:
        """Cast every weight (VLM, adapter, DiT, encoders) to `dtype` for serving; the noise and
        the Euler integration stay float32 (one seed, one chunk, in any dtype)."""
        self.to(dtype)
        return self

    def get_optim_params(self) -> list[nn.Parameter]:
        return [p for p in self.parameters() if p.requires_grad]

    def forward(
        self, batch: dict[str, Any], noise: Tensor | None = None, t: Tensor | None = None
    ) -> tuple[Tensor, dict[str, float]]:
        return self.model.loss(batch, noise=noise, t=t)

    @torch.no_grad()
    def predict_action_chunk(
        self, batch: dict[str, Any], noise: Tensor | None = None, **kwargs: Any
    ) -> Tensor:
        """(B, chunk_size, 56) normalized actions (the postprocessor unnormalizes)."""
        self.eval()
        return self.model.sample(batch, noise=noise)

    @torch.no_grad()
    def select_action(
        self, batch: dict[str, Any], noise: Tensor | None = None, **kwargs: Any
    ) -> Tensor:
        """One action per call from a queue refilled with n_action_steps of a new chunk."""
        self.eval()
        if not self._action_queue:
            chunk = self.predict_action_chunk(batch, noise=noise)[:, : self.config.n_action_steps]
            self._action_queue.extend(chunk.transpose(0, 1))
        return self._action_queue.popleft()
