# AdamW (torch.optim.AdamW), the one owner of the optimizer settings. The defaults are the
# policy config's LeRobot preset (the numbers stock lerobot-train would use); set them here, e.g.
# optimizer.lr=3e-4. The values trained with are written back into the policy config
# (optimizer_lr, ...), so every checkpoint's config.json says what was used.
defaults:
  - /adamw_schema@_here_
  - _self_
_target_: torch.optim.AdamW
lr: ${policy.optimizer_lr}
betas: ${policy.optimizer_betas}
eps: ${policy.optimizer_eps}
weight_decay: ${policy.optimizer_weight_decay}
