# @package _global_
# The paper's GR00T N1.7 training table (appendix, "Training configuration for GR00T N1.7"):
# 4 GPUs x per-GPU batch 6 = global batch 24, 40k steps, AdamW lr 1e-4, wd 1e-5,
# warmup ratio 0.05 (2000 steps), gradient accumulation 1. The table gives no betas, eps, gradient
# clipping or final lr: those follow Isaac-GR00T's finetune defaults (HF Trainer): betas
# (0.95, 0.999), eps 1e-8 (the optimizer node's defaults, from the policy preset), grad clip 1.0
# and cosine decay to 0. Only the projector and action head train (frozen VLM).
# Action chunk 32 (the public configs); images 256x256 (policy.image_size), resized from 640x480.
# Policy: the GR00T N1.7-3B release architecture with DexRoam's own finetune settings (its
# DexRoam-Policy-Training release: frozen LLM and vision, tuned VL layer norm / self-attention,
# projector and DiT; state dropout 0.2; quantile normalization; NEW_EMBODIMENT = slot 10), set in
# conf/policy/groot.yaml and repeated below so the experiment states them.
# Launch: accelerate launch --num_processes 4 -m dexroam_train +experiment=paper_groot recipe=... data...
defaults:
  - override /policy: groot
policy:
  tune_llm: false
  tune_visual: false
  tune_vlln: true
  tune_projector: true
  tune_diffusion_model: true
  state_dropout_prob: 0.2
  normalization_mapping: {VISUAL: IDENTITY, STATE: QUANTILES, ACTION: QUANTILES}
  embodiment_of_source: [10, 10]   # robot and human under NEW_EMBODIMENT (slot 10)
  chunk_size: 32
optimizer:
  lr: 1.0e-4
  weight_decay: 1.0e-5
scheduler:
  warmup_steps: 2000
  warmup_ratio: 0.05           # = 2000 / 40000; warmup_steps wins when both are set
  min_lr_ratio: 0.0
train:
  steps: 40000
  batch_size: 6               # per GPU
  grad_accum_steps: 1
  grad_clip_norm: 1.0
  mixed_precision: bf16
  save_every: 5000
  num_workers: 4
pretrain:
  steps: 40000
validation:
  every: 5000
