# Tiny GR00T-style policy (same code path as groot.yaml at toy widths): trains in seconds on CPU
# with the built-in offline tokenizer. Used by the demo and the tests.
_target_: dexroam_train.policies.groot.configuration_groot.DexroamGrootConfig
preset: tiny
chunk_size: 32                    # the action chunk (the one owner: the datasets' delta_timestamps follow it)
n_action_steps: ${.chunk_size}   # actions executed per chunk (default: all of it)
num_inference_steps: 4
embodiment_of_source: [0, 1]
per_source_stats: true            # normalization stats per source (false: pooled over robot + human)
normalization_mapping: {VISUAL: IDENTITY, STATE: MIN_MAX, ACTION: MIN_MAX}
tokenizer_name: builtin:tiny-chat
vlm_dtype: float32
tune_llm: false
tune_visual: false
tune_projector: true
tune_diffusion_model: true
tune_vlln: true
optimizer_lr: 2.0e-3
optimizer_betas: [0.95, 0.999]
optimizer_eps: 1.0e-8
optimizer_grad_clip_norm: 1.0
optimizer_weight_decay: 1.0e-5
scheduler_warmup_ratio: 0.05
scheduler_decay_steps: 1000
