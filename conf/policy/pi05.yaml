# pi0.5-style VLA at the published size (policies/pi05): PaliGemma-3B-pt-224 prefix (SigLIP So400m/14
# + Gemma 2B) and a Gemma-300M action expert sharing attention per layer; 10 Euler steps.
# Real weights and tokenizer come from local directories (no hub access):
#   policy.pretrained_weights_path=/ckpt/pi05_base   (lerobot pi05 model.safetensors layout)
#   policy.tokenizer_path=/ckpt/paligemma_tokenizer (a saved PaliGemma tokenizer)
_target_: dexroam_train.policies.pi05.configuration_pi05.DexroamPi05Config
variant: real
dtype: bfloat16
gradient_checkpointing: false
# eager: LeRobot's pi05 attention op for op (its numerics); sdpa: torch's fused attention (less memory)
attention_implementation: eager
chunk_size: 32                    # the action chunk (the one owner: the datasets' delta_timestamps follow it)
n_action_steps: ${.chunk_size}   # actions executed per chunk (default: all of it)
num_inference_steps: 10
# masked black image slots after the two views (+experiment=paper_pi05 sets 1: pi0.5's three slots)
empty_cameras: 0
tokenizer_path: null
tokenizer_max_length: 256
state_bins: 256
per_source_stats: false           # pooled stats over robot + human, as DexRoam trained (true: per source)
pretrained_weights_path: null
# paper appendix (pi0.5 finetune): AdamW lr 2.5e-5, weight decay 1e-10, 1000 warmup, 30k steps
optimizer_lr: 2.5e-5
optimizer_betas: [0.9, 0.95]
optimizer_eps: 1.0e-8
optimizer_weight_decay: 1.0e-10
optimizer_grad_clip_norm: 1.0
scheduler_warmup_steps: 1000
scheduler_decay_steps: 30000
scheduler_decay_lr: 2.5e-6
