# `python -m dexroam_train`: train a policy with one of the paper's recipes (docs/training.md).
# Override anything on the command line, e.g.
#   python -m dexroam_train policy=groot recipe=pretrain_cotrain_ft \
#     data.human.roots=[/data/human] data.robot.roots=[/data/robot] data.robot.num_episodes=25
# The config is typed (dexroam_train/training/config.py: dataclasses in Hydra's ConfigStore): an
# unknown key or a value of the wrong type, or one out of its declared range, exits with code 2
# naming its key, before anything is built. Each setting has one owner: the action chunk is
# policy.chunk_size, normalization policy.per_source_stats, the optimizer the `optimizer` node,
# the learning-rate schedule the `scheduler` node (both `_target_` nodes, e.g. optimizer.lr=3e-4,
# scheduler=policy_preset).
defaults:
  - train_schema
  - policy: groot_tiny
  - recipe: cotrain
  - data: default
  - optimizer: adamw
  - scheduler: warmup_cosine
  - _self_

seed: 1000
output_dir: ${hydra:runtime.output_dir}  # the run's directory: checkpoints, results, Hydra's files and log
resume: false                 # continue the run in output_dir from checkpoints/last
device: auto                  # auto | cpu | cuda (accelerate picks the process's device)

# The downstream (stage-2 / one-stage) optimisation budget: every recipe gets the same.
train:
  steps: 1000
  batch_size: 8               # per process; global batch = batch_size * processes * grad_accum
  grad_accum_steps: 1
  grad_clip_norm: ${policy.optimizer_grad_clip_norm}   # 0 or null disables clipping
  mixed_precision: "no"       # no | bf16 | fp16
  num_workers: 0
  find_unused_parameters: false  # DDP: every trainable parameter of both policies reaches the loss (tested); true for custom policies that leave some out
  fsdp: false                 # shard weights, gradients and optimizer state over the ranks (torch FSDP2) instead of DDP: full fine-tuning past one GPU's memory (docs/training.md)
  fsdp_wrap_modules: null     # FSDP unit class names; null = the policy's own _fsdp_wrap_modules
  log_every: 10
  save_every: 500             # checkpoint interval (steps); the final step is always saved
  keep_last: 2                # checkpoints kept besides the final one (null: keep all)
  progress: true

# Stage 1 (human pretrain) of the two-stage recipes. null entries are as stage 2 (train.*, the
# optimizer and scheduler nodes).
pretrain:
  steps: ${train.steps}
  batch_size: null
  lr: null                    # null: optimizer.lr
  warmup_ratio: null          # null: the scheduler's (scheduler=warmup_cosine)
  warmup_steps: null
  # Finished stage-1 checkpoints are shared across runs and sweeps, keyed by a hash of their
  # config: by default in the user's cache ($DEXROAM_CACHE_DIR, else ~/.cache/dexroam_train),
  # whatever the current directory.
  cache_dir: ${oc.env:DEXROAM_CACHE_DIR,${oc.env:HOME}/.cache/dexroam_train}/stage1

validation:
  every: 500                  # steps; also run at the end. 0 disables the periodic runs
  max_batches: 8
  batch_size: 8
  seed: 0                     # fixed flow-matching noise, independent of training RNG

wandb:
  mode: offline               # offline | online | disabled
  project: dexroam
  entity: null
  name: null
  tags: []

hydra:
  job:
    chdir: false
  run:
    dir: outputs/train/${now:%Y-%m-%d}/${now:%H-%M-%S}_${hydra.runtime.choices.recipe}
  sweep:
    dir: outputs/sweeps/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}_${hydra.runtime.choices.recipe}_r${data.robot.num_episodes}
  help:
    app_name: dexroam_train
    header: |
      dexroam-train: train GR00T-style / pi0.5-style policies on human + robot LeRobot datasets.

      With no arguments, `python -m dexroam_train` runs the bundled demo (synthetic data ->
      conversion -> Human Pretrain + Cotrain FT -> validation -> export).

      Entry points:
        python -m dexroam_train               train (Hydra; this help) / the demo with no arguments
        python -m dexroam_train.convert       DexRoam HDF5 / human capture / robot teleop -> LeRobot v3.0
        python -m dexroam_train.report        sweep_dir=<sweep> -> CSV + markdown + PNG
        python -m dexroam_train.export        checkpoint -> deployment bundle
        python -m dexroam_train.serve         serve a bundle: openpi protocol (websocket) / Isaac-GR00T (ZMQ)
        python -m dexroam_train.evaluate      distribution / smoothness / replay / TCS / offline / closed-loop
        python -m dexroam_train.synthetic     simulated robot HDF5 files and recorder captures (no hardware)
        python -m dexroam_train.sim.teleop    scripted teleoperation in the simulated robot -> DexRoam HDF5
        python -m dexroam_train.core.stats    recompute a dataset's meta/stats.json after it was edited
        accelerate launch -m dexroam_train    multi-GPU / multi-node DDP, or FSDP with train.fsdp=true
    footer: |
      Examples:
        python -m dexroam_train policy=pi05 recipe=pretrain_cotrain_ft data.human.roots=[/d/human] data.robot.roots=[/d/robot]
        python -m dexroam_train -m recipe=robot_only,cotrain,pretrain_ft,pretrain_cotrain_ft data.robot.num_episodes=0,10,25,50
        python -m dexroam_train +experiment=paper_pi05 data.robot.roots=[/d/robot] data.human.roots=[/d/human]
      Powered by Hydra (https://hydra.cc). Use --cfg job to print the composed config.
