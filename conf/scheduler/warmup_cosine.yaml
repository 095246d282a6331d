# Linear warmup to the optimizer's lr, then cosine decay to lr * min_lr_ratio at the stage's last
# step (dexroam_train/training/schedules.py). warmup_steps wins over warmup_ratio when set.
defaults:
  - /warmup_cosine_schema@_here_
  - _self_
_target_: dexroam_train.training.schedules.warmup_cosine
warmup_steps: null
warmup_ratio: 0.05
min_lr_ratio: 0.0
