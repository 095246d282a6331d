"""Configuration of the GR00T-style policy (Isaac-GR00T N1.7 action head on a frozen Qwen3-VL).

Two presets fill every size field left as None:

- "n1d7": the GR00T N1.7-3B release (Isaac-GR00T `Gr00tN1d7Config`, the layout LeRobot 0.7's
  `groot` policy builds). Backbone Cosmos-Reason2-2B = Qwen3-VL-2B architecture (text: hidden
  2048, 28 layers, 16 heads, 8 kv heads, head_dim 128, mlp 6144, vocab 151936; vision: depth 24,
  hidden 1024, 16 heads, mlp 4096, patch 16, merge 2, deepstack [5, 11, 17]) cut after LLM layer
  `select_layer=16`. Action head: backbone_embedding_dim 2048, hidden_size 1024,
  input_embedding_dim 1536, VL LayerNorm + 4-layer VL self-attention (32 heads x 64),
  AlternateVLDiT with 32 layers x 32 heads x 48, output_dim 1024, interleaved self-attention,
  attend_text_every_n_blocks 2, dropout 0.2, max_seq_len 1024, 4 inference steps, Beta(1.5, 1)
  time with s = 0.999, 1000 timestep buckets, 32 embodiment slots, state/action slots 132 wide
  (the 53-D state and 56-D action are zero-padded to 132 as the release pads every embodiment),
  model action horizon 40 (a 32-step chunk is padded to 40, padded steps out of the loss).
  With these widths every tensor of the release loads; nothing is re-initialized.
- "tiny": the same architecture at toy widths, for CPU tests (trains in seconds), with native
  53/56-D slots (so loading a 132-wide checkpoint re-initializes the three width-dependent
  projections, as documented).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from lerobot.configs.policies import PreTrainedConfig
from lerobot.configs.types import NormalizationMode
from lerobot.optim.schedulers import CosineDecayWithWarmupSchedulerConfig

from dexroam_train.core import layout
from dexroam_train.policies.common.config import ChunkPolicyConfigMixin, default_features
from dexroam_train.policies.common.tokenizer import BUILTIN_CHAT

QWEN3VL_2B_TEXT = {
    "vocab_size": 151936,
    "hidden_size": 2048,
    "intermediate_size": 6144,
    "num_hidden_layers": 28,
    "num_attention_heads": 16,
    "num_key_value_heads": 8,
    "head_dim": 128,
    "rope_theta": 5_000_000.0,
    "max_position_embeddings": 262144,
    "tie_word_embeddings": True,
    "rms_norm_eps": 1e-6,
    "rope_scaling": {
        "rope_type": "default",
        "mrope_section": [24, 20, 20],
        "mrope_interleaved": True,
    },
}
QWEN3VL_2B_VISION = {
    "depth": 24,
    "hidden_size": 1024,
    "intermediate_size": 4096,
    "num_heads": 16,
    "patch_size": 16,
    "spatial_merge_size": 2,
    "temporal_patch_size": 2,
    "out_hidden_size": 2048,
    "num_position_embeddings": 2304,
    "deepstack_visual_indexes": [5, 11, 17],
}

PRESETS: dict[str, dict[str, Any]] = {
    "n1d7": {
        "vlm_text_config": QWEN3VL_2B_TEXT,
        "vlm_vision_config": QWEN3VL_2B_VISION,
        "image_token_id": 151655,
        "vision_start_token_id": 151652,
        "vision_end_token_id": 151653,
        "select_layer": 16,
        "image_size": [256, 256],  # Gr00tN1d7Config.image_target_size
        "image_crop_size": [230, 230],  # Gr00tN1d7Config.image_crop_size (eval: centre crop)
        "tokenizer_name": "",  # a local Qwen3-VL / Cosmos-Reason2 tokenizer directory
        "vl_self_attention_layers": 4,
        "vl_self_attention_heads": 32,
        "vl_self_attention_head_dim": 64,
        "dit_layers": 32,
        "dit_heads": 32,
        "dit_head_dim": 48,
        "hidden_size": 1024,
        "input_embedding_dim": 1536,
        "num_embodiments": 32,
        "dropout": 0.2,
        "max_state_dim": 132,
        "max_action_dim": 132,
        "model_action_horizon": 40,
    },
    "tiny": {
        "vlm_text_config": {
            "vocab_size": 512,
            "hidden_size": 64,
            "intermediate_size": 128,
            "num_hidden_layers": 4,
            "num_attention_heads": 4,
            "num_key_value_heads": 2,
            "head_dim": 16,
            "rope_theta": 10000.0,
            "max_position_embeddings": 1024,
            "tie_word_embeddings": True,
            "rms_norm_eps": 1e-6,
            "rope_scaling": {
                "rope_type": "default",
                "mrope_section": [4, 2, 2],
                "mrope_interleaved": True,
            },
        },
        "vlm_vision_config": {
            "depth": 2,
            "hidden_size": 32,
            "intermediate_size": 64,
            "num_heads": 2,
            "patch_size": 8,
            "spatial_merge_size": 2,
            "temporal_patch_size": 2,
            "out_hidden_size": 64,
            "num_position_embeddings": 16,
            "deepstack_visual_indexes": [0],
        },
        # ids of the special tokens in the built-in tiny tokenizer (common/tokenizer.py)
        "image_token_id": 5,
        "vision_start_token_id": 4,
        "vision_end_token_id": 6,
        "select_layer": 2,
        "image_size": [32, 32],
        "image_crop_size": [28, 28],
        "tokenizer_name": BUILTIN_CHAT,
        "vl_self_attention_layers": 1,
        "vl_self_attention_heads": 2,
        "vl_self_attention_head_dim": 32,
        # the token width must exceed the 56-D action so that the noisy chunk can pass through
        "dit_layers": 4,
        "dit_heads": 4,
        "dit_head_dim": 32,
        "hidden_size": 128,
        "input_embedding_dim": 128,
        "num_embodiments": 2,
        "dropout": 0.0,
        "max_state_dim": layout.STATE_DIM,
        "max_action_dim": layout.ACTION_DIM,
        "model_action_horizon": 0,
    },
}


@PreTrainedConfig.register_subclass("dexroam_groot")
@dataclass
class DexroamGrootConfig(ChunkPolicyConfigMixin, PreTrainedConfig):
    preset: str = "tiny"
    # chunk_size, n_action_steps, per_source_stats, action_mode, compile_*, pretrained_strict /
    # _reinit / _allow_*, optimizer_eps and optimizer_grad_clip_norm: ChunkPolicyConfigMixin

    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.IDENTITY,
            "STATE": NormalizationMode.MIN_MAX,  # GR00T: min-max (use_mean_std=False) or mean-std
            "ACTION": NormalizationMode.MIN_MAX,
        }
    )
    # GR00T N1.7's clip_outliers: min-max / quantile-normalized state and action clamped to
    # [-1, 1] (inputs and predicted actions before unnormalizing)
    clip_normalized: bool = True
    # source_id (layout.SOURCES index: 0 robot, 1 human) -> embodiment id; [0, 0] shares weights
    embodiment_of_source: list[int] = field(default_factory=lambda: [0, 1])

    # ---- VLM backbone (Qwen3-VL); None = preset value ----
    vlm_text_config: dict | None = None
    vlm_vision_config: dict | None = None
    image_token_id: int | None = None
    vision_start_token_id: int | None = None
    vision_end_token_id: int | None = None
    select_layer: int | None = None  # features from this LLM layer (layers above are dropped)
    image_size: list[int] | None = None  # (H, W) the VLM sees (N1.7's image_target_size)
    # N1.7's eval transform (image_transform "n1d7"): frame -> uint8 -> square resize to
    # image_size -> centre crop image_crop_size -> resize back to image_size (bicubic,
    # antialiased). "letterbox" keeps the aspect ratio and pads instead (not N1.7's pretraining).
    image_crop_size: list[int] | None = None
    image_transform: str = "n1d7"
    image_norm: str = "minus_one_one"  # Qwen-VL: mean = std = 0.5
    tokenizer_name: str | None = None  # "builtin:tiny-chat" or a local tokenizer directory
    vlm_dtype: str = "float32"  # "bfloat16" for the real-size VLM on GPU

    # ---- action head ----
    vl_self_attention_layers: int | None = None
    vl_self_attention_heads: int | None = None
    vl_self_attention_head_dim: int | None = None
    use_vlln: bool = True
    dit_layers: int | None = None
    dit_heads: int | None = None
    dit_head_dim: int | None = None
    use_alternate_vl_dit: bool = True  # N1.6/N1.7: cross-attention alternates text / image tokens
    attend_text_every_n_blocks: int = 2
    hidden_size: int | None = None  # DiT output_dim and action-decoder width
    input_embedding_dim: int | None = None  # token width fed to the DiT (= heads * head_dim)
    num_embodiments: int | None = None
    # State / action slot widths: 53 / 56 native, or 132 as the N1.7 release pads every embodiment
    # (the extra dims are zero, excluded from the loss, and cut from the output).
    max_state_dim: int | None = None
    max_action_dim: int | None = None
    # Action steps the DiT sees (the release: 40); a shorter chunk is zero-padded to it with the
    # padded steps out of the loss. 0 = chunk_size.
    model_action_horizon: int | None = None
    num_future_tokens: int = 0  # N1.5 used 32 learned "future" tokens; N1.6+ none
    add_pos_embed: bool = True
    max_seq_len: int = 1024
    dropout: float | None = None
    # padded action steps: excluded from the loss always; with this also from DiT self-attention
    # (Isaac-GR00T's `strict_action_padding_mask`). Off by default, as the N1.7 release and
    # LeRobot's `groot` train: their DiT attends to padded steps.
    strict_action_padding_mask: bool = False
    state_dropout_prob: float = 0.0  # DexRoam's N1.7 finetune: 0.2 (conf/policy/groot.yaml)

    # ---- flow matching ----
    num_inference_steps: int = 4
    noise_beta_alpha: float = 1.5
    noise_beta_beta: float = 1.0
    noise_s: float = 0.999
    time_formula: str = "n1d7"  # training-time tau: N1.7 (1 - u) * s, or N1.5 "n1d5" (s - u) / s
    num_timestep_buckets: int = 1000
    # torch.compile the DiT velocity step run 4x per chunk ("reduce-overhead" = CUDA graphs on GPU:
    # at batch 1 the per-op launch cost, not the math, bounds the small DiT steps). The backend is
    # configurable so CPU tests can check the compiled path with "aot_eager" in seconds.

    # ---- what trains (paper: LLM and vision frozen; projector and diffusion model trained) ----
    tune_llm: bool = False
    tune_visual: bool = False
    tune_projector: bool = True  # state/action encoders, decoder, position embedding
    tune_diffusion_model: bool = True  # the DiT
    tune_vlln: bool = True  # VL LayerNorm + self-attention adapter

    # ---- pretrained initialization (local directories or files only) ----
    pretrained_vlm_path: str | None = None  # a Qwen3-VL / Cosmos-Reason2 HF checkpoint dir
    # an Isaac-GR00T N1.7 checkpoint, or a LeRobot `groot` policy checkpoint (`_groot_model.` /
    # `model.` prefixes); N1.5 (Eagle 2.5 backbone) checkpoints are refused
    pretrained_groot_path: str | None = None
    pretrained_groot_layout: str = "auto"  # "auto" (from the tensor names), "n1d7" or "n1d5"
    # which of the checkpoint's embodiment slots feed ours (None: all, shapes must match)
    pretrained_embodiment_slots: list[int] | None = None
    # Strict loading (default): the load fails, listing the groups, if a checkpoint tensor is left
    # unused or a model tensor keeps its fresh init, except model tensors matching
    # `pretrained_reinit` (None: the width-dependent projections, each only where the checkpoint's
    # slot width differs from the model's: at equal widths a wrong shape fails) and the regexes
    # below (full match on source / model keys).

    # ---- optimizer (paper Table: AdamW lr 1e-4, wd 1e-5, warmup ratio 0.05, 40k steps) ----
    optimizer_lr: float = 1e-4
    optimizer_betas: tuple[float, float] = (0.95, 0.999)
    optimizer_weight_decay: float = 1e-5
    scheduler_warmup_ratio: float = 0.05
    scheduler_decay_steps: int = 40_000

    def __post_init__(self) -> None:
        super().__post_init__()
        self.action_space  # validates action_mode
        if self.preset not in PRESETS:
            raise ValueError(f"unknown preset {self.preset!r}; expected one of {sorted(PRESETS)}")
        for key, value in PRESETS[self.preset].items():
            if getattr(self, key) is None:
                setattr(self, key, value)
        if self.n_action_steps > self.chunk_size:
            raise ValueError(
                f"n_action_steps ({self.n_action_steps}) > chunk_size ({self.chunk_size})"
            )
        if (
            self.vl_self_attention_heads * self.vl_self_attention_head_dim
            != self.backbone_embedding_dim
        ):
            raise ValueError("vl_self_attention_heads * head_dim must equal the VLM hidden size")
        if self.time_formula not in ("n1d7", "n1d5"):
            raise ValueError(f"time_formula {self.time_formula!r}: expected 'n1d7' or 'n1d5'")
        if self.dit_heads * self.dit_head_dim != self.input_embedding_dim:
            raise ValueError("dit_heads * dit_head_dim must equal input_embedding_dim")
        if len(self.embodiment_of_source) != len(layout.SOURCES):
            raise ValueError(f"embodiment_of_source needs one id per source {layout.SOURCES}")
        if max(self.embodiment_of_source) >= self.num_embodiments:
            raise ValueError(
                f"embodiment ids {self.embodiment_of_source} >= num_embodiments {self.num_embodiments}"
            )
        if self.select_layer > self.vlm_text_config["num_hidden_layers"]:
            raise ValueError("select_layer exceeds the VLM's number of layers")
        if self.max_state_dim < layout.STATE_DIM or self.max_action_dim < layout.ACTION_DIM:
            raise ValueError(
                f"max_state_dim / max_action_dim ({self.max_state_dim}, {self.max_action_dim}) "
                f"must be >= the {layout.STATE_DIM}-D state / {layout.ACTION_DIM}-D action"
            )
        if self.model_action_horizon and self.model_action_horizon < self.chunk_size:
            raise ValueError(
                f"model_action_horizon {self.model_action_horizon} < chunk_size {self.chunk_size}"
            )
        if self.action_steps + 1 > self.max_seq_len:
            raise ValueError(
                f"{self.action_steps} action steps + state token exceed max_seq_len {self.max_seq_len}"
            )
        if self.image_transform not in ("n1d7", "letterbox"):
            raise ValueError(
                f"image_transform {self.image_transform!r}: expected 'n1d7' or 'letterbox'"
            )

    # ---- derived ----
    @property
    def backbone_embedding_dim(self) -> int:
        return int(self.vlm_text_config["hidden_size"])

    @property
    def action_steps(self) -> int:
        """Action tokens the DiT sees: model_action_horizon, or chunk_size when that is 0."""
        return int(self.model_action_horizon or self.chunk_size)

    @property
    def tokens_per_image(self) -> int:
        v = self.vlm_vision_config
        unit = v["patch_size"] * v["spatial_merge_size"]
        return (self.image_size[0] // unit) * (self.image_size[1] // unit)

    # ---- LeRobot hooks ----
    def validate_features(self) -> None:
        default_features(self.input_features, self.output_features)
        missing = [k for k in layout.IMAGE_KEYS if k not in self.input_features]
        if missing:
            raise ValueError(
                f"dexroam_groot needs both stereo views; input_features lack {missing}"
            )
        state = self.input_features.get(layout.STATE_KEY)
        if state is None or tuple(state.shape) != (layout.STATE_DIM,):
            raise ValueError(
                f"{layout.STATE_KEY} must have shape ({layout.STATE_DIM},), got {state}"
            )
        action = self.output_features.get(layout.ACTION_KEY)
        if action is None or tuple(action.shape) != (layout.ACTION_DIM,):
            raise ValueError(
                f"{layout.ACTION_KEY} must have shape ({layout.ACTION_DIM},), got {action}"
            )

    def get_scheduler_preset(self) -> CosineDecayWithWarmupSchedulerConfig:
        return CosineDecayWithWarmupSchedulerConfig(
            num_warmup_steps=int(self.scheduler_decay_steps * self.scheduler_warmup_ratio),
            num_decay_steps=self.scheduler_decay_steps,
            peak_lr=self.optimizer_lr,
            decay_lr=0.0,  # Isaac-GR00T: HF "cosine" schedule, to 0 (as +experiment=paper_groot)
        )
