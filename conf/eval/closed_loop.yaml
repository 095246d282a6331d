# python -m dexroam_train.evaluate closed_loop checkpoint=<bundle or pretrained_model dir> task=box_lift episodes=20 seed=0
# python -m dexroam_train.evaluate closed_loop baseline=zero task=box_lift episodes=20
# python -m dexroam_train.evaluate closed_loop baseline=replay dataset=<converted root> replay_episode=0
# Closed-loop evaluation in the simulated robot (DexRoamSimEnv): success rate with its 95% Wilson
# interval, per-milestone rates, a PNG, MP4 videos of the first rollouts, JSON + markdown.
# Episode i uses seed `seed + i`, as `lerobot-eval --seed=<seed>` does (docs/simulation.md).
checkpoint: null       # an export bundle or a pretrained_model/ (or checkpoints/<step>/) directory
baseline: null         # instead of a checkpoint: zero (hold still: absolute slots at the state, relative ones identity) | replay
dataset: null          # replay: a converted LeRobot dataset (its recorded action mode and fps)
replay_episode: 0      # replay: the episode index replayed open loop in every seed's scene
task: box_lift         # box_lift | pick_place
episodes: 20
seed: 0                # episode i: seed + i; also seeds torch (the policy's noise) before loading, as lerobot-eval
n_action_steps: null   # actions executed per predicted chunk (receding horizon); null: the policy config's
image_size: null       # [height, width] of each head view; null: the policy's trained size (baselines: [96, 128])
control_hz: 10.0       # the dataset's fps (the scripted demonstrations are converted at 10)
max_steps: null        # control steps per episode; null: the task's duration (box_lift 20 s, pick_place 40 s)
terminate_on_success: true  # end an episode at its first successful step (success = any step succeeded)
scene_spread: 1.0      # fraction of the task's initial-condition ranges drawn, 0..1 (the demos' own: sim.teleop --scene-spread)
action_mode: null      # null: the policy's / dataset's record (checked against it when given); zero baseline: relative
videos: 2              # MP4s of the first N episodes
video_view: overview   # overview (third-person camera) | head_left (the policy's left view)
device: null           # null: cuda if available, else cpu
progress: true         # tqdm progress bar
out_dir: outputs/eval/closed_loop
