"""Configuration of the pi0.5-style policy (openpi `Pi0Config(pi05=True)`).

Architecture fields default to ``None`` and are filled from the ``variant`` preset in
``__post_init__`` ("real": PaliGemma-3B-pt-224 + Gemma-300M action expert, the published sizes;
"tiny": a few-layer model that trains in seconds on CPU). A field given explicitly (CLI, Hydra,
config.json) always wins over the preset, so ``--policy.variant=tiny --policy.chunk_size=8``
works inside stock ``lerobot-train``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from lerobot.configs.policies import PreTrainedConfig
from lerobot.configs.types import NormalizationMode
from lerobot.optim.schedulers import CosineDecayWithWarmupSchedulerConfig

from dexroam_train.core import layout
from dexroam_train.policies.common.config import ChunkPolicyConfigMixin, default_features

# Published sizes. PaliGemma-3B-pt-224 (Beyer et al. 2024): SigLIP So400m/14 at 224 px (27 layers,
# width 1152, MLP 4304, 16 heads, no MAP head) + linear projector + Gemma-2B (18 layers, width
# 2048, MLP 16384, 8 heads, 1 KV head, head_dim 256, vocab 257152). Action expert = openpi
# `gemma_300m` (18 layers, width 1024, MLP 4096, 8 heads, 1 KV head, head_dim 256).
PRESETS: dict[str, dict[str, object]] = {
    "real": {
        "image_size": 224,
        "vision_patch_size": 14,
        "vision_width": 1152,
        "vision_depth": 27,
        "vision_mlp_dim": 4304,
        "vision_num_heads": 16,
        "vlm_width": 2048,
        "vlm_depth": 18,
        "vlm_mlp_dim": 16384,
        "num_heads": 8,
        "num_kv_heads": 1,
        "head_dim": 256,
        "vocab_size": 257152,
        "expert_width": 1024,
        "expert_mlp_dim": 4096,
        # openpi uses 200 for <= 32 state dims; Gemma splits digits, so 53 bins need ~215 tokens
        "tokenizer_max_length": 256,
        "tokenizer_path": None,  # a local PaliGemma tokenizer directory must be given
    },
    "tiny": {
        "image_size": 32,
        "vision_patch_size": 8,
        "vision_width": 32,
        "vision_depth": 2,
        "vision_mlp_dim": 64,
        "vision_num_heads": 2,
        "vlm_width": 64,
        "vlm_depth": 2,
        "vlm_mlp_dim": 128,
        "num_heads": 2,
        "num_kv_heads": 1,
        "head_dim": 16,
        "vocab_size": 512,  # the offline byte-level BPE of common.tokenizer (512 incl. specials)
        "expert_width": 32,
        "expert_mlp_dim": 64,
        # the tiny BPE writes a bin in 1-3 tokens: a 53-D state takes up to 171 with the prompt's
        # frame, which leaves 85 for the task (a 20-word task takes ~50)
        "tokenizer_max_length": 256,
        "tokenizer_path": "builtin:tiny",
    },
}


@PreTrainedConfig.register_subclass("dexroam_pi05")
@dataclass
class DexroamPi05Config(ChunkPolicyConfigMixin, PreTrainedConfig):
    variant: str = "real"

    # ---- architecture (None: from the variant preset) ----
    image_size: int | None = None
    vision_patch_size: int | None = None
    vision_width: int | None = None
    vision_depth: int | None = None
    vision_mlp_dim: int | None = None
    vision_num_heads: int | None = None
    vlm_width: int | None = None
    vlm_depth: int | None = None  # the expert has the same depth (attention is shared per layer)
    vlm_mlp_dim: int | None = None
    num_heads: int | None = None  # shared by both streams (queries are concatenated)
    num_kv_heads: int | None = None
    head_dim: int | None = None
    vocab_size: int | None = None
    expert_width: int | None = None
    expert_mlp_dim: int | None = None
    rope_theta: float = 10000.0
    rms_norm_eps: float = 1e-6
    # LeRobot's own `dtype` field (a torch.dtype); Hydra/YAML may give "float32" | "bfloat16".
    # Norm statistics stay float32 either way.
    dtype: torch.dtype | None = torch.float32
    gradient_checkpointing: bool = False
    # "eager": LeRobot's pi05 attention op for op (float32 softmax; the project's model then equals
    # LeRobot's bit for bit in float32); "sdpa": torch's fused scaled_dot_product_attention (less
    # attention memory on GPU, equal to ~1e-6)
    attention_implementation: str = "eager"
    # compile_sampling (ChunkPolicyConfigMixin) compiles the denoising step reused 10x per chunk
    # ("reduce-overhead" = CUDA graphs on GPU: removes the per-op launch cost that dominates the
    # small expert steps at batch 1)
    # Masked black image slots after the camera views (LeRobot pi05's `empty_cameras`): pi0.5 was
    # pretrained with three slots, so DexRoam's two views + 1 empty slot fill them as it did.
    empty_cameras: int = 0

    # ---- horizon / flow matching (openpi `PI0Pytorch`; chunk_size, n_action_steps and the other
    # fields both policies share: ChunkPolicyConfigMixin) ----
    n_obs_steps: int = 1
    num_inference_steps: int = 10
    # t ~ Beta(1.5, 1) * 0.999 + 0.001 comes from common.flow_matching.sample_time_pi05.
    min_period: float = 4e-3
    max_period: float = 4.0

    # ---- language / state tokens ----
    tokenizer_path: str | None = None  # local tokenizer dir, or "builtin:tiny" (offline BPE)
    tokenizer_max_length: int | None = None
    state_bins: int = 256  # openpi: 256 bins over [-1, 1] after normalization

    # ---- normalization (quantile q01/q99 -> [-1, 1] for state and action) ----
    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.IDENTITY,
            "STATE": NormalizationMode.QUANTILES,
            "ACTION": NormalizationMode.QUANTILES,
        }
    )

    # ---- pretrained init: local dir with a lerobot pi05 `model.safetensors` ----
    pretrained_weights_path: str | None = None
    # Strict by default: the load fails, listing the groups, when a checkpoint tensor is unused
    # (other than the text heads, dropped on purpose), a model tensor keeps its fresh init, or a
    # tensor outside `pretrained_reinit` is re-initialized. Regexes match full key names:
    # `pretrained_reinit` model keys (None: action_in_proj / action_out_proj, the action-width
    # tensors), `pretrained_allow_unused` checkpoint keys, `pretrained_allow_missing` model keys.

    # ---- optimizer / scheduler (paper appendix table: AdamW 2.5e-5, wd 1e-10, 1000 warmup) ----
    optimizer_lr: float = 2.5e-5
    optimizer_betas: tuple[float, float] = (0.9, 0.95)
    optimizer_weight_decay: float = 1e-10
    scheduler_warmup_steps: int = 1_000
    scheduler_decay_steps: int = 30_000
    scheduler_decay_lr: float = 2.5e-6

    def __post_init__(self) -> None:
        self.action_space  # validates action_mode
        if isinstance(self.dtype, str):
            if self.dtype not in ("float32", "bfloat16"):
                raise ValueError(
                    f"DexroamPi05Config.dtype: {self.dtype!r} is not 'float32' or 'bfloat16'"
                )
            self.dtype = getattr(torch, self.dtype)
        super().__post_init__()
        if self.variant not in PRESETS:
            raise ValueError(
                f"DexroamPi05Config.variant: unknown {self.variant!r}; expected {sorted(PRESETS)}"
            )
        for name, value in PRESETS[self.variant].items():
            if getattr(self, name) is None and value is not None:
                setattr(self, name, value)
        if self.n_action_steps > self.chunk_size:
            raise ValueError(
                f"DexroamPi05Config.n_action_steps ({self.n_action_steps}) > chunk_size ({self.chunk_size})"
            )
        if self.dtype not in (None, torch.float32, torch.bfloat16):
            raise ValueError(f"DexroamPi05Config.dtype: {self.dtype!r} is not float32 or bfloat16")
        if self.attention_implementation not in ("eager", "sdpa"):
            raise ValueError(
                "DexroamPi05Config.attention_implementation: "
                f"{self.attention_implementation!r} is not 'eager' or 'sdpa'"
            )
        if self.empty_cameras < 0:
            raise ValueError(
                f"DexroamPi05Config.empty_cameras must be >= 0, got {self.empty_cameras}"
            )
        for width_field in ("vlm_width", "expert_width"):
            if getattr(self, width_field) % 2:
                raise ValueError(
                    f"DexroamPi05Config.{width_field} must be even (sinusoidal time embedding)"
                )

    @classmethod
    def tiny(cls, **overrides) -> DexroamPi05Config:
        return cls(variant="tiny", **overrides)

    @classmethod
    def real(cls, **overrides) -> DexroamPi05Config:
        return cls(variant="real", **overrides)

    # ---- features ----
    def validate_features(self) -> None:
        """Default to the project's batch contract where the dataset did not say."""
        default_features(self.input_features, self.output_features)

    @property
    def action_dim(self) -> int:
        ft = self.output_features.get(layout.ACTION_KEY) if self.output_features else None
        return ft.shape[0] if ft is not None else layout.ACTION_DIM

    # ---- LeRobot hooks ----
    def get_scheduler_preset(self) -> CosineDecayWithWarmupSchedulerConfig:
        return CosineDecayWithWarmupSchedulerConfig(
            peak_lr=self.optimizer_lr,
            decay_lr=self.scheduler_decay_lr,
            num_warmup_steps=self.scheduler_warmup_steps,
            num_decay_steps=self.scheduler_decay_steps,
        )
