# GR00T-style policy at the GR00T N1.7-3B release's sizes, with DexRoam's own N1.7 finetune
# settings (public DexRoam-Policy-Training release: final_model_config.json, embodiment_id.json):
# Cosmos-Reason2-2B / Qwen3-VL-2B features from LLM layer 16 (pre-norm) -> VL LayerNorm (tuned)
# -> 4-layer VL self-attention -> 32-layer AlternateVLDiT (32 heads x 48), embodiment-specific
# encoders/decoder (32 slots, 132-D state/action slots: 53/56 zero-padded, nothing
# re-initialized), 40 model action steps (the 32-step chunk padded), 4 Euler steps.
# LLM and vision frozen; projector, DiT and VL layer norm / self-attention trained; state dropout
# 0.2; quantile (q01/q99) normalization; both sources under NEW_EMBODIMENT = slot 10.
# Set the local directories below (no hub access).
_target_: dexroam_train.policies.groot.configuration_groot.DexroamGrootConfig
preset: n1d7
chunk_size: 32                    # the action chunk (the one owner: the datasets' delta_timestamps follow it)
n_action_steps: ${.chunk_size}   # actions executed per chunk (default: all of it)
num_inference_steps: 4
embodiment_of_source: [10, 10]    # robot, human -> NEW_EMBODIMENT (slot 10 of the release's table)
per_source_stats: false           # pooled stats over robot + human, as DexRoam trained (true: per source)
normalization_mapping: {VISUAL: IDENTITY, STATE: QUANTILES, ACTION: QUANTILES}   # use_percentiles
state_dropout_prob: 0.2
image_size: [256, 256]
image_crop_size: [230, 230]
image_transform: n1d7
tokenizer_name: null              # set: local Qwen3-VL / Cosmos-Reason2 tokenizer directory
vlm_dtype: bfloat16
tune_llm: false
tune_visual: false
tune_projector: true
tune_diffusion_model: true
tune_vlln: true
pretrained_vlm_path: null         # local Qwen3-VL / Cosmos-Reason2 checkpoint directory
pretrained_groot_path: null       # local Isaac-GR00T N1.7 or LeRobot groot checkpoint (dir or file)
pretrained_groot_layout: auto     # auto | n1d7 (n1d5 is refused: Eagle 2.5 backbone)
pretrained_embodiment_slots: null # all 32 slots load (our sources pick slot 10 above)
pretrained_strict: true           # unused / fresh tensors outside the lists below fail the load
pretrained_allow_unused: []
pretrained_allow_missing: []
optimizer_lr: 1.0e-4
optimizer_betas: [0.95, 0.999]
optimizer_eps: 1.0e-8
optimizer_grad_clip_norm: 1.0
optimizer_weight_decay: 1.0e-5
scheduler_warmup_ratio: 0.05
scheduler_decay_steps: 40000
