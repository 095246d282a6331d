# The policy config's own LeRobot scheduler preset (get_scheduler_preset(): pi0.5's cosine decay
# with warmup from scheduler_warmup_steps / scheduler_decay_steps / scheduler_decay_lr, GR00T's
# from scheduler_warmup_ratio / scheduler_decay_steps), built by LeRobot as lerobot-train does.
defaults:
  - /policy_preset_schema@_here_
  - _self_
_target_: dexroam_train.training.schedules.policy_preset
