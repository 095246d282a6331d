"""Configuration of the GR00T-style policy (Isaac-GR00T N1.5 - N1.7 action head on a frozen VLM).

Two presets fill every size field left as None:

- "n1d7": the published GR00T N1.7 sizes. Backbone Cosmos-Reason2-2B = Qwen3-VL-2B architecture
  (text: hidden 2048, 28 layers, 16 heads, 8 kv heads, head_dim 128, mlp 6144, vocab 151936;
  vision: depth 24, hidden 1024, 16 heads, mlp 4096, patch 16, merge 2, deepstack [5, 11, 17]),
  truncated after LLM layer `select_layer=12` as Isaac-GR00T's Qwen3Backbone does. Action head
  from Isaac-GR00T `gr00t/configs/model/gr00t_n1d7.py` (Gr00tN1d7Config): backbone_embedding_dim
  2048, hidden_size 1024, input_embedding_dim 1536, AlternateVLDiT with 16 layers x 32 heads x
  head_dim 48 (inner 1536), output_dim 1024, interleaved self-attention, attend_text_every_n_blocks
  2, dropout 0.2, max_seq_len 1024, 4 inference steps, Beta(1.5, 1) time with s = 0.999, 1000
  timestep buckets, 32 embodiment slots. The self-attention VL adapter (vl_self_attention) uses
  the N1.5 sizes (4 layers x 32 heads x 64, Isaac-GR00T N1.5 `vl_self_attention_cfg`) since the
  issue asks for the adapter (N1.7 releases set it to 0 layers).
- "tiny": the same architecture at toy widths, for CPU tests (trains in seconds).

The 53-D state and 56-D action replace GR00T's padded 132-D (N1.7) / 64-D,32-D (N1.5) spaces.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from lerobot.configs.policies import PreTrainedConfig
from lerobot.configs.types import NormalizationMode
from lerobot.optim.schedulers import CosineDecayWithWarmupSchedulerConfig

from dexroam_train import layout
from dexroam_train.policies.common.config import ChunkPolicyConfigMixin, default_features
from dexroam_train.policies.common.tokenizer import BUILTIN

QWEN3VL_2B_TEXT = dict(
    vocab_size=151936, hidden_size=2048, intermediate_size=6144, num_hidden_layers=28,
    num_attention_heads=16, num_key_value_heads=8, head_dim=128, rope_theta=5_000_000.0,
    max_position_embeddings=262144, tie_word_embeddings=True, rms_norm_eps=1e-6,
    rope_scaling={"rope_type": "default", "mrope_section": [24, 20, 20], "mrope_interleaved": True},
)
QWEN3VL_2B_VISION = dict(
    depth=24, hidden_size=1024, intermediate_size=4096, num_heads=16, patch_size=16,
    spatial_merge_size=2, temporal_patch_size=2, out_hidden_size=2048,
    num_position_embeddings=2304, deepstack_visual_indexes=[5, 11, 17],
)

PRESETS: dict[str, dict[str, Any]] = {
    "n1d7": dict(
        vlm_text_config=QWEN3VL_2B_TEXT,
        vlm_vision_config=QWEN3VL_2B_VISION,
        image_token_id=151655, vision_start_token_id=151652, vision_end_token_id=151653,
        select_layer=12,
        image_size=[256, 256],  # Gr00tN1d7Config.image_target_size
        tokenizer_name="",  # a local Qwen3-VL / Cosmos-Reason2 tokenizer directory
        tokenizer_max_length=64,
        vl_self_attention_layers=4, vl_self_attention_heads=32, vl_self_attention_head_dim=64,
        dit_layers=16, dit_heads=32, dit_head_dim=48,
        hidden_size=1024, input_embedding_dim=1536,
        num_embodiments=32, dropout=0.2,
    ),
    "tiny": dict(
        vlm_text_config=dict(
            vocab_size=512, hidden_size=64, intermediate_size=128, num_hidden_layers=4,
            num_attention_heads=4, num_key_value_heads=2, head_dim=16, rope_theta=10000.0,
            max_position_embeddings=1024, tie_word_embeddings=True, rms_norm_eps=1e-6,
            rope_scaling={"rope_type": "default", "mrope_section": [4, 2, 2], "mrope_interleaved": True},
        ),
        vlm_vision_config=dict(
            depth=2, hidden_size=32, intermediate_size=64, num_heads=2, patch_size=8,
            spatial_merge_size=2, temporal_patch_size=2, out_hidden_size=64,
            num_position_embeddings=16, deepstack_visual_indexes=[0],
        ),
        # ids of the special tokens in the built-in tiny tokenizer (common/tokenizer.py)
        image_token_id=5, vision_start_token_id=4, vision_end_token_id=6,
        select_layer=2,
        image_size=[32, 32],
        tokenizer_name=BUILTIN,
        tokenizer_max_length=24,
        vl_self_attention_layers=1, vl_self_attention_heads=2, vl_self_attention_head_dim=32,
        # the token width must exceed the 56-D action so that the noisy chunk can pass through
        dit_layers=4, dit_heads=4, dit_head_dim=32,
        hidden_size=128, input_embedding_dim=128,
        num_embodiments=2, dropout=0.0,
    ),
}


@PreTrainedConfig.register_subclass("dexroam_groot")
@dataclass
class DexroamGrootConfig(ChunkPolicyConfigMixin, PreTrainedConfig):
    preset: str = "tiny"

    # Horizon: chunk_size actions are predicted, n_action_steps of them executed per chunk.
    chunk_size: int = 32
    n_action_steps: int = 32
    horizon: int | None = None  # alias: sets chunk_size (and n_action_steps) when given

    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.IDENTITY,
            "STATE": NormalizationMode.MIN_MAX,  # GR00T: min-max (use_mean_std=False) or mean-std
            "ACTION": NormalizationMode.MIN_MAX,
        }
    )
    per_source_stats: bool = False  # per-source (robot/human) stats selected by source_id
    # source_id (layout.SOURCES index: 0 robot, 1 human) -> embodiment id; [0, 0] shares weights
    embodiment_of_source: list[int] = field(default_factory=lambda: [0, 1])

    # ---- VLM backbone (Qwen3-VL); None = preset value ----
    vlm_text_config: dict | None = None
    vlm_vision_config: dict | None = None
    image_token_id: int | None = None
    vision_start_token_id: int | None = None
    vision_end_token_id: int | None = None
    select_layer: int | None = None  # features from this LLM layer (layers above are dropped)
    image_size: list[int] | None = None  # (H, W) both views are letterboxed to
    image_norm: str = "minus_one_one"  # Qwen-VL: mean = std = 0.5
    tokenizer_name: str | None = None  # "builtin:tiny" or a local tokenizer directory
    tokenizer_max_length: int | None = None  # text tokens (image tokens come on top)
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
    num_future_tokens: int = 0  # N1.5 used 32 learned "future" tokens; N1.6+ none
    add_pos_embed: bool = True
    max_seq_len: int = 1024
    dropout: float | None = None
    # padded action steps: excluded from the loss always; with this also from DiT self-attention
    # (Isaac-GR00T N1.7's `strict_action_padding_mask`), so they cannot leak into valid steps
    strict_action_padding_mask: bool = True
    state_dropout_prob: float = 0.0  # N1.7 trains with 0.8; 0 keeps the paper's plain finetune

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
    compile_sampling: bool = False
    compile_mode: str | None = "reduce-overhead"
    compile_backend: str = "inductor"

    # ---- what trains (paper: LLM and vision frozen; projector and diffusion model trained) ----
    tune_llm: bool = False
    tune_visual: bool = False
    tune_projector: bool = True  # state/action encoders, decoder, position embedding
    tune_diffusion_model: bool = True  # the DiT
    tune_vlln: bool = True  # VL LayerNorm + self-attention adapter

    # ---- pretrained initialization (local directories only) ----
    pretrained_vlm_path: str | None = None  # a Qwen3-VL / Cosmos-Reason2 HF checkpoint dir
    pretrained_groot_path: str | None = None  # an Isaac-GR00T N1.5/N1.7 checkpoint dir
    pretrained_groot_layout: str = "n1d7"  # "n1d5" or "n1d7"
    # which of the checkpoint's embodiment slots feed ours (None: all, shapes must match)
    pretrained_embodiment_slots: list[int] | None = None

    # ---- optimizer (paper Table: AdamW lr 1e-4, wd 1e-5, warmup ratio 0.05, 40k steps) ----
    optimizer_lr: float = 1e-4
    optimizer_betas: tuple[float, float] = (0.95, 0.999)
    optimizer_eps: float = 1e-8
    optimizer_weight_decay: float = 1e-5
    optimizer_grad_clip_norm: float = 1.0
    scheduler_warmup_ratio: float = 0.05
    scheduler_decay_steps: int = 40_000

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.preset not in PRESETS:
            raise ValueError(f"unknown preset {self.preset!r}; expected one of {sorted(PRESETS)}")
        for key, value in PRESETS[self.preset].items():
            if getattr(self, key) is None:
                setattr(self, key, value)
        if self.horizon is not None:
            self.chunk_size = self.horizon
            self.n_action_steps = min(self.n_action_steps, self.horizon)
        if self.n_action_steps > self.chunk_size:
            raise ValueError(f"n_action_steps ({self.n_action_steps}) > chunk_size ({self.chunk_size})")
        if self.vl_self_attention_heads * self.vl_self_attention_head_dim != self.backbone_embedding_dim:
            raise ValueError("vl_self_attention_heads * head_dim must equal the VLM hidden size")
        if self.time_formula not in ("n1d7", "n1d5"):
            raise ValueError(f"time_formula {self.time_formula!r}: expected 'n1d7' or 'n1d5'")
        if self.dit_heads * self.dit_head_dim != self.input_embedding_dim:
            raise ValueError("dit_heads * dit_head_dim must equal input_embedding_dim")
        if len(self.embodiment_of_source) != len(layout.SOURCES):
            raise ValueError(f"embodiment_of_source needs one id per source {layout.SOURCES}")
        if max(self.embodiment_of_source) >= self.num_embodiments:
            raise ValueError(f"embodiment ids {self.embodiment_of_source} >= num_embodiments {self.num_embodiments}")
        if self.select_layer > self.vlm_text_config["num_hidden_layers"]:
            raise ValueError("select_layer exceeds the VLM's number of layers")

    # ---- derived ----
    @property
    def backbone_embedding_dim(self) -> int:
        return int(self.vlm_text_config["hidden_size"])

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
            raise ValueError(f"dexroam_groot needs both stereo views; input_features lack {missing}")
        state = self.input_features.get(layout.STATE_KEY)
        if state is None or tuple(state.shape) != (layout.STATE_DIM,):
            raise ValueError(f"{layout.STATE_KEY} must have shape ({layout.STATE_DIM},), got {state}")
        action = self.output_features.get(layout.ACTION_KEY)
        if action is None or tuple(action.shape) != (layout.ACTION_DIM,):
            raise ValueError(f"{layout.ACTION_KEY} must have shape ({layout.ACTION_DIM},), got {action}")

    def get_scheduler_preset(self) -> CosineDecayWithWarmupSchedulerConfig:
        return CosineDecayWithWarmupSchedulerConfig(
            num_warmup_steps=int(self.scheduler_decay_steps * self.scheduler_warmup_ratio),
            num_decay_steps=self.scheduler_decay_steps,
            peak_lr=self.optimizer_lr,
            decay_lr=0.0,  # Isaac-GR00T: HF "cosine" schedule, to 0 (as +experiment=paper_groot)
        )
