# python -m dexroam_train.evaluate replay dataset=<root> [sources=[human]] [targets=states]
# Kinematic replay of transferred trajectories on the S1-like model (damped-least-squares IK).
dataset: null
sources: [human]       # episodes replayed (by the `source` tag; untagged datasets count as `default_source`)
default_source: human
targets: states        # states | actions_closed_loop (T_t dT_t) | actions_open_loop (integrated)
action_mode: null      # null: the dataset's recorded mode (meta/dexroam.json); relative | absolute overrides it
max_episodes: null     # per task
urdf: null             # null: the bundled dexroam_train/core/assets/s1_like.urdf
ik:
  damping: 1.0e-4
  max_iterations: 60
  first_frame_iterations: 200
  restarts: 8
  centering_gain: 0.05
  restart_every: 10
  seed: 0
  fail_position_m: {torso: 0.03, arm_left: 0.01, arm_right: 0.01}
  fail_rotation_deg: {torso: 5.0, arm_left: 5.0, arm_right: 5.0}
out_dir: outputs/eval/replay
