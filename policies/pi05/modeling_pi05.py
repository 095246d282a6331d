r"""pi0.5-style policy: PaliGemma prefix + Gemma action expert, flow matching (openpi `PI0Pytorch`).

Token layout of one sample (openpi pi0.5):

    [left-view patches | right-view patches | "Task: ..., State: b0 b1 ... b52;\\nAction: "] [a_1 .. a_H]
     \_______________________ prefix: bidirectional, ar = 0 _____________________________/ \_ suffix _/

The suffix opens a new attention block (ar = 1 on its first token), so prefix tokens never see
action tokens while action tokens see the whole valid prefix and each other. The state enters
only as discrete tokens in the prompt (written by the processor); time enters the expert through
adaRMSNorm. Flow matching: t ~ Beta(1.5, 1) * 0.999 + 0.001, x_t = t * noise + (1 - t) * a,
target u = noise - a; sampling integrates dx/dt = v from t = 1 to 0 in `num_inference_steps`
Euler steps, reusing the prefix KV cache computed once.
"""

from __future__ import annotations

import contextvars
import logging
import math
from collections import deque
from pathlib import Path

import torch
import torch.nn.functional as F
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import OBS_LANGUAGE_ATTENTION_MASK, OBS_LANGUAGE_TOKENS
from torch import Tensor, nn
from transformers.models.gemma.modeling_gemma import GemmaRMSNorm

from dexroam_train.core import layout
from dexroam_train.policies.common import flow_matching as fm
from dexroam_train.policies.common.compile import SamplingStep
from dexroam_train.policies.pi05.backbone import AdaRMSNorm, PaliGemmaWithExpert, make_att_2d_masks
from dexroam_train.policies.pi05.configuration_pi05 import DexroamPi05Config
from dexroam_train.policies.pi05.images import prepare_images

logger = logging.getLogger(__name__)

# Set while PreTrainedPolicy.from_pretrained rebuilds a saved policy: its own weights follow, so
# the (possibly large) lerobot pi05 init named in the config must not be read again.
_SKIP_PRETRAINED_INIT: contextvars.ContextVar[bool] = contextvars.ContextVar(
    "skip_pi05_init", default=False
)


def sinusoidal_time_embedding(t: Tensor, dim: int, min_period: float, max_period: float) -> Tensor:
    """openpi `create_sinusoidal_pos_embedding`: sin/cos of t at log-spaced periods, (B, dim)."""
    if t.ndim != 1:
        raise ValueError(f"time must be (B,), got {tuple(t.shape)}")
    wide = torch.float64 if t.device.type != "mps" else torch.float32
    fraction = torch.linspace(0.0, 1.0, dim // 2, dtype=wide, device=t.device)
    period = min_period * (max_period / min_period) ** fraction
    angle = t.to(wide)[:, None] * (1.0 / period * 2 * math.pi)[None, :]  # openpi's op order
    return torch.cat([torch.sin(angle), torch.cos(angle)], dim=1)


class Pi05FlowModel(nn.Module):
    """The network: prefix/suffix embedding, shared-attention backbone, flow-matching heads."""

    def __init__(self, config: DexroamPi05Config):
        super().__init__()
        self.config = config
        self.paligemma_with_expert = PaliGemmaWithExpert(config)
        width = config.expert_width
        self.action_in_proj = nn.Linear(config.action_dim, width)
        self.action_out_proj = nn.Linear(width, config.action_dim)
        self.time_mlp_in = nn.Linear(width, width)
        self.time_mlp_out = nn.Linear(width, width)
        self.denoise_step = SamplingStep(self.velocity_cached, config)  # eager or compiled

    @property
    def dtype(self) -> torch.dtype:
        """The flow-matching heads' dtype (float32 also under bfloat16, as LeRobot's)."""
        return self.action_in_proj.weight.dtype

    # ---- embeddings ----
    def embed_prefix(
        self, images: Tensor, image_masks: Tensor, tokens: Tensor, token_masks: Tensor
    ) -> tuple[Tensor, Tensor, Tensor]:
        """images (B, V, 3, S, S) in [-1, 1], image_masks (B, V), tokens/token_masks (B, L).

        Returns embeddings (B, N, W), pad mask (B, N) and ar mask (B, N), all ar = 0."""
        b, v = images.shape[:2]
        img = self.paligemma_with_expert.embed_image(images.flatten(0, 1))  # both views at once
        patches = img.shape[1]
        img = img.reshape(b, v * patches, img.shape[-1])
        img_pad = image_masks.bool()[:, :, None].expand(b, v, patches).reshape(b, v * patches)
        lang = self.paligemma_with_expert.embed_tokens(tokens)
        # in the VLM's dtype (bf16 under bfloat16; the float32 SigLIP features are cast, as LeRobot)
        dtype = self.paligemma_with_expert.backbone_dtype
        embs = torch.cat([img.to(dtype), lang.to(dtype)], dim=1)
        pad = torch.cat([img_pad, token_masks.bool()], dim=1)
        ar = torch.zeros_like(pad)
        return embs, pad, ar

    def embed_suffix(self, x_t: Tensor, t: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """Noisy actions (B, H, A) and time (B,) -> action tokens, pad, ar masks, adaRMS cond."""
        cfg = self.config
        temb = sinusoidal_time_embedding(t, cfg.expert_width, cfg.min_period, cfg.max_period)
        cond = F.silu(self.time_mlp_in(temb.to(self.dtype)))
        cond = F.silu(self.time_mlp_out(cond))
        tokens = self.action_in_proj(x_t.to(self.dtype))
        b, h = tokens.shape[:2]
        pad = torch.ones(b, h, dtype=torch.bool, device=tokens.device)
        ar = torch.zeros(b, h, dtype=torch.bool, device=tokens.device)
        ar[:, 0] = True  # new block: the prefix cannot attend to action tokens
        return tokens, pad, ar, cond

    # ---- training ----
    def velocity_joint(
        self, prefix: tuple[Tensor, Tensor, Tensor], x_t: Tensor, t: Tensor
    ) -> Tensor:
        """One joint pass over prefix + suffix (no cache): v_t (B, H, A) float32."""
        prefix_embs, prefix_pad, prefix_ar = prefix
        suffix_embs, suffix_pad, suffix_ar, cond = self.embed_suffix(x_t, t)
        pad = torch.cat([prefix_pad, suffix_pad], dim=1)
        ar = torch.cat([prefix_ar, suffix_ar], dim=1)
        mask = make_att_2d_masks(pad, ar)
        positions = torch.cumsum(pad.long(), dim=1) - 1
        _, suffix_out, _ = self.paligemma_with_expert(
            prefix_embs,
            suffix_embs.to(prefix_embs.dtype),
            mask,
            positions,
            adarms_cond=cond,
            prefix_output=False,
        )
        return self.action_out_proj(suffix_out[:, -x_t.shape[1] :].to(self.dtype)).float()

    def forward(
        self,
        images: Tensor,
        image_masks: Tensor,
        tokens: Tensor,
        token_masks: Tensor,
        actions: Tensor,
        noise: Tensor | None = None,
        time: Tensor | None = None,
    ) -> tuple[Tensor, Tensor]:
        """Returns (predicted velocity, target velocity), both (B, H, A) float32."""
        actions = actions.float()
        if noise is None:
            noise = torch.randn_like(actions)
        if time is None:
            time = fm.sample_time_pi05(actions.shape[0], device=actions.device)
        x_t = fm.make_noisy_actions(actions, noise, time)
        u_t = fm.velocity_target(actions, noise)
        prefix = self.embed_prefix(images, image_masks, tokens, token_masks)
        return self.velocity_joint(prefix, x_t, time), u_t

    # ---- inference ----
    def prefix_kv_cache(self, prefix: tuple[Tensor, Tensor, Tensor]) -> list[tuple[Tensor, Tensor]]:
        """Run the prefix alone once; its per-layer keys/values are exactly those of the joint
        pass, because the prefix cannot see the suffix."""
        embs, pad, ar = prefix
        mask = make_att_2d_masks(pad, ar)
        positions = torch.cumsum(pad.long(), dim=1) - 1
        _, _, kv = self.paligemma_with_expert(
            embs, None, mask, positions, return_kv=True, prefix_output=False
        )
        return kv

    def suffix_mask_and_positions(self, prefix_pad: Tensor, horizon: int) -> tuple[Tensor, Tensor]:
        """Mask (B, H, P + H) and positions (B, H) of the action tokens against a cached prefix:
        every valid prefix token, and all action tokens (one bidirectional block). The same for
        every Euler step, so computed once per chunk."""
        b = prefix_pad.shape[0]
        suffix_pad = torch.ones(b, horizon, dtype=torch.bool, device=prefix_pad.device)
        suffix_ar = torch.zeros_like(suffix_pad)
        suffix_ar[:, 0] = True
        to_prefix = prefix_pad[:, None, :].expand(b, horizon, prefix_pad.shape[1])
        mask = torch.cat([to_prefix, make_att_2d_masks(suffix_pad, suffix_ar)], dim=2)
        positions = (
            prefix_pad.long().sum(dim=1, keepdim=True) + torch.cumsum(suffix_pad.long(), dim=1) - 1
        )
        return mask, positions

    def velocity_cached(
        self,
        kv: list[tuple[Tensor, Tensor]],
        mask: Tensor,
        positions: Tensor,
        x_t: Tensor,
        t: Tensor,
    ) -> Tensor:
        """One denoising step of the action expert against the cached prefix keys/values."""
        suffix_embs, _, _, cond = self.embed_suffix(x_t, t)
        _, suffix_out, _ = self.paligemma_with_expert(
            None,
            suffix_embs.to(kv[0][0].dtype),
            mask,
            positions,
            adarms_cond=cond,
            past_key_values=kv,
        )
        return self.action_out_proj(suffix_out.to(self.dtype)).float()

    @torch.no_grad()
    def sample_actions(
        self,
        images: Tensor,
        image_masks: Tensor,
        tokens: Tensor,
        token_masks: Tensor,
        noise: Tensor | None = None,
        num_steps: int | None = None,
        use_kv_cache: bool = True,
    ) -> Tensor:
        """Euler integration from noise (t = 1) to actions (t = 0): (B, H, A) float32."""
        cfg = self.config
        b = tokens.shape[0]
        if noise is None:
            noise = torch.randn(b, cfg.chunk_size, cfg.action_dim, device=tokens.device)
        steps = num_steps or cfg.num_inference_steps
        prefix = self.embed_prefix(images, image_masks, tokens, token_masks)
        if use_kv_cache:
            kv = self.prefix_kv_cache(prefix)
            mask, positions = self.suffix_mask_and_positions(prefix[1], noise.shape[1])
            step = self.denoise_step
            return fm.euler_integrate(
                lambda x, t: step(kv, mask, positions, x, t), noise.float(), steps
            )
        return fm.euler_integrate(
            lambda x, t: self.velocity_joint(prefix, x, t), noise.float(), steps
        )


class DexroamPi05Policy(PreTrainedPolicy):
    """LeRobot policy wrapper: batch contract in, flow-matching loss / action chunks out."""

    config_class = DexroamPi05Config
    name = "dexroam_pi05"
    # FSDP units (LeRobot's declaration): modules whose forward() runs. The joint VLM/expert
    # layer loop uses the Gemma layers piecewise, so those stay in the root unit (gathered for the
    # step; their gradients and optimizer state are still sharded).
    _fsdp_wrap_modules = ["SiglipEncoderLayer"]

    def __init__(self, config: DexroamPi05Config, **kwargs):
        super().__init__(config)
        config.validate_features()
        config.adopt_recorded_action_mode(kwargs.get("dataset_meta"))
        self.config = config
        self.model = Pi05FlowModel(config)
        # Frozen because no loss reaches them (training skips the unused prefix output): DDP then
        # needs no find_unused_parameters, and the optimizer holds no state for them.
        for p in self.model.paligemma_with_expert.prefix_output_only_parameters():
            p.requires_grad_(False)
        if config.dtype == torch.bfloat16:
            self._to_bfloat16_keep_norms_fp32()
        self.load_report = None
        if config.pretrained_weights_path and not _SKIP_PRETRAINED_INIT.get():
            self.load_report = self.load_lerobot_pi05_weights(config.pretrained_weights_path)
        self.reset()

    def _to_bfloat16_keep_norms_fp32(self) -> None:
        """bf16 weights where LeRobot's pi05 has them: the Gemma and expert layers. Float32 stay,
        as in LeRobot's `to_bfloat16_for_selected_params` and its heads (never cast): the SigLIP
        tower and projector, every Gemma RMSNorm and adaRMS modulation layer (both norms compute
        their statistics in float32 and return the activation dtype), and the flow-matching heads
        (action_in_proj / action_out_proj, time_mlp_in / time_mlp_out)."""
        self.model.to(torch.bfloat16)
        pwe = self.model.paligemma_with_expert
        for module in [*pwe.language_model.modules(), *pwe.expert.modules()]:
            if isinstance(module, AdaRMSNorm | GemmaRMSNorm):
                module.float()
        pwe.vision_tower.float()
        pwe.multi_modal_projector.float()
        for head in (
            self.model.action_in_proj,
            self.model.action_out_proj,
            self.model.time_mlp_in,
            self.model.time_mlp_out,
        ):
            head.float()

    def to_inference_dtype(self, dtype: torch.dtype) -> DexroamPi05Policy:
        """Cast the weights for serving: bfloat16 keeps the norms float32 as in training."""
        if dtype == torch.bfloat16:
            self._to_bfloat16_keep_norms_fp32()
        else:
            self.to(dtype)
        return self

    @classmethod
    def from_pretrained(cls, *args, **kwargs):
        token = _SKIP_PRETRAINED_INIT.set(True)
        try:
            return super().from_pretrained(*args, **kwargs)
        finally:
            _SKIP_PRETRAINED_INIT.reset(token)

    def load_lerobot_pi05_weights(self, path: str | Path):
        """Initialize from a local lerobot/openpi pi05 checkpoint (explicit key map + report)."""
        from dexroam_train.policies.pi05.pretrained_pi05 import load_lerobot_pi05

        return load_lerobot_pi05(self, path)

    # ---- LeRobot API ----
    def get_optim_params(self):
        # all parameters train (paper appendix) except the few that cannot reach the loss
        return [p for p in self.parameters() if p.requires_grad]

    def reset(self) -> None:
        self._action_queue: deque[Tensor] = deque(maxlen=self.config.n_action_steps)

    def _inputs(self, batch: dict) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        device = next(self.parameters()).device
        cfg = self.config
        images, image_masks = prepare_images(
            batch, cfg.image_keys, cfg.image_size, cfg.empty_cameras, device
        )
        for key in (OBS_LANGUAGE_TOKENS, OBS_LANGUAGE_ATTENTION_MASK):
            if key not in batch:
                raise KeyError(
                    f"batch lacks {key!r}: run the batch through make_dexroam_pi05_pre_post_processors' "
                    "preprocessor (state tokens + prompt tokenization)"
                )
        tokens = batch[OBS_LANGUAGE_TOKENS].to(device)
        if int(tokens.max()) >= self.config.vocab_size:
            raise ValueError(
                f"token id {int(tokens.max())} >= vocab_size {self.config.vocab_size}: tokenizer "
                f"{self.config.tokenizer_path!r} does not match the model"
            )
        return images, image_masks, tokens, batch[OBS_LANGUAGE_ATTENTION_MASK].to(device).bool()

    def forward(
        self,
        batch: dict,
        reduction: str = "mean",
        noise: Tensor | None = None,
        time: Tensor | None = None,
    ) -> tuple[Tensor, dict]:
        """Flow-matching loss; `noise` (B, H, A) and `time` (B,) are drawn when not given."""
        actions = batch[layout.ACTION_KEY]
        if actions.ndim != 3 or actions.shape[1] != self.config.chunk_size:
            raise ValueError(
                f"batch['{layout.ACTION_KEY}'] must be (B, {self.config.chunk_size}, "
                f"{self.config.action_dim}), got {tuple(actions.shape)}"
            )
        images, image_masks, tokens, token_masks = self._inputs(batch)
        v_t, u_t = self.model(
            images, image_masks, tokens, token_masks, actions.to(images.device), noise, time
        )
        is_pad = batch.get("action_is_pad")
        loss, per_elem = fm.masked_mse(
            v_t, u_t, is_pad.to(v_t.device) if is_pad is not None else None
        )
        info = {"loss": float(loss.detach())}
        if reduction == "none":
            valid = torch.ones(v_t.shape[:2], device=v_t.device)
            if is_pad is not None:
                valid = (~is_pad.to(v_t.device).bool()).float()
            per_sample = per_elem.sum(dim=(1, 2)) / (valid.sum(dim=1) * v_t.shape[-1]).clamp_min(
                1.0
            )
            return per_sample, info
        return loss, info

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict, noise: Tensor | None = None, **kwargs) -> Tensor:
        self.eval()
        images, image_masks, tokens, token_masks = self._inputs(batch)
        return self.model.sample_actions(images, image_masks, tokens, token_masks, noise=noise)

    @torch.no_grad()
    def select_action(self, batch: dict, **kwargs) -> Tensor:
        self.eval()
        if not self._action_queue:
            chunk = self.predict_action_chunk(batch)[:, : self.config.n_action_steps]
            self._action_queue.extend(chunk.transpose(0, 1))  # (n_steps, B, A)
        return self._action_queue.popleft()
