# Tiny pi0.5-style policy (same code path as pi05.yaml, a few small layers): trains in seconds on
# CPU with the built-in offline tokenizer. Used by the demo and the tests.
_target_: dexroam_train.policies.pi05.configuration_pi05.DexroamPi05Config
variant: tiny
dtype: float32
chunk_size: 32                    # the action chunk (the one owner: the datasets' delta_timestamps follow it)
n_action_steps: ${.chunk_size}   # actions executed per chunk (default: all of it)
num_inference_steps: 10
# masked black image slots after the two views (+experiment=paper_pi05 sets 1: pi0.5's three slots)
empty_cameras: 0
tokenizer_path: builtin:tiny
tokenizer_max_length: 256         # a 53-D state takes up to 171 tokens of the tiny BPE; the rest is the task's
state_bins: 256
per_source_stats: true            # normalization stats per source (false: pooled over robot + human)
pretrained_weights_path: null
optimizer_lr: 1.0e-3
optimizer_betas: [0.9, 0.95]
optimizer_eps: 1.0e-8
optimizer_grad_clip_norm: 1.0
optimizer_weight_decay: 1.0e-10
scheduler_warmup_steps: 10
scheduler_decay_steps: 1000
scheduler_decay_lr: 1.0e-4
