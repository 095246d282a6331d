# @package _global_
# The paper's pi0.5 training table (appendix, "Training configuration for pi0.5"):
# 2 GPUs x per-GPU batch 2 = global batch 4, 30k steps, AdamW lr 2.5e-5, wd 1e-10,
# warmup 1000 steps (ratio 0.033), gradient accumulation 1. The table gives no betas, eps, gradient
# clipping or final lr: those follow openpi's pi0.5 finetune defaults: betas (0.9, 0.95), eps 1e-8
# (the optimizer node's defaults, from the policy preset), grad clip 1.0 and cosine decay to
# 2.5e-6 = 0.1 x lr (openpi's decay_lr, policy.scheduler_decay_lr).
# Action chunk 32 (the public configs); images 224x224 (PaliGemma), resized from 640x480 by the policy.
# Launch: accelerate launch --num_processes 2 -m dexroam_train +experiment=paper_pi05 recipe=... data...
defaults:
  - override /policy: pi05
policy:
  # DexRoam's three pi0.5 image slots (its openpi DexRoamInputs): left view -> base_0_rgb, right
  # view -> left_wrist_0_rgb, a black image in right_wrist_0_rgb with its mask False
  empty_cameras: 1
  chunk_size: 32
optimizer:
  lr: 2.5e-5
  weight_decay: 1.0e-10
scheduler:
  warmup_steps: 1000
  warmup_ratio: 0.033          # = 1000 / 30000; warmup_steps wins when both are set
  min_lr_ratio: 0.1
train:
  steps: 30000
  batch_size: 2               # per GPU
  grad_accum_steps: 1
  grad_clip_norm: 1.0
  mixed_precision: bf16
  save_every: 5000
  num_workers: 4
pretrain:
  steps: 30000
validation:
  every: 5000
