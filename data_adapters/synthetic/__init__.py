"""Synthetic demonstrations with ground truth, for tests, the demo, the benchmarks and
`python -m dexroam_train.synthetic`:

  performer   who performs a task: body size, speeds, tracking noise (`MotionParams`, ...)
  keyframes   the keyframe script of a task (walk, turn, reach, grasp, carry, release)
  tasks       the named task scripts (`TASKS`) and their instructions (`TASK_TEXT`)
  motion      the shared task-motion model: a script played back as ground truth (`TaskMotion`)
  human_hands the WebXR hand skeleton of a grasp closure
  recorder    DexRoam recorder captures (episodeNNNN.h5) of a human demonstrator
  robot       the simulated robot: slowed task motion, ground truth in its frames, head camera
  teleop_log  raw robot teleop logs (docs/robot_teleop_format.md)
  robot_hdf5  DexRoam robot episodes in the public release's HDF5 schema
"""
