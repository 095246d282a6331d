# @package _global_
# The paper's study in miniature, in simulation, from one command (docs/sim_study.md):
#   python -m dexroam_train +experiment=sim_study                      # size default: 51 min on 2 CPU cores, measured (docs/sim_study.md)
#   python -m dexroam_train +experiment=sim_study study.size=smoke     # minutes: the path, no figures
#   python -m dexroam_train +experiment=sim_study study.size=full study.device=cuda   # a GPU machine
# Generates robot demos (scripted teleoperator) and simulated-human recorder captures, converts them
# (source=dexroam_hdf5, source=human_capture through every alignment stage, and without temporal
# alignment / hand retargeting for the ablation), measures the human-robot action gap (MMD/SWD),
# trains the four recipes at each robot budget and seed (stage 1 shared), evaluates every checkpoint
# closed loop and writes <output_dir>/report/study.md, study.json and success_vs_budget.png.
# Only study.* and output_dir=... apply here; the same command with the same output_dir continues a
# killed study (finished steps are not run again).
study:
  _target_: dexroam_train.study.config.StudyConfig
  size: default              # smoke | default | full: presets for every null below
  task: box_lift             # box_lift | pick_place (the robot and the simulated human do both)
  scene_spread: null         # fraction of the task's initial-condition ranges (box, base) drawn, 0..1, for robot demos, human demos and rollouts alike (default 0.5; full 1.0)
  recipes: [robot_only, cotrain, pretrain_ft, pretrain_cotrain_ft]
  ablations: [no_temporal, no_hands]   # Cotrain with human data converted without that stage
  robot_budgets: null        # robot demos per run (default [5, 10]; full [10, 25, 50])
  human_episodes: null       # human demos, all used by every recipe with human data (default 20)
  seeds: null                # training seeds (default [0, 1])
  ablation_budget: null      # the robot budget of the ablation runs (default 5)
  eval_episodes: null        # closed-loop rollouts per checkpoint (default 10; full 50)
  eval_seed: 0               # rollouts use scene seeds eval_seed .. eval_seed + eval_episodes - 1
  eval_max_steps: null       # default 1.5x the teleoperator's steps (box_lift 150, pick_place 280); full: the task's duration (200, 400)
  image_size: null           # [H, W] of each head view, robot and human (default [48, 64])
  policy: groot_tiny         # groot_tiny | pi05_tiny
  embodiment: shared         # GR00T embodiment ids of robot and human: shared (one set of state/action encoders and decoder, as DexRoam trains both under NEW_EMBODIMENT) | per_source (the human gets its own)
  action_mode: null          # relative (the paper's; default and full) | absolute; the distribution table is in relative actions either way
  steps: null                # training steps per run (default 1500)
  pretrain_steps: null       # stage-1 steps of the two-stage recipes (default 1500)
  batch_size: null
  chunk_size: null
  n_action_steps: null       # actions executed per predicted chunk
  num_val_episodes: null     # robot demos held out for validation, on top of the budget
  lr: 2.0e-3
  tune_vision: true          # GR00T: train the tiny VLM too (random init: frozen, it cannot see the box)
  robot_demo_seed: 1000      # scene seeds of the robot demos (disjoint from the evaluation's)
  human_demo_seed: 5000      # scene seeds of the human demos
  gap:                       # the embodiment gap (sim.human.HumanGap; null: its default)
    height: null             # m [1.5, 2.0] (default 1.75)
    arm_scale: null          # [0.8, 1.25]
    shoulder_width: null     # m [0.30, 0.50]
    hand_scale: null         # [0.8, 1.25]
    speed: null              # [0.5, 3.0] x the robot teleoperator's pace
    walk_in: null            # m [0, 1]: walked to the table at the start
    head_pitch: null         # rad [0, 0.9]: how far the human looks down (viewpoint)
  tracking_noise: true       # the Quest's tracking noise on the recorded joints
  workers: 2                 # steps run in parallel (one torch thread each)
  item_cache_mb: 2048        # per training run: items kept in memory once read (data.item_cache_mb); ~2x faster steps here
  videos: null               # rollout MP4s per checkpoint (default 1)
  device: cpu                # cpu | cuda | auto
